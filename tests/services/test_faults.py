"""Faults (docs/faults.md), with real processes and real Zenoh: a vehicle killed mid-run, the ego killed, a signal
to `cpod run`, and a lossy, late V2V link."""

import json
import os
import queue
import signal
import subprocess
import threading
import time

import pytest

from .support import PY, ROOT, alive, env, fast_scenario, needs_planner, run_id

RUN_TIMEOUT_S = 120  # no test waits longer than this for a run


def short_scenario(folder, name="t_junction", max_time_s=15.0):
    """The scenario, with a shorter time limit (and a small planner budget): a faulty run ends sooner."""
    path = fast_scenario(name, folder)
    text = path.read_text()
    assert "max_time_s = 40.0" in text
    path.write_text(text.replace("max_time_s = 40.0", f"max_time_s = {max_time_s}"))
    return path


class Run:
    """`cpod run` in the background; its stdout lines (the world's line per simulated second) in a queue."""

    def __init__(self, tmp_path, *args):
        self.out = tmp_path / "run"
        self.proc = subprocess.Popen([PY, "-m", "cpod_common.runner.cli", "run", "--out", str(self.out),
                                      "--run-id", run_id("fault"), *args],
                                     cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue = queue.Queue()
        self.stdout: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.stdout.append(line)
            self.lines.put(line)

    def wait_sim_time(self, t: float, timeout=60.0) -> None:
        """Until the world prints its line for simulated time t [s]."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            cells = line.split()
            if cells and cells[0] == f"{t:.1f}":
                return
        raise AssertionError(f"the run did not reach t = {t} s: {''.join(self.stdout)[-2000:]}")

    def pids(self) -> dict[str, int]:
        return {n: int(p) for n, p in (l.split() for l in (self.out / "logs" / "pids.txt").read_text().splitlines())}

    def wait(self, timeout=RUN_TIMEOUT_S) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"cpod run still running after {timeout} s")

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        try:
            pids = self.pids()
        except OSError:
            return
        for pid in pids.values():  # never leave a service behind, even when a test fails
            try:
                os.killpg(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    def results(self) -> dict:
        return json.loads((self.out / "results.json").read_text())

    def stderr(self) -> str:
        return self.proc.stderr.read()


@pytest.fixture
def started(tmp_path):
    runs = []

    def start(*args):
        runs.append(Run(tmp_path, *args))
        return runs[-1]

    yield start
    for r in runs:
        r.kill()


def rows(path):
    pytest.importorskip("pyarrow", reason="rerun.chunk.RrdReader needs pyarrow (dev extra)")
    from cpod_common.runner import recording as R

    return R.read_rows(path)


def texts(recorded, entity):
    return [r["TextLog:text"][0] for r in recorded.get(entity, []) if not r["static"]]


# ------------------------------------------------------------------------------------------ a vehicle killed
def test_a_killed_iov_is_seen_by_the_ego_within_a_second_and_the_run_completes(started, tmp_path):
    path = short_scenario(tmp_path)
    run = started("--scenario", str(path), "--ego-mode", "probe-always", "--seed", "1", "--clock", "lockstep")
    run.wait_sim_time(2.0)
    iov_pid = run.pids()["iov-iov"]
    killed_at = time.clock_gettime(time.CLOCK_MONOTONIC)  # the clock every process of this host shares
    os.kill(iov_pid, signal.SIGKILL)
    code = run.wait()
    err = run.stderr()
    assert code == 0, err
    res = run.results()
    (event,) = res["events"]
    assert event["kind"] == "vehicle_lost" and event["vehicle"] == "iov"
    assert 20 <= event["tick"] <= 40, event
    assert res["lost"] == {"iov": event["tick"]} and not res["partial"] and res["ticks_done"] == res["ticks"] == 150
    assert res["collided_with"] == [] and not any("ego" in c[1:] for c in res["contacts"]), res["contacts"]
    assert res["late"] == []  # the world never waited for the dead car: it brakes it to a stop itself
    # the ego noticed, within a second, and no map of the IOV came after
    ego = json.loads((run.out / "ego.json").read_text())
    lost = ego["lost"]["iov"]
    assert 0.0 <= lost["monotonic"] - killed_at < 1.0, lost
    assert max(r[2] for r in ego["received"] if r[1] == "iov") <= lost["tick"]
    logs = {n: (run.out / "logs" / f"{n}.log").read_text() for n in ("world", "ego", "v2v_bridge")}
    assert "no link report" not in logs["ego"] and "no uplink report" not in logs["ego"]  # it waited for nothing
    assert "no Control from" not in logs["world"] and "no map from" not in logs["v2v_bridge"]
    assert "was killed by SIGKILL" in err
    # the event in the recording; the dead car stopped and stayed there
    recorded = rows(run.out / "recording.rrd")
    assert any(f"tick {event['tick']}: vehicle lost: iov" in t for t in texts(recorded, "/events/world"))
    speeds = [r["Scalars:scalars"][0] for r in recorded["/plots/motion/iov_speed"] if not r["static"]]
    assert speeds[-1] == 0.0 and speeds[event["tick"] + 30:] == [0.0] * len(speeds[event["tick"] + 30:])


def test_the_killed_ego_ends_the_run_at_the_tick_timeout_with_partial_results(started, tmp_path):
    path = short_scenario(tmp_path)
    run = started("--scenario", str(path), "--ego-mode", "driver", "--seed", "1", "--clock", "lockstep",
                  "--tick-timeout-s", "1.5")
    run.wait_sim_time(1.0)
    pids = run.pids()
    t = time.monotonic()
    os.kill(pids["ego"], signal.SIGKILL)
    code = run.wait(60)
    took = time.monotonic() - t
    err = run.stderr()
    assert code == 4, err
    assert 1.5 <= took < 15, took  # the tick timeout, the end of the run, the merge
    assert "lost the ego (ego/ego: no liveliness token, no Control within 1.5 s)" in err
    res = run.results()
    assert res["partial"] and res["end_reason"] == "ego_lost" and res["ticks_done"] == res["ticks"] >= 10
    # noticed while waiting for Control k (the ego died before sending it), or for k - 1 (after sending it)
    (event,) = res["events"]
    assert event["kind"] == "vehicle_lost" and event["vehicle"] == "ego"
    assert res["ticks_done"] - 1 <= event["tick"] <= res["ticks_done"] and res["lost"] == {"ego": event["tick"]}
    assert not any(alive(p) for p in pids.values())
    assert f"partial results: {res['ticks_done']} ticks done (ego_lost)" in "".join(run.stdout)
    recorded = rows(run.out / "recording.rrd")  # merged, the killed ego's own file included
    assert any("vehicle lost: ego" in t for t in texts(recorded, "/events/world"))
    assert any("the ego was lost" in t for t in texts(recorded, "/events/world"))


# ------------------------------------------------------------------------------------------ a signal
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_run_leaves_partial_results_a_readable_recording_and_no_process(started, tmp_path, sig):
    run = started("--scenario", str(short_scenario(tmp_path)), "--ego-mode", "driver", "--seed", "1",
                  "--clock", "lockstep")
    run.wait_sim_time(1.0)
    pids = run.pids()
    run.proc.send_signal(sig)
    code = run.wait(30)
    assert code == 128 + sig
    assert len(pids) == 6 and not any(alive(p) for p in pids.values())
    res = run.results()
    assert res["partial"] and res["interrupted"] and res["end_reason"] == "signal"
    assert res["ticks_done"] == res["ticks"] >= 10 and res["events"] == []
    recorded = rows(run.out / "recording.rrd")  # Rerun's own reader opens it
    ticks = {r["tick"] for r in recorded["/world/vehicles/ego"] if not r["static"]}
    assert set(range(res["ticks"] + 1)) <= ticks
    assert any("stopped by a signal" in t for t in texts(recorded, "/events/world"))


# ------------------------------------------------------------------------------------------ a lossy, late link
def test_a_lossy_late_link_delivers_fewer_maps_two_ticks_late(started, tmp_path):
    path = short_scenario(tmp_path, "t_junction_lossy", max_time_s=8.0)
    run = started("--scenario", str(path), "--ego-mode", "probe-always", "--seed", "1", "--quiet", "--no-recording")
    assert run.wait() == 0, run.stderr()
    res = run.results()
    ego = json.loads((run.out / "ego.json").read_text())
    # subscribed while acting on tick 0: the IOV sends its map of every later map tick ([v2v] map_period_s)
    every = round(0.5 / 0.1)
    sent = len(range(every, res["ticks"], every))
    got = ego["v2v_messages"]
    assert 0.5 * sent < got < 0.85 * sent, (got, sent)  # 30 % lost
    assert {r[2] % every for r in ego["received"]} == {0}  # only maps of map ticks
    # 200 ms = 2 ticks late: the map of tick k is delivered at k + 2, which the bridge does once every Control
    # of k + 1 is in, so it arrives while the ego holds tick k + 1 or k + 2 (on a perfect link: k - 1 or k)
    assert {r[0] - r[2] for r in ego["received"]} <= {1, 2}
    assert res["v2v_bytes_bridge"] == res["v2v_bytes_ego"] and res["collisions"] == 0


# ------------------------------------------------------------------------------------------ the ego's hook
@needs_planner
def test_the_ego_agent_plans_on_board_only_once_the_iov_is_unavailable(tmp_path):
    from cpod_common.world import scenarios
    from cpod_common.planning.ego_agent import EgoAgent
    from cpod_common.world.truth import World

    sc = scenarios.load(fast_scenario("t_junction", tmp_path))
    trial = sc.draw(1)
    agent = EgoAgent(sc, trial.vehicles["ego"], "cpw", 1)  # cpw: always ACTIVE
    frame = World(sc, trial).sensor_frames()["ego"]
    agent.act(frame, {})
    assert agent.last_decision.a_cpod == "ACTIVE" and agent.v2v_sources() == ("iov",)
    agent.set_cooperative_available("iov", False)
    assert agent.v2v_sources() == ()
    assert agent.decide(frame).a_cpod == "DEACTIVE" and agent.v2v_sources() == ()
    agent.set_cooperative_available("iov", True)
    assert agent.decide(frame).a_cpod == "ACTIVE"


def test_a_lossy_link_is_refused_in_process_where_the_link_is_perfect():
    from .support import cpod

    r = cpod("run", "--scenario", "t_junction_lossy", "--in-process", "--ego-mode", "driver", timeout=60)
    assert r.returncode == 2 and "loss 0.3 and delay 200 ms" in r.stderr and "--in-process" in r.stderr
    r = cpod("eval", "--scenario", "t_junction_lossy", "--modes", "driver", "--trials", "1", timeout=60)
    assert r.returncode == 2 and "add --distributed" in r.stderr
