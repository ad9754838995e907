"""``cpod eval``: the CSV, the summary, determinism, pairing across modes, distributed = in-process, bad arguments.

Every eval here runs a small-budget copy of the T-junction (3 DESPOT trials per decision, 20 scenarios, 9 s
simulated: the IOV has seen the main-road vehicle and braked for it by then), so a trial takes about a second.
"""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cpod_common.world import scenarios
from cpod_common.runner.evaluation import (CSV_COLUMNS, EvalConfig, EvalError, bootstrap_mean, initial_state, interrupted,
                                     mean_ci, read_csv, summarize, wilson)
from cpod_common.runner.service_agents import ego_agent_import_error

ROOT = Path(__file__).resolve().parents[2]
MODES = ("cpod", "cpwo", "cpw", "rule")
pytestmark = pytest.mark.skipif(ego_agent_import_error() is not None, reason="the ego's planner does not import")


def small_scenario(folder: Path, max_time_s: float = 9.0) -> Path:
    """The T-junction with a small planner budget and a short run, as a file in ``folder``."""
    text = scenarios.resolve("t_junction").read_text()
    lines = [f"max_time_s = {max_time_s}" if ln.startswith("max_time_s") else ln for ln in text.splitlines()]
    assert "[planner]" not in text.splitlines()  # its own table comes below (after [planner.model]: valid TOML)
    path = folder / "t_junction_small.toml"
    path.write_text("\n".join(lines) + "\n\n[planner]\nmax_trials = 3\nnum_scenarios = 20\n")
    return path


def eval_cli(*args, timeout=240) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CPOD_")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "cpod_common.runner.eval_cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, env=env)


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> Path:
    return small_scenario(tmp_path_factory.mktemp("scenario"))


@pytest.fixture(scope="module")
def three_trials(small, tmp_path_factory) -> Path:
    """3 trials of every mode, 2 jobs, seed 7."""
    out = tmp_path_factory.mktemp("eval")
    r = eval_cli("eval", "--scenario", str(small), "--modes", ",".join(MODES), "--trials", "3", "--jobs", "2",
                 "--seed", "7", "--out", str(out), "--progress-every-s", "0")
    assert r.returncode == 0, r.stderr
    assert "cpwo - cpod (paired)" in r.stdout
    (out / "stdout.txt").write_text(r.stdout)
    (out / "stderr.txt").write_text(r.stderr)
    return out


def test_progress_lines_when_stderr_is_not_a_terminal(three_trials):
    lines = (three_trials / "stderr.txt").read_text().splitlines()
    assert lines[0].startswith("eval: 0/12 trials") and lines[-1].startswith("eval: 12/12 trials")
    done = [int(line.split()[1].split("/")[0]) for line in lines]
    assert set(range(13)) <= set(done) and "\r" not in "".join(lines)  # one line per trial here, no bar


def test_the_printed_table_uses_kilobytes_and_bounded_intervals(three_trials):
    out = (three_trials / "stdout.txt").read_text()
    header, *rows = out.splitlines()[:5]
    assert "V2V [kB/trial]" in header and "reached goal" in header
    hazard_header, *hazard_rows = out.splitlines()[5:10]
    assert "hazard clearance [m]" in hazard_header and "time to goal [s]" in hazard_header
    assert "mean speed [m/s]" in hazard_header and [r.split()[0] for r in hazard_rows] == list(MODES)
    paired = [line for line in out.splitlines() if "(paired)" in line]
    assert len(paired) == 3 and all(line.endswith("kB/trial") for line in paired)
    names = ["cpw-cpwo", "cpod-cpw", "cpod-cpwo", "cpod-rule"]
    pairs = [line.split()[0] for line in out.splitlines() if line.split()[:1] and line.split()[0] in names]
    assert pairs == names * 2  # the safety table, then the progress table
    assert max(len(line) for line in out.splitlines() if not line.startswith(("95%", "results:"))) <= 160
    s = json.loads((three_trials / "summary.json").read_text())
    for m, e in s["modes"].items():
        assert 0.0 <= e["active_share"]["ci"][0] <= e["active_share"]["mean"] <= e["active_share"]["ci"][1] <= 1.0
        assert e["v2v_bytes"]["ci"][0] >= 0.0
        assert 0.0 <= e["collision_share"]["ci"][0] <= e["collision_share"]["ci"][1] <= 1.0
        assert sum(e["end_reasons"].values()) == e["trials"] and e["end_reasons"].get("goal", 0) == e["reached_goal"]


def test_csv_rows_columns_and_order(three_trials):
    with open(three_trials / "trials.csv", newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    assert tuple(header) == CSV_COLUMNS
    assert [(r[1], int(r[2]), int(r[3])) for r in rows] == [(m, i, 7 + i) for m in MODES for i in range(3)]
    typed = read_csv(three_trials / "trials.csv")
    for r in typed:
        assert r["scenario"] == "t_junction"
        assert r["collisions"] >= 0 and r["v2v_bytes"] >= 0
        assert math.isfinite(r["moc_m"])
        assert 0.0 <= r["active_share"] <= 1.0
    by_mode = {m: [r for r in typed if r["mode"] == m] for m in MODES}
    assert all(r["v2v_bytes"] == 0 and r["active_share"] == 0.0 for r in by_mode["cpwo"])
    assert all(r["v2v_bytes"] > 0 and r["active_share"] == 1.0 for r in by_mode["cpw"])
    assert b"wall" not in (three_trials / "trials.csv").read_bytes()
    # the situation audit: the IOV saw the main-road vehicle first, braked for it, and the ego had a lead
    for r in typed:
        assert r["obstacle"] == "hidden" and r["end_reason"] == "time_limit"
        assert 4.0 <= r["iov_first_sight_s"] <= r["iov_brake_onset_s"] < 9.0
        assert r["info_lead_s"] >= 1.5 and (math.isnan(r["ego_first_sight_s"]) or r["ego_first_sight_s"] > 5.5)
        # the IOV brakes for the main-road vehicle before the ego's own sensors see it
        assert r["iov_reacts_before_ego_sight"] == 1
        # no goal within 9 s, yet the progress is measured; the hazard is measured footprint to footprint
        assert r["hazard"] == "hidden" and r["collided_with"] == "" and math.isnan(r["time_to_goal_s"])
        assert 10.0 < r["distance_m"] and r["mean_speed_mps"] == pytest.approx(r["distance_m"] / 9.0)
        assert 0.0 < r["hazard_clearance_m"] < 100.0


def test_summary_statistics(three_trials):
    s = json.loads((three_trials / "summary.json").read_text())
    rows = read_csv(three_trials / "trials.csv")
    assert s["reference"] == "cpod" and list(s["modes"]) == list(MODES)
    assert s["args"]["trials"] == 3 and s["args"]["seed"] == 7 and s["args"]["modes"] == list(MODES)
    assert s["budget"]["planner"]["max_trials"] == 3 and s["budget"]["planner"]["num_scenarios"] == 20
    for m in MODES:
        e = s["modes"][m]
        moc = [r["moc_m"] for r in rows if r["mode"] == m]
        assert e["trials"] == 3 and e["moc_m"]["n"] == 3
        assert e["moc_m"]["mean"] == pytest.approx(sum(moc) / 3)
        lo, hi = e["moc_m"]["ci"]
        assert lo <= e["moc_m"]["mean"] <= hi
        assert e["v2v_bytes_total"] == sum(r["v2v_bytes"] for r in rows if r["mode"] == m)
        assert e["collision_trials"] == sum(r["collisions"] > 0 for r in rows if r["mode"] == m)
    assert set(s["paired_vs_reference"]) == {"cpwo", "cpw", "rule"}
    ref = {r["trial"]: r for r in rows if r["mode"] == "cpod"}
    diffs = [r["v2v_bytes"] - ref[r["trial"]]["v2v_bytes"] for r in rows if r["mode"] == "cpwo"]
    assert s["paired_vs_reference"]["cpwo"]["v2v_bytes"]["mean"] == pytest.approx(sum(diffs) / 3)
    # the pairs: cpod's bytes as a share of cpw's, and the paired difference of the hazard clearance
    assert list(s["pairs"]) == ["cpw-cpwo", "cpod-cpw", "cpod-cpwo", "cpod-rule"]
    cpw = {r["trial"]: r for r in rows if r["mode"] == "cpw"}
    pair = s["pairs"]["cpod-cpw"]
    assert pair["share"]["v2v_bytes"] == pytest.approx(sum(r["v2v_bytes"] for r in ref.values())
                                                       / sum(r["v2v_bytes"] for r in cpw.values()))
    assert pair["difference"]["hazard_clearance_m"]["mean"] == pytest.approx(
        sum(ref[i]["hazard_clearance_m"] - cpw[i]["hazard_clearance_m"] for i in range(3)) / 3)
    for m in MODES:
        assert s["modes"][m]["hazard_clearance_m"]["n"] == 3 and s["modes"][m]["mean_speed_mps"]["n"] == 3
        assert s["modes"][m]["time_to_goal_s"]["n"] == 0 and s["modes"][m]["situation"]["iov_reacts_before_ego_sight"] == 3


def test_mean_ci_and_paired_nan():
    st = mean_ci([1.0, 2.0, 3.0, math.nan])
    assert st["n"] == 3 and st["mean"] == 2.0
    assert st["ci"] == pytest.approx([2.0 - 4.302652729911275 / math.sqrt(3), 2.0 + 4.302652729911275 / math.sqrt(3)])
    assert mean_ci([math.nan])["mean"] is None and mean_ci([5.0])["ci"] == [None, None]
    row = dict(scenario="x", collisions=0, time_to_goal_s=math.nan, active_share=0.0, v2v_bytes=0, seed=0,
               end_reason="time_limit")
    rows = [{**row, "mode": "cpod", "trial": 0, "boc_m": 1.0, "moc_m": 1.0},
            {**row, "mode": "cpod", "trial": 1, "boc_m": math.nan, "moc_m": 2.0},
            {**row, "mode": "cpwo", "trial": 0, "boc_m": 3.0, "moc_m": 1.5},
            {**row, "mode": "cpwo", "trial": 1, "boc_m": 4.0, "moc_m": 2.5}]
    s = summarize(rows, ["cpod", "cpwo"])
    assert s["paired_vs_reference"]["cpwo"]["boc_m"] == {"n": 1, "mean": 2.0, "std": None, "ci": [None, None]}
    assert s["paired_vs_reference"]["cpwo"]["moc_m"]["mean"] == pytest.approx(0.5)


def test_pairs_of_modes_and_the_ego_collision_indicator_on_hand_built_rows():
    row = dict(scenario="x", collisions=0, active_share=0.0, seed=0, end_reason="time_limit", boc_m=math.nan,
               moc_m=1.0, hazard_boc_m=math.nan, distance_m=50.0, mean_speed_mps=5.0, collided_with="", v2v_bytes=0)
    rows = [{**row, "mode": "cpw", "trial": 0, "hazard_clearance_m": 2.0, "time_to_goal_s": 20.0, "v2v_bytes": 400},
            {**row, "mode": "cpw", "trial": 1, "hazard_clearance_m": 4.0, "time_to_goal_s": math.nan, "v2v_bytes": 600},
            {**row, "mode": "cpod", "trial": 0, "hazard_clearance_m": 1.0, "time_to_goal_s": 22.0, "v2v_bytes": 100},
            {**row, "mode": "cpod", "trial": 1, "hazard_clearance_m": -0.5, "time_to_goal_s": math.nan,
             "collided_with": "hidden", "collisions": 1, "v2v_bytes": 150}]
    s = summarize(rows, ["cpod", "cpw"])
    assert list(s["pairs"]) == ["cpod-cpw"]  # the only pair of the four with both modes evaluated
    p = s["pairs"]["cpod-cpw"]
    assert (p["first"], p["second"]) == ("cpod", "cpw")
    assert p["difference"]["hazard_clearance_m"]["mean"] == pytest.approx(((1.0 - 2.0) + (-0.5 - 4.0)) / 2)
    assert p["difference"]["ego_collision"]["mean"] == pytest.approx(0.5)
    assert p["difference"]["time_to_goal_s"]["n"] == 1 and p["share"]["time_to_goal_s"] == pytest.approx(22.0 / 20.0)
    assert p["share"]["v2v_bytes"] == pytest.approx(250 / 1000) and p["share"]["boc_m"] is None
    assert s["modes"]["cpod"]["ego_collision_trials"] == 1 and s["modes"]["cpw"]["ego_collision_trials"] == 0
    assert s["paired_vs_reference"]["cpw"]["ego_collision"]["mean"] == pytest.approx(-0.5)


def test_the_new_columns_read_back_as_written(tmp_path):
    from cpod_common.runner.evaluation import TEXT_COLUMNS, rows_to_csv

    base = {k: 0.5 for k in CSV_COLUMNS}
    base.update({k: "x" for k in TEXT_COLUMNS}, trial=0, seed=1, collisions=2, v2v_bytes=3)
    rows = [{**base, "collided_with": "hidden;iov", "iov_reacts_before_ego_sight": 1},
            {**base, "collided_with": "", "iov_reacts_before_ego_sight": 0, "hazard_boc_m": math.nan},
            {**base, "iov_reacts_before_ego_sight": None}]
    text = rows_to_csv(rows)
    (tmp_path / "trials.csv").write_text(text)
    back = read_csv(tmp_path / "trials.csv")
    assert [r["iov_reacts_before_ego_sight"] for r in back] == [1, 0, None]
    assert back[0]["collided_with"] == "hidden;iov" and math.isnan(back[1]["hazard_boc_m"])
    assert rows_to_csv(back) == text  # byte for byte: what a sweep's resume relies on
    assert text.splitlines()[3].endswith(",")  # an undefined flag is an empty field
    (tmp_path / "trials.csv").write_text(text.replace(",1\n", ",yes\n", 1))
    with pytest.raises(ValueError, match="iov_reacts_before_ego_sight: expected 1, 0 or empty"):
        read_csv(tmp_path / "trials.csv")


def test_same_seed_same_csv_and_pairing(three_trials, small, tmp_path):
    # again, serially this time: the CSV does not depend on the number of jobs
    out = tmp_path / "again"
    r = eval_cli("eval", "--scenario", str(small), "--modes", ",".join(MODES), "--trials", "3", "--jobs", "1",
                 "--seed", "7", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""
    assert (out / "trials.csv").read_bytes() == (three_trials / "trials.csv").read_bytes()
    for m in MODES:
        for i in range(3):
            assert (out / "traces" / f"{m}-{i}.json").read_bytes() == (three_trials / "traces" / f"{m}-{i}.json").read_bytes()
    # pairing: trial i of every mode is the situation scenario.draw(7 + i)
    sc = scenarios.load(small)
    for i in range(3):
        want = json.loads(json.dumps(initial_state(sc.draw(7 + i))))
        for m in MODES:
            trace = json.loads((three_trials / "traces" / f"{m}-{i}.json").read_text())
            assert trace["seed"] == 7 + i and trace["mode"] == m
            assert trace["initial"] == want
    assert initial_state(sc.draw(7)) != initial_state(sc.draw(8))


def test_figures_from_the_eval(three_trials):
    pytest.importorskip("matplotlib")
    r = eval_cli("report", str(three_trials), timeout=120)
    assert r.returncode == 0, r.stderr
    for name in ("fig6_boc_moc.png", "bytes_per_mode.png", "safety_progress.png", "fig5_cpod-0.png"):
        data = (three_trials / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_distributed_equals_in_process(three_trials, small, tmp_path):
    out = tmp_path / "dist"
    r = eval_cli("eval", "--scenario", str(small), "--modes", "cpod,cpwo", "--trials", "1", "--jobs", "2",
                 "--seed", "7", "--out", str(out), "--distributed", "--quiet", timeout=300)
    assert r.returncode == 0, r.stderr
    dist = (out / "trials.csv").read_text().splitlines()
    ref = (three_trials / "trials.csv").read_text().splitlines()
    assert dist == [ref[0], ref[1], ref[4]]  # header, cpod trial 0, cpwo trial 0
    assert not (out / "traces").exists()
    for m in ("cpod", "cpwo"):  # each trial had its own run
        res = json.loads((out / "runs" / f"{m}-0" / "results.json").read_text())
        assert res["engine"] == "distributed" and res["mode"] == m and res["seed"] == 7
    ids = {json.loads((out / "runs" / f"{m}-0" / "results.json").read_text())["run_id"] for m in ("cpod", "cpwo")}
    assert len(ids) == 2


@pytest.mark.parametrize("args, reason", [
    (["--modes", "cpod,bogus"], "unknown mode 'bogus'"),
    (["--modes", "cpod,cpod"], "repeated"),
    (["--trials", "0"], "--trials"),
    (["--trials", "-3"], "--trials"),
    (["--jobs", "0"], "--jobs"),
    (["--scenario", "no_such_scenario"], "unknown scenario"),
    (["--scenario", "/nonexistent/x.toml"], "no such scenario file"),
    (["--occlusion", "x-ray"], "--occlusion: 'x-ray' is not one of paper, hypotheses"),
    (["--occlusion", "paper", "--distributed"], "with --distributed, set [planner] occlusion"),
])
def test_bad_arguments_exit_nonzero_with_one_line(args, reason, tmp_path, capsys):
    from cpod_common.runner import eval_cli as cli

    try:
        code = cli.main(["eval", "--out", str(tmp_path / "x"), *args])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code != 0
    assert reason in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x").exists()


def test_bad_argument_from_the_command_line(tmp_path):
    r = eval_cli("eval", "--modes", "cpod,warp", "--trials", "1", "--out", str(tmp_path / "x"), timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "unknown mode 'warp'" in r.stderr


def test_config_validation_raises():
    with pytest.raises(EvalError, match="jobs"):
        EvalConfig("t_junction", jobs=0).validate()
    with pytest.raises(EvalError, match="modes"):
        EvalConfig("t_junction", modes=()).validate()


def test_progress_bar_line():
    import io

    from cpod_common.runner.evaluation import Progress

    buf = io.StringIO()
    bar = Progress(4, enabled=True, stream=buf, width=8, tty=True)
    bar.start()
    bar.update()
    bar.update()
    bar.close()
    last = buf.getvalue().split("\r")[-1]
    assert "2/4 trials" in last and "[####....]" in last and "/min" in last and "left" in last
    assert buf.getvalue().endswith("\n")
    quiet = io.StringIO()
    Progress(4, enabled=False, stream=quiet).update()
    assert quiet.getvalue() == ""
    assert Progress.fmt_time(3725) == "1:02:05" and Progress.fmt_time(65) == "01:05"


def test_bootstrap_intervals_stay_within_what_the_trials_can_average_to():
    # a share near 0 with one outlier: Student's t reaches below 0 here, the bootstrap cannot
    shares = [0.0] * 9 + [0.9]
    t = mean_ci(shares)
    assert t["ci"][0] < 0.0
    b = bootstrap_mean(shares)
    assert b["mean"] == pytest.approx(0.09) and 0.0 <= b["ci"][0] <= b["mean"] <= b["ci"][1] <= 0.9
    assert bootstrap_mean(shares) == b  # seeded: the same trials, the same interval
    assert bootstrap_mean([3.0, 3.0, 3.0])["ci"] == [3.0, 3.0]
    assert bootstrap_mean([math.nan])["mean"] is None and bootstrap_mean([5.0])["ci"] == [None, None]


def test_wilson_shares_of_trials():
    none = wilson(0, 100)
    assert none["share"] == 0.0 and none["ci"][0] == 0.0 and 0.0 < none["ci"][1] < 0.05
    assert wilson(3, 10)["ci"] == pytest.approx([0.1078, 0.6032], abs=1e-4)
    assert wilson(0, 0)["share"] is None


def test_progress_writes_lines_when_not_a_terminal():
    import io

    from cpod_common.runner.evaluation import Progress

    log = io.StringIO()
    bar = Progress(3, enabled=True, stream=log, tty=False, every_s=3600)
    bar.start()
    bar.update()  # not due yet: no line
    bar.close()
    lines = log.getvalue().splitlines()
    assert [line.split()[1] for line in lines] == ["0/3", "1/3"] and "\r" not in log.getvalue()


def test_a_ctrl_c_inside_a_compiled_kernel_is_a_stop_not_a_failed_trial():
    # numba's dispatcher reports a SIGINT that landed while it ran as a SystemError caused by the KeyboardInterrupt
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as k:
            raise SystemError("CPUDispatcher(<function rollouts>) returned a result with an exception set") from k
    except SystemError as e:
        assert interrupted(e)
    try:
        try:
            raise ValueError("a bad scenario value")
        except ValueError:
            raise RuntimeError("the trial failed")  # chained by context, no interrupt anywhere
    except RuntimeError as e:
        assert not interrupted(e)
    assert not interrupted(SystemError("returned a result with an exception set"))
