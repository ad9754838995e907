"""``cpod frontier`` on the small-budget T-junction (test_evaluation's small_scenario): 2 trials, 2 prices, 2 rule
thresholds, 2 periods, cpwo and cpw. Its files, the policies paired on the same trials, frontier.png, a run
resumed and a run repeated byte for byte, and bad flags refused in one line (exit 2)."""

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from cpod_common.runner.eval_cli import main as eval_main
from cpod_common.runner.frontier import FRONTIER_COLUMNS
from cpod_common.runner.service_agents import ego_agent_import_error

pytestmark = pytest.mark.skipif(ego_agent_import_error() is not None, reason="the ego's planner does not import")
ROOT = Path(__file__).resolve().parents[2]
TRIALS = 2
POLICIES = [("cpod", "0.0"), ("cpod", "-1.0"), ("rule", "0.3"), ("rule", "0.9"), ("periodic", "1"),
            ("periodic", "3"), ("cpwo", ""), ("cpw", "")]
FILES = ("frontier.csv", "trials.csv", "frontier.json")


def frontier_argv(scenario, out, *extra) -> list[str]:
    return ["frontier", "--scenario", str(scenario), "--trials", str(TRIALS), "--seed", "3", "--out", str(out),
            "--prices=0,-1", "--rule-thresholds", "0.3,0.9", "--periods", "1,3", "--progress-every-s", "0",
            *extra]


def frontier_cli(*args, timeout=300):
    env = {k: v for k, v in os.environ.items() if not k.startswith("CPOD_")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-m", "cpod_common.runner.frontier_cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT, env=env)


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny_frontier(small_sweep_scenario, tmp_path_factory):
    out = tmp_path_factory.mktemp("frontier") / "jobs2"
    r = frontier_cli(*frontier_argv(small_sweep_scenario, out, "--jobs", "2"))
    assert r.returncode == 0, r.stderr
    (out / "stdout.txt").write_text(r.stdout)
    return out


def test_every_policy_runs_the_same_trials(tiny_frontier):
    trials = rows(tiny_frontier / "trials.csv")
    assert [(r["policy"], r["setting"], r["trial"], r["seed"]) for r in trials] == \
        [(p, s, str(i), str(3 + i)) for p, s in POLICIES for i in range(TRIALS)]
    by = {(r["policy"], r["setting"], r["trial"]): r for r in trials}
    for i in map(str, range(TRIALS)):  # the same drawn situation: the IOV saw the main-road vehicle at one time
        assert len({r["iov_first_sight_s"] for r in trials if r["trial"] == i}) == 1
        assert by[("cpwo", "", i)]["v2v_bytes"] == "0" and by[("cpw", "", i)]["active_share"] == "1.0"
        # periodic n = 1 is ACTIVE at every decision: cpw's trial, byte for byte
        cpw, every = by[("cpw", "", i)], by[("periodic", "1", i)]
        assert {k: v for k, v in every.items() if k not in ("policy", "setting", "mode", "point")} == \
            {k: v for k, v in cpw.items() if k not in ("policy", "setting", "mode", "point")}
        # n = 3: ACTIVE on a third of the decisions (decisions 0, 3, 6, ... of 18), a third of cpw's maps or so
        assert float(by[("periodic", "3", i)]["active_share"]) == pytest.approx(6 / 18)
        assert 0 < int(by[("periodic", "3", i)]["v2v_bytes"]) < int(cpw["v2v_bytes"])
        # the rule with a higher threshold is ACTIVE at least wherever the lower one is
        assert float(by[("rule", "0.9", i)]["active_share"]) >= float(by[("rule", "0.3", i)]["active_share"])


def test_frontier_csv_summarises_each_policy(tiny_frontier):
    table = rows(tiny_frontier / "frontier.csv")
    assert tuple(table[0]) == FRONTIER_COLUMNS
    assert [(r["policy"], r["setting"]) for r in table] == POLICIES
    assert [r["key"] for r in table] == (["planner.model.r_comm"] * 2 + ["planner.rule_normal_below"] * 2
                                         + ["planner.periodic_every"] * 2 + ["", ""])
    trials = rows(tiny_frontier / "trials.csv")
    for r in table:
        mine = [t for t in trials if t["point"] == r["point"]]
        assert int(r["trials"]) == len(mine) == TRIALS
        assert float(r["v2v_bytes"]) == pytest.approx(sum(int(t["v2v_bytes"]) for t in mine) / TRIALS)
        assert float(r["v2v_bytes_lo"]) <= float(r["v2v_bytes"]) <= float(r["v2v_bytes_hi"])
        clearance = [float(t["hazard_clearance_m"]) for t in mine]
        assert float(r["hazard_clearance_m"]) == pytest.approx(sum(clearance) / TRIALS)
        assert float(r["hazard_clearance_m_lo"]) <= float(r["hazard_clearance_m"]) <= float(r["hazard_clearance_m_hi"])
        assert int(r["ego_collision_trials"]) == sum(t["collided_with"] != "" for t in mine)
        assert 0.0 <= float(r["ego_collision_share_lo"]) <= float(r["ego_collision_share"]) \
            <= float(r["ego_collision_share_hi"]) <= 1.0
    meta = json.loads((tiny_frontier / "frontier.json").read_text())
    assert meta["kind"] == "cpod frontier" and meta["seeds"] == [3, 4] and meta["prices"] == [0.0, -1.0]
    assert [(e["policy"], e["label"]) for e in meta["results"]] == [
        ("cpod", "0"), ("cpod", "-1"), ("rule", "0.3"), ("rule", "0.9"), ("periodic", "n=1"), ("periodic", "n=3"),
        ("cpwo", ""), ("cpw", "")]
    printed = (tiny_frontier / "stdout.txt").read_text().splitlines()
    assert printed[0].split()[:3] == ["policy", "setting", "n"]
    assert [line.split()[:2] for line in printed[1:9]] == [["cpod", "0"], ["cpod", "-1"], ["rule", "0.3"],
                                                          ["rule", "0.9"], ["periodic", "n=1"], ["periodic", "n=3"],
                                                          ["cpwo", "-"], ["cpw", "-"]]
    assert any(line.startswith("frontier: 8 policies, 16 trials (16 run now in") for line in printed)


def test_report_draws_the_frontier(tiny_frontier, capsys):
    pytest.importorskip("matplotlib")
    assert eval_main(["report", str(tiny_frontier)]) == 0
    assert capsys.readouterr().out.split() == [str(tiny_frontier / "frontier.png")]
    data = (tiny_frontier / "frontier.png").read_bytes()
    assert data.startswith(b"\x89PNG") and len(data) > 20_000


def test_the_same_arguments_give_the_same_files_and_a_resume_runs_only_what_is_missing(small_sweep_scenario,
                                                                                      tiny_frontier, tmp_path):
    again = tmp_path / "jobs1"
    r = frontier_cli(*frontier_argv(small_sweep_scenario, again, "--jobs", "1", "--quiet"))
    assert r.returncode == 0 and r.stdout == "", r.stderr
    for name in FILES:
        assert (again / name).read_bytes() == (tiny_frontier / name).read_bytes(), name

    cut = tmp_path / "cut"
    shutil.copytree(tiny_frontier, cut)
    lines = (cut / "journal.csv").read_text().splitlines(keepends=True)
    (cut / "journal.csv").write_text("".join(lines[:-3]) + lines[-3][:10])  # 2 trials lost, 1 cut mid-line
    (cut / "frontier.csv").unlink()
    r = frontier_cli(*frontier_argv(small_sweep_scenario, cut, "--jobs", "1", "--resume"))
    assert r.returncode == 0, r.stderr
    assert "resume: 13 of 16 trials done (6 of 8 policies complete); running the 3 left" in r.stderr
    assert "(3 run now in" in r.stdout
    for name in FILES:
        assert (cut / name).read_bytes() == (tiny_frontier / name).read_bytes(), name


@pytest.mark.parametrize("change, says", [
    (["--prices", "0,0.5"], "cpod: error: --prices: 0.5 is no price (r_comm > 0 pays the ego to share)"),
    (["--prices", "0,abc"], "cpod: error: --prices: 'abc' is not a number"),
    (["--prices=0,-0.5,0"], "cpod: error: --prices: 0 is given twice"),
    (["--rule-thresholds", "0.5,1.5"], "cpod: error: --rule-thresholds: 1.5 is not a NORMAL belief within [0, 1]"),
    (["--periods", "0"], "cpod: error: --periods: 0 is not a whole number of decisions, at least 1"),
    (["--periods", "2.5"], "cpod: error: --periods: 2.5 is not a whole number of decisions, at least 1"),
    (["--trials", "0"], "cpod frontier: error: argument --trials: expected a positive number of trials, got 0"),
    (["--occlusion", "some"], "cpod: error: --occlusion: 'some' is not one of paper, hypotheses"),
    (["--scenario", "nope"], "cpod: error: --scenario: unknown scenario 'nope'"),
])
def test_bad_flags_are_one_line_and_exit_2(small_sweep_scenario, tmp_path, change, says, capsys):
    from cpod_common.runner.frontier_cli import main

    with pytest.raises(SystemExit) as e:
        raise SystemExit(main(frontier_argv(small_sweep_scenario, tmp_path / "bad") + change))
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and err.startswith(says), err
    assert not (tmp_path / "bad" / "frontier.json").exists()


def test_an_out_folder_of_another_frontier_is_refused(tiny_frontier, small_sweep_scenario, capsys):
    from cpod_common.runner.frontier_cli import main

    assert main(frontier_argv(small_sweep_scenario, tiny_frontier, "--quiet")) == 2
    assert "not empty: give --resume to finish it, or --force" in capsys.readouterr().err
    assert main(frontier_argv(small_sweep_scenario, tiny_frontier, "--quiet", "--resume", "--periods", "1,4")) == 2
    err = capsys.readouterr().err
    assert err.startswith("cpod: error: --resume:") and "holds another frontier (its policies differs)" in err
    assert err.count("\n") == 1


def test_the_cpod_command_has_the_subcommand():
    r = subprocess.run([sys.executable, "-m", "cpod_common.runner.cli", "frontier", "--help"], capture_output=True,
                       text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0 and "--rule-thresholds" in r.stdout and "--periods" in r.stdout


def test_the_same_files_on_a_dask_cluster(small_sweep_scenario, tiny_frontier, tmp_path):
    distributed = pytest.importorskip("distributed", reason="cpod[dask] is not installed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        out = tmp_path / "dask"
        r = frontier_cli(*frontier_argv(small_sweep_scenario, out, "--scheduler", c.scheduler_address, "--quiet"))
    assert r.returncode == 0, r.stderr
    for name in FILES:
        assert (out / name).read_bytes() == (tiny_frontier / name).read_bytes(), name
