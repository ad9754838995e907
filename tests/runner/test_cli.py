"""The ``cpod`` command as a user runs it: a subprocess, its output, its exit code."""

import json
import subprocess
import sys


def cpod(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cpod_common.runner.cli", *args], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def test_scenarios_lists_both():
    r = cpod("scenarios")
    assert r.returncode == 0
    assert "t_junction" in r.stdout and "single_lane" in r.stdout


def test_run_prints_a_line_per_second_and_writes_results(tmp_path):
    # the paper's occlusion model, whose cpod shares the IOV's map for a while on this seed
    from cpod_common.world import scenarios
    paper = tmp_path / "t_junction.toml"
    paper.write_text(scenarios.resolve("t_junction").read_text() + '\n[planner]\nocclusion = "paper"\n')
    r = cpod("run", "--scenario", str(paper), "--seed", "3", "--out", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    lines = [l for l in r.stdout.splitlines() if l.strip()[:1].isdigit()]
    assert len(lines) >= 10
    assert any(l.split()[-4:] == ["a_acc", "a_cpod", "P(iov", "NORMAL)"] for l in r.stdout.splitlines())  # header
    # each line ends with the ego's decision in force and its belief that the IOV drives NORMAL
    acts = [l.split()[-3:] for l in lines]
    assert all(a in ("ACCELERATE", "DECELERATE", "CONSTANT") and c in ("ACTIVE", "DEACTIVE") and 0 <= float(p) <= 1
               for a, c, p in acts), acts
    assert {c for _, c, _ in acts} == {"ACTIVE", "DEACTIVE"}  # seed 3 shares the IOV's map for a while
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    for key in ("scenario", "seed", "ticks", "collisions", "boc_m", "moc_m", "time_to_goal_s", "active_share"):
        assert key in res
    assert res["scenario"] == "t_junction" and res["seed"] == 3 and res["collisions"] == 0


def test_bad_input_exits_nonzero_with_a_one_line_reason(tmp_path):
    r = cpod("run", "--scenario", "nope")
    assert r.returncode == 2 and "unknown scenario 'nope'" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = cpod("run", "--seed", "minus")
    assert r.returncode == 2 and "--seed" in r.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[lanes]]\nid = "a"\npoints = [[0, 0]]\nspeed_limit_mps = 5\n')
    r = cpod("run", "--scenario", str(bad))
    assert r.returncode == 2 and "lanes[0].points" in r.stderr
    r = cpod("keygen", "--scenario", "nope", "--out", str(tmp_path / "keys"))
    assert r.returncode == 2 and "--scenario: unknown scenario 'nope'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "keys").exists()
