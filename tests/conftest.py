import pytest

from cpod_common.planning import cpod_kernels
from cpod_common.world import scenarios
from cpod_common.planning.pomdp import tree_kernels


@pytest.fixture(scope="session", autouse=True)
def compiled_planner():
    """Compile the planner's kernels and the solver's (or load numba's cache) before any test starts a service
    process, so no ego pays a first compile inside a run's start-up timeout."""
    cpod_kernels.warm_up()
    tree_kernels.warm_up()


@pytest.fixture(scope="session")
def t_junction():
    return scenarios.load("t_junction")


@pytest.fixture(scope="session")
def single_lane():
    return scenarios.load("single_lane")


# A tiny sweep of the small-budget T-junction (tests/runner/test_evaluation.py's small_scenario): a 2 × 2 grid, 2 trials,
# the three modes the heat maps compare. test_sweep.py runs it on the local pool; test_dask_trials.py on Dask.
TINY_VARIES = ("vehicles.hidden.speed_mps=9:10:2", "buildings.corner_sw.setback_m=0:2:2")
TINY_TRIALS = 2
SWEEP_CSVS = ("trials.csv", "points.csv", "pairs.csv")


def sweep_argv(scenario, out, *extra) -> list[str]:
    argv = ["sweep", "--scenario", str(scenario), "--trials", str(TINY_TRIALS), "--seed", "3", "--out", str(out),
            "--progress-every-s", "0", "--modes", "cpod,cpwo,cpw"]
    for v in TINY_VARIES:
        argv += ["--vary", v]
    return argv + list(extra)


def sweep_cli(*args, timeout=300, popen=False):
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {k: v for k, v in os.environ.items() if not k.startswith("CPOD_")}
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = [sys.executable, "-m", "cpod_common.runner.sweep_cli", *args]
    if popen:  # a Ctrl-C reaches it, even when the tests run where SIGINT is ignored (a shell's background job)
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=root, env=env,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=root, env=env)


@pytest.fixture(scope="session")
def small_sweep_scenario(tmp_path_factory):
    from tests.runner.test_evaluation import small_scenario

    return small_scenario(tmp_path_factory.mktemp("sweep-scenario"))


@pytest.fixture(scope="session")
def tiny_sweep(small_sweep_scenario, tmp_path_factory):
    """The tiny sweep run uninterrupted on 2 local processes: its folder."""
    out = tmp_path_factory.mktemp("sweep") / "local"
    r = sweep_cli(*sweep_argv(small_sweep_scenario, out, "--jobs", "2"))
    assert r.returncode == 0, r.stderr
    (out / "stdout.txt").write_text(r.stdout)
    return out
