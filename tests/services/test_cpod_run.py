"""`cpod run`: every service its own process, each a client of the run's own router on loopback, to the end of
the run."""

import signal
import subprocess
import time

import pytest

from .support import PY, ROOT, RUN_MODES, alive, env, run_id

RESULT_KEYS = ("scenario", "mode", "seed", "ticks", "collisions", "boc_m", "moc_m", "time_to_goal_s", "active_share",
               "v2v_bytes_bridge", "v2v_bytes_ego", "decisions", "late", "contacts", "collision_pairs", "collided_with",
               "hazard", "hazard_clearance_m", "hazard_boc_m", "hazard_boc_by_user_m", "clearance_by_user_m",
               "distance_m", "mean_speed_mps")


@pytest.mark.parametrize("mode", RUN_MODES)
@pytest.mark.parametrize("scenario", ["t_junction", "single_lane"])
def test_a_lockstep_run_completes(runs, scenario, mode):
    res, ego = runs.get(scenario, mode)
    for key in RESULT_KEYS:
        assert key in res
    assert res["scenario"] == scenario and res["mode"] == mode and res["seed"] == 1
    assert res["engine"] == "distributed" and res["clock"] == "lockstep"
    assert res["ticks"] > 50 and res["late"] == [] and not res["interrupted"]
    assert res["v2v_bytes_bridge"] == res["v2v_bytes_ego"] == ego["v2v_bytes"]
    assert res["attacks_seen"] == {"forged_token": 0, "unauthorised_subscription": 0, "forged_link_request": 0,
                                   "forged_map": 0}  # a clean run: no honest message looks like an attack
    assert (len(res["decisions"]) > 0) == (mode != "driver")
    # the hazard is measured footprint to footprint, and the ego's progress (results.json through summary())
    hazard = {"t_junction": "hidden", "single_lane": "front"}[scenario]
    assert res["hazard"] == hazard == res["situation"]["obstacle"] and res["collided_with"] == []
    assert set(res["clearance_by_user_m"]) == {"iov", hazard} and res["hazard_clearance_m"] > 0.0
    assert res["distance_m"] > 0.0 and res["mean_speed_mps"] == pytest.approx(res["distance_m"] / (res["ticks"] * 0.1))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_every_child(sig, tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([PY, "-m", "cpod_common.runner.cli", "run", "--clock", "realtime", "--ego-mode", "driver",
                             "--out", str(out), "--run-id", run_id("sig")],
                            cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # the world's first line per simulated second: the run is going
            line = proc.stdout.readline()
            if line.strip()[:3] == "1.0":
                break
        else:
            raise AssertionError("the run did not start")
        pids = [int(l.split()[1]) for l in (out / "logs" / "pids.txt").read_text().splitlines()]
        t = time.monotonic()
        proc.send_signal(sig)
        code = proc.wait(15)
        took = time.monotonic() - t
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 128 + sig and took < 8
    assert len(pids) == 6 and not any(alive(p) for p in pids)  # the run's router and its five services
    assert "stopped by signal" in proc.stderr.read()
