"""The world service (``cpod-world``): clock, kinematics, sensors, ground truth and metrics.

It runs :class:`~cpod_common.world.World` and :class:`~cpod_common.metrics.RunRecorder` exactly as the
in-process :class:`~cpod_common.simulation.Simulation` does. Before tick 0 it waits until every vehicle of
the scenario and the bridge hold their liveliness tokens. Each tick k it puts the Tick, the ground truth and
every SensorFrame, then collects the Controls of tick k:

- ``lockstep``: until every vehicle's Control k is in, or ``--tick-timeout-s``; a late vehicle's command is
  held and logged;
- ``realtime``: until the wall clock reaches the next tick; a late command is held.

At the end it puts a Tick with ``done``, waits for the bridge's last reports and the ego's byte count, and
writes ``<out>/results.json``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from cpod_common import scenarios
from cpod_common.keys import Keys
from cpod_common.launcher import RunLog, finite_or_null
from cpod_common.messages import Control, Decision, LinkStats, MessageError, Tick, decode_as, encode
from cpod_common.metrics import RunRecorder
from cpod_common.recording import (WorldRecording, add_recording_args, blueprint, close_recording, open_recording,
                                   recording_options)
from cpod_common.sensing import visibility
from cpod_common.simulation import iov_of
from cpod_common.transport import (BRIDGE_ID, EXIT_STARTUP, Inbox, ServiceParser, add_clock_args, add_transport_args,
                                   close_session, install_stop_signals, is_put, log, missing_text, monotonic,
                                   open_session, parse_or_exit, payload)
from cpod_common.world import World

SERVICE = "world"
FINAL_WAIT_S = 5.0  # at the end: how long to wait for the bridge's last reports and the ego's count [s]
EGO_REPORT = "ego.json"


class WorldNode:
    def __init__(self, args, session, scenario, trial, out: Path | None):
        self.args, self.session, self.scenario, self.out = args, session, scenario, out
        self.keys = keys = Keys(args.run_id)
        self.world = World(scenario, trial)
        self.ego = scenario.ego.id
        self.iov = iov_of(scenario)
        self.goal_s = scenario.network.routes[scenario.ego.route].length - scenario.sim.goal_margin
        self.recorder = RunRecorder(self.ego, self.iov,
                                    tuple(v.id for v in scenario.vehicles if v.role == "obstacle"), scenario.sim.dt)
        self.log = RunLog()
        self.sources = [v.id for v in scenario.vehicles if v.connected]
        self.inbox = Inbox()
        self.stopping = install_stop_signals(self.inbox)
        self.alive: set[tuple[str, str]] = set()
        self.controls: dict[int, dict[str, Control]] = {}
        self.decisions: dict[int, Decision] = {}
        self.in_force: Decision | None = None  # the ego's latest decision, as the recorder wants it
        self.link_totals: dict[tuple[str, str], int] = {}  # delivered bytes per (src, dst), from the bridge
        self.final_reports: set[str] = set()
        self.done_tick: int | None = None
        self.stale_controls = 0  # Controls of a tick already stepped (held instead)
        self.bad_messages = 0
        # wiring
        self.tick_pub = session.declare_publisher(keys.tick())
        self.truth_pub = session.declare_publisher(keys.truth())
        self.sensor_pubs = {vid: session.declare_publisher(keys.sensors(vid)) for vid in self.world.ids}
        self.subs = [session.declare_subscriber(keys.control_all(), self.inbox.handler("control")),
                     session.declare_subscriber(keys.decision(self.ego), self.inbox.handler("decision")),
                     session.declare_subscriber(keys.v2v_stats(), self.inbox.handler("stats")),
                     session.liveliness().declare_subscriber(keys.alive_all(), self.inbox.handler("alive"),
                                                             history=True)]
        self.token = session.liveliness().declare_token(keys.alive(SERVICE, SERVICE))
        # recording (Rerun): the scene, Fig. 5's series and the events; this process sends the one blueprint
        record, connect = recording_options(args)
        hidden = next((v.id for v in scenario.vehicles if v.role == "obstacle"), None)
        self.rec = open_recording(SERVICE, args.run_id, out, record=record, connect=connect,
                                  blueprint=blueprint(scenario, hidden))
        links = [(s, d) for s in self.sources for d in self.world.ids if d != s]
        self.recording = WorldRecording(self.rec, scenario, links) if self.rec is not None else None

    # ------------------------------------------------------------------ events
    def handle(self, ev) -> None:
        kind, value = ev
        if kind == "stop":
            return
        try:
            if kind == "control":
                c = decode_as(payload(value), Control)
                if c.tick < self.world.tick:
                    self.stale_controls += 1
                else:
                    self.controls.setdefault(c.tick, {})[c.vehicle] = c
            elif kind == "decision":
                d = decode_as(payload(value), Decision)
                self.decisions[d.tick] = d
            elif kind == "stats":
                st = decode_as(payload(value), LinkStats)
                if st.dst == BRIDGE_ID:
                    if self.done_tick is not None and st.tick >= self.done_tick:
                        self.final_reports.add(st.src)
                else:
                    self.link_totals[(st.src, st.dst)] = max(self.link_totals.get((st.src, st.dst), 0), st.bytes_total)
            elif kind == "alive":
                service, vid = self.keys.parse_alive(value.key_expr)
                (self.alive.add if is_put(value) else self.alive.discard)((service, vid))
        except (MessageError, ValueError) as e:
            self.bad_messages += 1
            log(SERVICE, f"ignored a bad {kind} message: {e}")

    def wait_for(self, ready, deadline: float) -> bool:
        """Handle events until ``ready()`` or ``deadline`` (monotonic); False on a timeout or a stop."""
        return self.inbox.pump_until(ready, deadline, self.handle, self.stopping)

    # ------------------------------------------------------------------ the run
    def required(self) -> set[tuple[str, str]]:
        need = {("ego" if vid == self.ego else "iov", vid) for vid in self.world.ids}
        return need | {("v2v_bridge", BRIDGE_ID)}

    def wait_for_peers(self, timeout_s: float) -> set[tuple[str, str]]:
        need = self.required()
        self.wait_for(lambda: need <= self.alive, monotonic() + timeout_s)
        return need - self.alive

    def publish_tick(self, frames):
        w = self.world
        self.tick_pub.put(encode(Tick(w.tick, w.t, w.dt, False)))
        truth = w.truth()
        self.truth_pub.put(encode(truth))  # before the frames: the bridge needs it for this tick's range
        for vid in w.ids:
            self.sensor_pubs[vid].put(encode(frames[vid]))
        return truth

    def record_scene(self, truth) -> None:
        """The scene of tick k (logged while the vehicles act on it); it reads, never changes, the world."""
        w = self.world
        seen = visibility(w.fleet(), w.occluders, self.scenario.sensor, observers=[w.ids.index(self.ego)])[0]
        hidden = [vid for vid, s in zip(w.ids, seen) if not s and vid != self.ego]
        clearance = w.clearance(self.ego, self.iov) if self.iov is not None else None
        self.recording.scene(truth, hidden, clearance, w.collisions)

    def run(self, quiet: bool) -> bool:
        """The tick loop; False when stopped before the end."""
        w, sc = self.world, self.scenario
        per_second = round(1.0 / w.dt)
        lockstep = self.args.clock == "lockstep"
        if not quiet:
            print(f"scenario {sc.name}, seed {self.args.seed}: distributed {self.args.clock} world, run {self.args.run_id}",
                  flush=True)
            print("   t[s]  " + "  ".join(f"{v:>16s}" for v in w.ids) + "   ego-iov gap[m]", flush=True)
        t0 = monotonic()
        self.wall_start = time.perf_counter()
        while not self.done():
            if self.stopping.is_set():
                return False
            k = w.tick
            frames = w.sensor_frames()
            if self.iov is not None:
                self.recorder.observe_iov_map(k, {o.id for o in frames[self.iov].map.objects})
            truth = self.publish_tick(frames)
            if self.recording is not None:
                self.record_scene(truth)
            deadline = monotonic() + self.args.tick_timeout_s if lockstep else t0 + (k + 1) * w.dt
            got = self.controls.setdefault(k, {})
            self.wait_for(lambda: len(got) == len(w.ids), deadline)
            if self.stopping.is_set():
                return False
            controls = dict(self.controls.pop(k, {}))
            late = [vid for vid in w.ids if vid not in controls]
            if late:
                log(SERVICE, f"tick {k}: no Control from {', '.join(late)} in time; holding the last command")
            decision = self.decisions.pop(k, None)  # the ego puts it before its Control: it is here by now
            if decision is not None:
                self.in_force = decision
            if self.recording is not None:  # the ego's command applied at k (held when late)
                self.recording.command(truth, (controls.get(self.ego) or w.controls[self.ego]).acc, late)
            w.step(controls)
            self.log.tick(k, {vid: controls.get(vid) for vid in w.ids}, decision)
            clearance = w.clearance(self.ego, self.iov) if self.iov is not None else None
            held = w.controls[self.ego]
            force = self.in_force
            self.recorder.observe(w.tick, clearance, held.acc,
                                  (force.a_acc, force.a_cpod) if force is not None else None,
                                  decision is not None, w.s[self.ego] >= self.goal_s)
            if not quiet and w.tick % per_second == 0:
                cells = "  ".join(f"s={w.s[v]:6.1f} v={w.states[v].speed:4.1f}" for v in w.ids)
                gap = clearance if clearance is not None else float("nan")
                print(f"  {w.t:5.1f}  {cells}   {gap:6.1f}", flush=True)
            if not lockstep:
                self.wait_for(lambda: False, t0 + (k + 1) * w.dt)  # hold the wall clock; late Controls are stale
        self.wall_s = time.perf_counter() - self.wall_start
        if self.recording is not None:
            self.record_end()
        return True

    def record_end(self) -> None:
        """The last state (tick N, after the last step) and why the run ended."""
        w = self.world
        self.record_scene(w.truth())
        why = ("the ego collided" if w.ego_collided() else "the ego reached its goal" if w.s[self.ego] >= self.goal_s
               else "time limit")
        self.recording.end(w.tick, w.t, why)

    def done(self) -> bool:
        w = self.world
        return (w.t >= self.scenario.sim.max_time - 1e-9 or w.ego_collided()
                or w.s[self.ego] >= self.goal_s)

    def finish(self) -> None:
        """Tell every service the run is over, and collect the bridge's last reports."""
        w = self.world
        self.done_tick = w.tick
        self.tick_pub.put(encode(Tick(w.tick, w.t, w.dt, True)))
        self.wait_for(lambda: set(self.sources) <= self.final_reports, monotonic() + FINAL_WAIT_S)

    def ego_report(self) -> dict | None:
        if self.out is None:
            return None
        path = self.out / EGO_REPORT
        deadline = monotonic() + FINAL_WAIT_S
        while not path.is_file() and monotonic() < deadline:
            time.sleep(0.01)
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None

    def results(self, interrupted: bool) -> dict:
        w, sc = self.world, self.scenario
        bridge_bytes = sum(self.link_totals.values())
        self.recorder.v2v_bytes = bridge_bytes
        ego = self.ego_report() if not interrupted else None
        sim_s = w.tick * w.dt
        wall = getattr(self, "wall_s", None)
        return self.log.results(
            scenario=sc.name, mode=(ego or {}).get("mode", os.environ.get("CPOD_EGO_MODE")), seed=self.args.seed,
            ticks=w.tick, collisions=list(w.collisions), metrics=self.recorder.summary(len(w.collisions)),
            late=list(w.late), v2v_bytes_bridge=bridge_bytes,
            v2v_bytes_ego=(ego or {}).get("v2v_bytes"),
            extra={"engine": "distributed", "clock": self.args.clock, "run_id": self.args.run_id,
                   "interrupted": interrupted, "sim_s": sim_s,
                   "wall_s": round(wall, 3) if wall else None,
                   "realtime_factor": round(sim_s / wall, 2) if wall else None,
                   "links": {f"{s}->{d}": b for (s, d), b in sorted(self.link_totals.items())},
                   "ego_v2v": {k: ego[k] for k in ("v2v_messages", "ignored", "bad_messages") if k in ego} if ego else None,
                   "world_bad_messages": self.bad_messages, "stale_controls": self.stale_controls})

    def close(self) -> None:
        for sub in self.subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        close_session(self.session)
        close_recording(self.rec)


def build_parser():
    p = ServiceParser(prog="cpod-world", description="The simulated world: clock, kinematics, sensors, truth, metrics.")
    add_transport_args(p)
    add_clock_args(p)
    p.add_argument("--out", type=Path, default=None, help="run folder for results.json [CPOD_OUT, default runs/<run_id>]")
    p.add_argument("--startup-timeout-s", type=float, default=None,
                   help="how long to wait for every service before tick 0 [CPOD_STARTUP_TIMEOUT_S, default 30]")
    p.add_argument("--quiet", action="store_true", help="no line per simulated second")
    add_recording_args(p)
    return p


def main(argv=None) -> int:
    # config
    args = parse_or_exit(build_parser(), argv)
    startup = args.startup_timeout_s or float(os.environ.get("CPOD_STARTUP_TIMEOUT_S") or 30.0)
    out = args.out or (Path(os.environ["CPOD_OUT"]) if os.environ.get("CPOD_OUT") else Path("runs") / args.run_id)
    try:
        scenario = scenarios.load(args.scenario)
    except scenarios.ScenarioError as e:
        print(f"cpod-world: error: --scenario: {e}", file=sys.stderr)
        return 2
    trial = scenario.draw(args.seed)
    # session, wiring
    session = open_session(args)
    node = WorldNode(args, session, scenario, trial, out)
    try:
        missing = node.wait_for_peers(startup)
        if node.stopping.is_set():
            return 0
        if missing:
            print(f"cpod-world: error: after {startup:g} s these services are not up: {missing_text(missing)}",
                  file=sys.stderr)
            node.finish()
            return EXIT_STARTUP
        # loop
        completed = node.run(args.quiet)
        node.finish()
        # shutdown: the results
        res = node.results(interrupted=not completed)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(finite_or_null(res), indent=2) + "\n")
        log(SERVICE, f"results: {out / 'results.json'}")
        return 0
    finally:
        node.close()
