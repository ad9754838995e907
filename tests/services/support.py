"""Helpers for the service tests: real processes, real Zenoh sessions on loopback, free ports, unique run ids.

No Zenoh session is opened in the pytest process itself (a fork after a session opens hangs the child).
"""

import contextlib
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cpod_common.runner.launcher import free_ports
from cpod_common.runner.service_agents import PLANNER_MODES, ego_agent_import_error

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
EGO_AGENT_ERROR = ego_agent_import_error()
# the ego modes every full-run test goes through: the planner's modes join once EgoAgent imports
RUN_MODES = ["driver"] + (list(PLANNER_MODES) if EGO_AGENT_ERROR is None else [])
needs_planner = pytest.mark.skipif(EGO_AGENT_ERROR is not None,
                                   reason=f"cpod_common.planning.ego_agent does not import yet ({EGO_AGENT_ERROR})")


def run_id(tag: str) -> str:
    return f"t-{tag}-{secrets.token_hex(3)}"


def env(**extra) -> dict:
    e = {k: v for k, v in os.environ.items() if not k.startswith("CPOD_")}
    e["PYTHONPATH"] = str(ROOT) + os.pathsep + e.get("PYTHONPATH", "")
    e["PYTHONUNBUFFERED"] = "1"
    e.update({k: str(v) for k, v in extra.items()})
    return e


def cpod(*args, timeout=120, **env_extra) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "cpod_common.runner.cli", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT, env=env(**env_extra))


def run_results(tmp_path: Path, *args, timeout=120) -> dict:
    out = tmp_path / "run"
    r = cpod("run", "--out", str(out), "--quiet", *args, timeout=timeout)
    assert r.returncode == 0, f"cpod run {' '.join(args)} failed:\n{r.stdout}\n{r.stderr}"
    return json.loads((out / "results.json").read_text())


def ego_report(tmp_path: Path) -> dict:
    return json.loads((tmp_path / "run" / "ego.json").read_text())


def wait_listening(port: int, proc: subprocess.Popen, timeout=15.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"exited early with {proc.returncode}: {proc.stderr.read() if proc.stderr else ''}"
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"nothing listens on {port} after {timeout} s")


def alive(pid: int) -> bool:
    """Whether a process with this pid still exists."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def stop(proc: subprocess.Popen, sig=signal.SIGTERM, timeout=10.0):
    """Signal a child and reap it; returns (exit code, seconds it took)."""
    t = time.monotonic()
    proc.send_signal(sig)
    try:
        code = proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise AssertionError(f"still running {timeout} s after {signal.Signals(sig).name}")
    return code, time.monotonic() - t


@contextlib.contextmanager
def router_process(*args: str):
    """A Python Zenoh router (``cpod router`` and its flags) as its own process on a free loopback port; yields
    the port, and checks that it stopped cleanly."""
    (port,) = free_ports(1)
    proc = subprocess.Popen([PY, "-m", "cpod_common.runner.cli", "router", *args, "--listen", f"tcp/127.0.0.1:{port}"],
                            cwd=ROOT, env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_listening(port, proc)
        yield port
    finally:
        code, _ = stop(proc)
        assert code == 0, proc.stderr.read()


# tests: a small DESPOT budget, still deterministic; the paper's occlusion model, whose cpod goes ACTIVE part of
# the time (the metering, hostile and parity tests need maps to flow in cpod mode; "hypotheses" rarely buys one)
FAST_PLANNER = ("\n[planner]  # tests: a small DESPOT budget, still deterministic\nmax_trials = 5\nnum_scenarios = 20\n"
                "search_depth = 10\nocclusion = \"paper\"\n")


def fast_scenario(name: str, folder: Path) -> Path:
    """The scenario with a small planner budget (when it sets none), so a planning run takes seconds."""
    from cpod_common.world import scenarios

    src = scenarios.resolve(name)
    text = src.read_text()
    path = folder / f"{name}.toml"
    has_table = any(ln.split("#")[0].strip() == "[planner]" for ln in text.splitlines())  # [planner.model] is not
    path.write_text(text if has_table else text + FAST_PLANNER)
    return path


class RunCache:
    """Each (scenario, mode, seed, engine) is run once per test session and shared by the tests."""

    def __init__(self, folder: Path):
        self.folder = folder
        self.runs: dict = {}

    def get(self, scenario: str, mode: str, seed: int = 1, in_process: bool = False):
        key = (scenario, mode, seed, in_process)
        if key not in self.runs:
            out = self.folder / "-".join(map(str, key))
            path = fast_scenario(scenario, self.folder)
            args = ["run", "--scenario", str(path), "--ego-mode", mode, "--seed", str(seed), "--out", str(out), "--quiet",
                    "--run-id", run_id(mode)] + (["--in-process"] if in_process else [])
            r = cpod(*args, timeout=180)
            assert r.returncode == 0, f"cpod {' '.join(args)} failed:\n{r.stdout}\n{r.stderr}"
            res = json.loads((out / "results.json").read_text())
            ego = json.loads((out / "ego.json").read_text()) if (out / "ego.json").is_file() else None
            self.runs[key] = (res, ego)
        return self.runs[key]


def strip_wall(decisions: list[dict]) -> list[dict]:
    """Decisions without the planner's wall time (the only field that may differ between engines)."""
    return [{**d, "planner": {k: v for k, v in d["planner"].items() if k != "time_s"}} for d in decisions]


__all__ = ["free_ports", "PY", "ROOT", "RUN_MODES", "needs_planner", "run_id", "env", "cpod", "run_results",
           "ego_report", "wait_listening", "stop", "strip_wall", "router_process"]
