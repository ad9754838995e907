"""``cpod run``'s machinery: every service as its own child process on loopback, and the run's ``results.json``.

The local layout is closed, as a deployment is: a Zenoh router of the run's own (``cpod_common.wire.router``) on a
free loopback port, with fresh per-run passwords and the access-control list of cpod_common.runner.access_control
for this run id only, and every service a client of it, logged in as its own user. A process without the
run's credentials (in ``<out>/zenoh/``) cannot open a session there; one with them can do only what its
user may. Children are started with ``subprocess`` (never a fork after a Zenoh session opens), each in its
own process group; SIGINT or SIGTERM to the launcher sends SIGTERM to every child, then SIGKILL to any still
there after a grace period, so no child outlives the run. A vehicle or the bridge killed by a signal mid-run
does not stop the run: the world notices it through liveliness and decides (docs/faults.md); the launcher
also tells the world (a line on its stdin, ``--supervised``), so a child killed before tick 0, even before
its token was up, fails the start at once; and while the world has not logged :data:`WORLD_UP` yet (it is
still starting), the launcher fails the start itself (exit 3, and ``results.json`` from cpod_common.runner.cli). A
child that exits with an error of its own stops the run.

:class:`RunLog` builds ``results.json`` the same way for the world service and the in-process engine, so
the two can be compared field by field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..wire.messages import Control, Decision
from ..wire.transport import EXIT_STARTUP  # the world's exit code when the run could not start

GRACE_S = 5.0  # after SIGTERM, how long a child may take before SIGKILL [s]
FAILED_START_GRACE_S = 0.5  # the same when the start failed: nothing ran, nothing to save [s]
WORLD_UP = "every service of the run is up"  # the world's log line once it holds every token (before tick 0)
AFTER_WORLD_S = 10.0  # after the world exits, how long the others may take to notice the end [s]
ROUTER_READY_S = 15.0  # how long the run's router may take to listen before the run fails [s]


# ------------------------------------------------------------------------------------------ results.json
def finite_or_null(d):
    """Plain JSON values: an undefined metric (say, no time to goal) is written as null, as JSON has no NaN;
    numpy scalars become Python numbers and paths strings."""
    if isinstance(d, dict):
        return {k: finite_or_null(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [finite_or_null(v) for v in d]
    if hasattr(d, "item") and not isinstance(d, (str, bytes)) and getattr(d, "shape", None) == ():
        return finite_or_null(d.item())  # a numpy scalar
    if isinstance(d, float) and not math.isfinite(d):
        return None
    if isinstance(d, Path):
        return str(d)
    return d


def decision_dict(d: Decision) -> dict:
    return finite_or_null(dataclasses.asdict(d))


class RunLog:
    """What both engines record per tick: the Decisions, and a digest of every Control applied.

    ``digits``: the controls go into the digest to that many significant digits (None: exactly, ``repr``), for
    a digest that holds across CPU families, whose last bits differ (tests/test_behaviour_lock.py)."""

    def __init__(self, digits: int | None = None):
        self._digest = hashlib.sha256()
        self._show = repr if digits is None else (lambda v: f"{v:.{digits}g}")
        self.decisions: list[dict] = []

    def tick(self, k: int, controls: dict[str, Control | None], decision: Decision | None) -> None:
        show = self._show
        for vid in sorted(controls):
            c = controls[vid]
            self._digest.update(f"{k} {vid} {'held' if c is None else f'{show(c.acc)} {show(c.steer)}'}\n".encode())
        if decision is not None:
            self.decisions.append(decision_dict(decision))

    @property
    def controls_digest(self) -> str:
        return self._digest.hexdigest()

    def results(self, *, scenario: str, mode: str | None, seed: int, ticks: int, collisions: list, metrics: dict,
                late: list, v2v_bytes_bridge: int | None, v2v_bytes_ego: int | None, extra: dict,
                end_reason: str, partial: bool = False, events: list | None = None, lost: dict | None = None,
                error: str | None = None) -> dict:
        """``end_reason``: goal, collision, resolved, time_limit (``RunRecorder.end``), or (``partial``: stopped before the end, ``ticks_done``
        ticks stepped) signal, ego_lost; ``events``: the faults seen, e.g. ``{"tick": 31, "kind":
        "vehicle_lost", "vehicle": "iov"}``; ``lost``: vehicle or bridge id -> tick; ``error``: why the run ended
        early. docs/faults.md."""
        m = dict(metrics)
        m.pop("collisions", None)
        return {"scenario": scenario, "mode": mode, "seed": seed, "ticks": ticks, "collisions": len(collisions),
                "contacts": [list(c) for c in collisions], **m,  # the metrics' collision_pairs: distinct "a-b"
                "v2v_bytes_bridge": v2v_bytes_bridge, "v2v_bytes_ego": v2v_bytes_ego,
                "late": [list(x) for x in late], "controls_digest": self.controls_digest,
                "end_reason": end_reason, "partial": partial, "ticks_done": ticks, "events": list(events or []),
                "lost": dict(lost or {}), "error": error,
                "decisions": self.decisions, **extra}


# ------------------------------------------------------------------------------------------ processes
def free_ports(n: int) -> list[int]:
    """n distinct free TCP ports on loopback (bound together, then released)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@dataclass
class ServiceSpec:
    name: str  # router, world, v2v_bridge, ego, iov-<vid>
    argv: list[str]
    inherit_stdout: bool = False  # the world's line per simulated second goes to the user
    ready_port: int | None = None  # the router: the others start once it listens there
    notices: bool = False  # the world: the launcher's notices on its stdin


def closed_network(scenario, run_id: str, out: Path, latency_probe: bool = False) -> tuple[Path, int, Path]:
    """The run's own router config and credentials in ``<out>/zenoh/``: a fresh password per user (0600), the
    dictionary, and ``router.json5`` with the access-control list of this run id on a free loopback port.
    Returns (the credentials folder, the router's port, the config)."""
    from . import access_control

    folder = out / "zenoh"
    dictionary = access_control.write_credentials(folder, {u: access_control.new_password()
                                                           for u in access_control.users(scenario)})
    (port,) = free_ports(1)
    conf = access_control.router_config(scenario, [f"tcp/127.0.0.1:{port}"], str(dictionary.resolve()),
                                        ns=f"cpod/{run_id}", latency_probe=latency_probe)
    config = folder / "router.json5"
    config.write_text(json.dumps(conf, indent=2) + "\n")
    return folder, port, config


def local_services(scenario, *, scenario_arg: str, run_id: str, seed: int, mode: str, clock: str, out: Path,
                   tick_timeout_s: float, python: str = sys.executable, extra: dict[str, list[str]] | None = None,
                   record: bool = False, rerun_connect: str | None = None,
                   key_dir: Path | None = None, latency_probe: bool = False) -> list[ServiceSpec]:
    """The command lines of the run's router and of every service of one local run, its clients on loopback.

    ``record``: the world, the bridge and the ego each save ``<out>/<service>.rrd`` (see
    :func:`merge_recording`); ``rerun_connect``: they also stream to the viewer at that URL. ``key_dir``: the
    run's keys (docs/security.md); without it (nor ``CPOD_KEY_DIR``), fresh ones are made in ``<out>/keys``.
    ``latency_probe``: the access control also lets the vehicles' latency probe through (benchmarks).
    ``<out>/endpoints.json`` names the run id, the router's endpoint and the credentials folder (``python -m
    cpod_common.runner.hostile --attach <out>`` reads it: whoever reads that folder is an insider of the run)."""
    from .access_control import password_file
    from ..wire.roster import members

    out.mkdir(parents=True, exist_ok=True)
    key_dir = key_dir or (Path(os.environ["CPOD_KEY_DIR"]) if os.environ.get("CPOD_KEY_DIR") else None)
    if key_dir is None:
        from ..wire.signing import generate

        key_dir = out / "keys"
        generate([m.id for m in members(scenario)], key_dir, force=True)
    credentials, port, config = closed_network(scenario, run_id, out, latency_probe)
    router = f"tcp/127.0.0.1:{port}"
    (out / "endpoints.json").write_text(json.dumps(
        {"run_id": run_id, "scenario": scenario_arg, "seed": seed, "router": router,
         "credentials": str(credentials)}, indent=2) + "\n")
    common = ["--run-id", run_id, "--scenario", scenario_arg, "--seed", str(seed), "--clock", clock,
              "--tick-timeout-s", repr(tick_timeout_s), "--mode", "client", "--connect", router,
              "--key-dir", str(key_dir)]
    rec = (["--record"] if record else []) + (["--rerun-connect", rerun_connect] if rerun_connect else [])
    after = ["--after-world-s", "0"]  # the launcher waits for every child anyway
    specs = [ServiceSpec("router", [python, "-m", "cpod_common.wire.router", "--config", str(config)], ready_port=port)]
    for m in members(scenario):
        name = f"iov-{m.id}" if m.service == "iov" else m.service
        if m.service == "world":
            argv = [python, "-m", "services.world", "--out", str(out), "--supervised", *rec]
        elif m.service == "v2v_bridge":
            argv = [python, "-m", "services.v2v_bridge", "--out", str(out), *after, *rec]
        elif m.service == "ego":
            argv = [python, "-m", "services.ego", "--ego-mode", mode, "--out", str(out), *after, *rec]
        else:
            argv = [python, "-m", "services.iov", "--vehicle", m.id, "--out", str(out), *after]
        login = ["--user", m.id, "--password-file", str(password_file(credentials, m.id))]
        specs.append(ServiceSpec(name, argv + common + login + list((extra or {}).get(name, [])),
                                 inherit_stdout=name == "world", notices=name == "world"))
    return specs


RECORDED_SERVICES = ("world", "v2v_bridge", "ego")  # the processes that log to the run's Rerun recording


def merge_recording(out: Path) -> Path:
    """Merge the services' ``<out>/<service>.rrd`` into ``<out>/recording.rrd`` (``rerun rrd merge``)."""
    from .recording import merge_recordings

    return merge_recordings(out, RECORDED_SERVICES)


WEB_VIEWER_PORT = 9090  # rerun --serve-web's default HTTP port


def _rerun() -> str:
    """``rerun`` when on PATH, else the venv's or the package's binary."""
    from .recording import rerun_binary

    if shutil.which("rerun"):
        return "rerun"
    venv_rerun = Path(sys.executable).with_name("rerun")
    return str(venv_rerun) if venv_rerun.is_file() else rerun_binary()


def open_command(path: Path) -> str:
    """The command that opens a recording in the native viewer (it needs a display)."""
    return f"{_rerun()} {path}"


def serve_command(path: Path) -> str:
    """The headless alternative: the viewer served to a browser over HTTP."""
    return f"{_rerun()} --serve-web {path}"


def recording_outcome(out: Path) -> tuple[bool, str]:
    """After a recorded run: merge, and the lines to print (True) or the error (False)."""
    try:
        path = merge_recording(out)
    except (RuntimeError, OSError, subprocess.TimeoutExpired) as e:
        return False, f"the recording could not be merged: {e}"
    return True, (f"recording: {path}\n  open it with: {open_command(path)}\n"
                  f"  headless (no display): {serve_command(path)}, then browse to http://<this host>:{WEB_VIEWER_PORT}")


class Launcher:
    """Start services (the router first), wait for the world to finish, stop everything on a signal or a failure."""

    def __init__(self, specs: list[ServiceSpec], log_dir: Path, env: dict | None = None):
        self.specs, self.log_dir = specs, log_dir
        self.env = {**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"}
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs = []
        self.signalled: int | None = None
        self.died: dict[str, int] = {}  # children killed by a signal (a fault the world handles)
        self.failed: str | None = None  # why the start failed before every child was started

    def _on_signal(self, sig, _frm):
        self.signalled = sig

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        root = str(Path(__file__).resolve().parents[2])
        self.env["PYTHONPATH"] = root + os.pathsep + self.env.get("PYTHONPATH", "")
        try:
            for spec in self.specs:
                err = open(self.log_dir / f"{spec.name}.log", "wb")
                self._logs.append(err)
                self.procs[spec.name] = subprocess.Popen(
                    spec.argv, stdout=None if spec.inherit_stdout else err, stderr=err,
                    stdin=subprocess.PIPE if spec.notices else subprocess.DEVNULL, env=self.env, start_new_session=True)
                if spec.ready_port is not None and not self._listening(spec, time.monotonic() + ROUTER_READY_S):
                    self.failed = (f"{spec.name} did not listen on 127.0.0.1:{spec.ready_port} within "
                                   f"{ROUTER_READY_S:g} s: {self.log_tail(spec.name)}")
                    break
        finally:
            (self.log_dir / "pids.txt").write_text("".join(f"{n} {p.pid}\n" for n, p in self.procs.items()))

    def _listening(self, spec: ServiceSpec, deadline: float) -> bool:
        proc = self.procs[spec.name]
        while time.monotonic() < deadline and proc.poll() is None and self.signalled is None:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", spec.ready_port)) == 0:
                    return True
            time.sleep(0.02)
        return False

    def world_up(self) -> bool:
        """Whether the world has logged :data:`WORLD_UP`: it holds every token, and decides from then on."""
        try:
            return WORLD_UP in (self.log_dir / "world.log").read_text(errors="replace")
        except OSError:
            return False

    def notify_world(self, line: str) -> None:
        """A notice on the world's stdin (``--supervised``); a world already gone does not need it."""
        world = self.procs.get("world")
        if world is None or world.stdin is None or world.poll() is not None:
            return
        try:
            world.stdin.write((line + "\n").encode())
            world.stdin.flush()
        except (BrokenPipeError, OSError):
            pass

    def log_tail(self, name: str, lines: int = 5) -> str:
        try:
            text = (self.log_dir / f"{name}.log").read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])

    def wait(self, timeout_s: float | None = None) -> tuple[int, str | None]:
        """Until the world exits (then the others), a child fails, a signal, or the timeout.

        Returns (exit code of the run, the reason when it is not 0)."""
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            if self.failed is not None:
                self.stop()
                return 1, self.failed
            deadline = None if timeout_s is None else time.monotonic() + timeout_s
            world = self.procs["world"]
            while True:
                if self.signalled is not None:
                    self.stop()
                    return 128 + self.signalled, f"stopped by signal {signal.Signals(self.signalled).name}"
                code = world.poll()
                if code is not None:
                    # a run that could not start, or whose world was killed, has nothing for the others to
                    # finish: they go at once
                    unstarted = code == EXIT_STARTUP or code < 0
                    others_deadline = time.monotonic() + (0.0 if unstarted else AFTER_WORLD_S)
                    while (any(p.poll() is None for n, p in self.procs.items() if n != "router")
                           and time.monotonic() < others_deadline):
                        if self.signalled is not None:
                            break
                        time.sleep(0.02)
                    # a start that failed has nothing of the others' to keep (nothing ran): no grace period
                    self.stop(grace_s=FAILED_START_GRACE_S if code == EXIT_STARTUP else GRACE_S)
                    if code < 0:
                        return 1, f"world was killed by {signal.Signals(-code).name}: {self.log_tail('world')}"
                    if code != 0:
                        return code, f"world exited with {code}: {self.log_tail('world')}"
                    bad = {n: p.returncode for n, p in self.procs.items() if p.returncode not in (0, None)}
                    bad = {n: c for n, c in bad.items() if c != -signal.SIGTERM and n not in self.died}
                    if bad:
                        n = next(iter(bad))
                        return 1, f"{n} exited with {bad[n]}: {self.log_tail(n)}"
                    return 0, None
                for name, p in self.procs.items():
                    if name == "world" or name in self.died or p.poll() is None or p.returncode == 0:
                        continue
                    if p.returncode < 0 and name != "router":  # killed (a fault, docs/faults.md): the world decides
                        self.died[name] = p.returncode
                        how = f"killed by {signal.Signals(-p.returncode).name}"
                        if not self.world_up():  # the run has not started and cannot: no need to wait for the
                            # world's own start-up (seconds, under load) to be told so
                            print(f"cpod run: {name} was {how} before tick 0", file=sys.stderr, flush=True)
                            self.stop(grace_s=FAILED_START_GRACE_S)
                            return EXIT_STARTUP, f"the run cannot start: {name} was {how} before tick 0"
                        self.notify_world(f"gone {name} was {how}")
                        print(f"cpod run: {name} was {how}; told the world (before tick 0 the start fails, later the "
                              f"run carries on without it)", file=sys.stderr, flush=True)
                        continue
                    self.stop()  # it failed on its own (a bad flag, a crash), or the router is gone: no run
                    return 1, f"{name} exited with {p.returncode}: {self.log_tail(name)}"
                if deadline is not None and time.monotonic() > deadline:
                    self.stop()
                    return 1, f"timed out after {timeout_s:g} s"
                time.sleep(0.02)
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    def stop(self, grace_s: float = GRACE_S) -> None:
        """SIGTERM every child still running, then SIGKILL after ``grace_s``; reap them all.

        The world goes first and alone (up to the grace period): it writes the partial results while the others
        are still there, so it does not take their going for faults. The router goes last: the others close
        their sessions through it."""
        world, router = self.procs.get("world"), self.procs.get("router")
        if grace_s < GRACE_S:  # a start that failed: every child at once, nothing to write first
            self._terminate(list(self.procs.values()), time.monotonic() + grace_s)
            world = router = None
        if world is not None:
            self._terminate([world], time.monotonic() + grace_s)
        self._terminate([p for p in self.procs.values() if p not in (world, router)], time.monotonic() + grace_s)
        if router is not None:
            self._terminate([router], time.monotonic() + grace_s)
        for p in self.procs.values():
            if p.stdin is not None:
                try:
                    p.stdin.close()
                except OSError:
                    pass
        for f in self._logs:
            f.close()
        self._logs.clear()

    @staticmethod
    def _terminate(procs: list[subprocess.Popen], deadline: float) -> None:
        for p in procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for p in procs:
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait()
