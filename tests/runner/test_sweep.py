"""``cpod sweep`` on the local process pool: the CSVs of a 2 × 2 grid and their figures, a resumed sweep equal to
an uninterrupted one, and bad arguments refused in one line (exit 2). The tiny sweep is conftest's."""

import csv
import signal
import time

import pytest

from cpod_common.runner.eval_cli import main as eval_main
from cpod_common.runner.service_agents import ego_agent_import_error
from cpod_common.runner.sweep_report import FIGURES
from tests.conftest import SWEEP_CSVS, TINY_TRIALS, sweep_argv, sweep_cli

pytestmark = pytest.mark.skipif(ego_agent_import_error() is not None, reason="the ego's planner does not import")
MODES = ("cpod", "cpwo", "cpw")
KEYS = ("vehicles.hidden.speed_mps", "buildings.corner_sw.setback_m")


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_every_point_is_a_paired_eval_of_its_scenario(tiny_sweep):
    trials = rows(tiny_sweep / "trials.csv")
    assert len(trials) == 4 * len(MODES) * TINY_TRIALS
    settings = {(r["point"], r[KEYS[0]], r[KEYS[1]]) for r in trials}
    assert settings == {("0", "9.0", "0.0"), ("1", "9.0", "2.0"), ("2", "10.0", "0.0"), ("3", "10.0", "2.0")}
    assert {(r["mode"], r["trial"], r["seed"]) for r in trials if r["point"] == "2"} == \
        {(m, str(i), str(3 + i)) for m in MODES for i in range(TINY_TRIALS)}  # the same seeds at every point
    for r in trials:  # every trial poses the question: the IOV saw the main-road vehicle first and gave way
        assert r["obstacle"] == "hidden" and float(r["info_lead_s"]) > 0 and r["iov_event_s"] != ""
    cpwo = [r for r in trials if r["mode"] == "cpwo"]
    assert all(r["v2v_bytes"] == "0" for r in cpwo) and all(r["active_share"] == "1.0" for r in trials if r["mode"] == "cpw")
    # the setback lets the ego see the main road sooner: its own first sight comes earlier, its lead shrinks
    lead = {(r["point"], r["trial"]): float(r["info_lead_s"]) for r in cpwo}
    assert all(lead[("1", str(i))] < lead[("0", str(i))] for i in range(TINY_TRIALS))


def test_points_and_pairs_summarise_the_trials(tiny_sweep):
    trials = rows(tiny_sweep / "trials.csv")
    points = rows(tiny_sweep / "points.csv")
    assert [(r["point"], r["mode"]) for r in points] == [(str(p), m) for p in range(4) for m in MODES]
    for p in points:
        mine = [t for t in trials if t["point"] == p["point"] and t["mode"] == p["mode"]]
        assert int(p["trials"]) == TINY_TRIALS
        assert float(p["moc_m"]) == pytest.approx(sum(float(t["moc_m"]) for t in mine) / TINY_TRIALS)
        assert float(p["moc_m_lo"]) <= float(p["moc_m"]) <= float(p["moc_m_hi"])
        assert int(p["collision_trials"]) == sum(int(t["collisions"]) > 0 for t in mine)
        assert float(p["info_lead_s_median"]) == pytest.approx(sorted(float(t["info_lead_s"]) for t in mine)[0] / 2
                                                               + sorted(float(t["info_lead_s"]) for t in mine)[1] / 2)
    pairs = rows(tiny_sweep / "pairs.csv")
    assert [(r["point"], r["pair"]) for r in pairs] == [(str(p), x) for p in range(4)
                                                         for x in ("cpw-cpwo", "cpod-cpw", "cpod-cpwo")]
    by = {(t["point"], t["mode"], t["trial"]): t for t in trials}
    for r in pairs:
        a, b = r["pair"].split("-")
        diffs = [float(by[(r["point"], a, str(i))]["moc_m"]) - float(by[(r["point"], b, str(i))]["moc_m"])
                 for i in range(TINY_TRIALS)]
        assert float(r["moc_m_diff"]) == pytest.approx(sum(diffs) / TINY_TRIALS)
    assert "cpw-cpwo" in (tiny_sweep / "stdout.txt").read_text() and "trials/s" in (tiny_sweep / "stdout.txt").read_text()


def test_report_draws_the_heat_maps(tiny_sweep, capsys):
    assert eval_main(["report", str(tiny_sweep)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(tiny_sweep / f) for f in FIGURES]
    for f in FIGURES:
        data = (tiny_sweep / f).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 20_000


def journal_rows(out):
    path = out / "journal.csv"
    return path.read_text().splitlines()[1:] if path.is_file() else []


def test_a_stopped_sweep_resumes_with_only_the_missing_trials_and_the_same_csvs(small_sweep_scenario, tiny_sweep,
                                                                               tmp_path):
    out = tmp_path / "stopped"
    proc = sweep_cli(*sweep_argv(small_sweep_scenario, out, "--jobs", "1"), popen=True)
    deadline = time.monotonic() + 240
    while len(journal_rows(out)) < len(MODES) * TINY_TRIALS + 1 and time.monotonic() < deadline:  # point 0 and more
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)  # Ctrl-C
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "--resume runs the rest" in err.splitlines()[-1]
    before = journal_rows(out)
    assert len(MODES) * TINY_TRIALS < len(before) < 24 and not (out / "trials.csv").exists()

    r = sweep_cli(*sweep_argv(small_sweep_scenario, out, "--jobs", "2", "--resume"))
    assert r.returncode == 0, r.stderr
    assert f"resume: {len(before)} of 24 trials done (1 of 4 points complete); running the {24 - len(before)} left" in r.stderr
    after = journal_rows(out)
    assert after[:len(before)] == before and len(after) == 24  # nothing done before ran again
    assert f"{24 - len(before)} run now" in r.stdout
    for name in SWEEP_CSVS:
        assert (out / name).read_bytes() == (tiny_sweep / name).read_bytes(), name
    again = sweep_cli(*sweep_argv(small_sweep_scenario, out, "--resume", "--quiet"))  # a finished sweep: nothing runs
    assert again.returncode == 0 and again.stderr == ""
    assert (out / "trials.csv").read_bytes() == (tiny_sweep / "trials.csv").read_bytes()


def test_a_journal_line_cut_short_is_run_again(small_sweep_scenario, tiny_sweep, tmp_path):
    import shutil

    out = tmp_path / "cut"
    shutil.copytree(tiny_sweep, out)
    text = (out / "journal.csv").read_text()
    (out / "journal.csv").write_text(text[:-25])  # the last trial's line, cut mid-write
    r = sweep_cli(*sweep_argv(small_sweep_scenario, out, "--jobs", "1", "--resume"))
    assert r.returncode == 0, r.stderr
    assert "resume: 23 of 24 trials done (3 of 4 points complete); running the 1 left" in r.stderr
    assert (out / "journal.csv").read_text().count("\n") == 25
    assert (out / "trials.csv").read_bytes() == (tiny_sweep / "trials.csv").read_bytes()


@pytest.mark.parametrize("change, says", [
    (["--vary", "vehicles.hidden.sped_mps=1:2:2"], "cpod: error: --vary vehicles.hidden.sped_mps: unknown key "
                                                   "'sped_mps' in vehicles[]; did you mean 'speed_mps'?"),
    (["--vary", "vehicles.hidden.route=1:2:2"], "cpod: error: --vary vehicles.hidden.route: a range of numbers "
                                                "cannot set it: it is a string"),
    (["--vary", "sim.max_time_s=5:9:0"], "cpod: error: --vary sim.max_time_s=5:9:0: N = 0: give at least one value"),
    (["--vary", "sim.max_time_s=five:9:2"], "cpod: error: --vary sim.max_time_s=five:9:2: LO must be a number"),
    (["--trials", "0"], "cpod sweep: error: argument --trials: expected a positive number of trials, got 0"),
    (["--modes", "cpod,nope"], "cpod: error: --modes: unknown mode 'nope'"),
])
def test_bad_arguments_are_one_line_and_exit_2(small_sweep_scenario, tmp_path, change, says, capsys):
    from cpod_common.runner.sweep_cli import main

    argv = sweep_argv(small_sweep_scenario, tmp_path / "bad") + change
    with pytest.raises(SystemExit) as e:
        raise SystemExit(main(argv))
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and err.startswith(says), err
    assert not (tmp_path / "bad" / "journal.csv").exists()


def test_an_out_folder_of_another_sweep_is_refused(tiny_sweep, small_sweep_scenario, capsys):
    from cpod_common.runner.sweep_cli import main

    assert main(sweep_argv(small_sweep_scenario, tiny_sweep, "--quiet")) == 2
    assert "not empty: give --resume to finish it, or --force" in capsys.readouterr().err
    assert main(sweep_argv(small_sweep_scenario, tiny_sweep, "--quiet", "--resume", "--seed", "4")) == 2
    err = capsys.readouterr().err
    assert err.startswith("cpod: error: --resume:") and "its seed is 3, here 4" in err and err.count("\n") == 1


def test_report_of_an_unfinished_sweep_says_so(tmp_path, capsys):
    (tmp_path / "sweep.json").write_text('{"axes": [{"keys": ["a"], "values": [1]}]}')
    assert eval_main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the sweep has not finished (no points.csv): run it again with --resume" in err
