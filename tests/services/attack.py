"""A `cpod run` with `python -m cpod_common.runner.hostile --attach` beside it, and the comparison with a clean run."""

import json
import subprocess
import time
from pathlib import Path

from .support import EGO_AGENT_ERROR, PY, ROOT, env, fast_scenario, run_id, strip_wall

MODE = "cpod" if EGO_AGENT_ERROR is None else "probe-schedule"  # the ego listens to the IOV only some of the time
SEED = 1
START_DELAY_S = 10.0  # the world waits this long before tick 0, so the attack is on from the first ticks
# fields that differ between any two runs, or that an attack changes by design
ENGINE_ONLY = {"engine", "wall_s", "clock", "run_id", "manifest", "interrupted", "sim_s", "realtime_factor", "links", "ego_v2v",
               "stale_controls", "rejected", "attacks_seen"}


def attacked_run(folder: Path, tag: str, *hostile_args: str, mode: str = MODE, seed: int = SEED, beside=None):
    """(results.json, ego.json, the hostile's report, the run folder) of one run under attack. The hostile
    attaches to the run folder: it logs in with the run's credentials (an insider). ``beside(out)``: started
    at the same time, e.g. a stranger without credentials."""
    out = folder / tag
    path = fast_scenario("t_junction", folder)
    run = subprocess.Popen([PY, "-m", "cpod_common.runner.cli", "run", "--scenario", str(path), "--ego-mode", mode, "--seed",
                            str(seed), "--out", str(out), "--quiet", "--no-recording", "--run-id", run_id(tag)],
                           cwd=ROOT, env={**env(), "CPOD_START_DELAY_S": str(START_DELAY_S)},
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    hostile = None
    try:
        deadline = time.monotonic() + 60
        while not (out / "endpoints.json").is_file():
            assert run.poll() is None and time.monotonic() < deadline, run.communicate()
            time.sleep(0.05)
        time.sleep(0.05)  # written whole by now
        if beside is not None:
            beside(out)
        hostile = subprocess.Popen([PY, "-m", "cpod_common.runner.hostile", "--attach", str(out), "--out",
                                    str(out / "hostile.json"), *hostile_args], cwd=ROOT, env=env(),
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        stdout, stderr = run.communicate(timeout=300)
        assert run.returncode == 0, f"cpod run under attack failed:\n{stdout}\n{stderr}"
        hostile.wait(30)
        assert hostile.returncode == 0, hostile.stderr.read()
    finally:
        for p in (run, hostile):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
    read = lambda name: json.loads((out / name).read_text())  # noqa: E731
    return read("results.json"), read("ego.json"), read("hostile.json"), out


def assert_same_run(attacked: dict, clean: dict) -> None:
    """Decisions tick by tick, the Controls applied and every metric are those of the clean run."""
    a, c = dict(attacked), dict(clean)
    da, dc = strip_wall(a.pop("decisions")), strip_wall(c.pop("decisions"))
    first = next((i for i, (x, y) in enumerate(zip(da, dc)) if x != y), min(len(da), len(dc)))
    assert da == dc, (f"{len(da)} decisions against the clean run's {len(dc)}; the first that differs, #{first}:\n"
                      f"attacked {da[first] if first < len(da) else None}\nclean    {dc[first] if first < len(dc) else None}")
    assert a["controls_digest"] == c["controls_digest"]
    common = {k: v for k, v in a.items() if k not in ENGINE_ONLY}
    assert common == {k: v for k, v in c.items() if k not in ENGINE_ONLY}
