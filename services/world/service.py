"""The world service (``cpod-world``): clock, kinematics, sensors, ground truth and metrics.

It runs :class:`~cpod_common.world.truth.World` and :class:`~cpod_common.runner.metrics.RunRecorder` exactly as the
in-process :class:`~cpod_common.runner.simulation.Simulation` does. It answers on ``world/manifest`` with the run's
manifest (cpod_common.runner.run_manifest), logging every service that asks with another one (it refuses to run).
Before tick 0 it waits until every vehicle of the scenario and the bridge hold their liveliness tokens (a
token counts only with its owner's proof, cpod_common.wire.liveliness), saying every few seconds which are
missing; after the startup timeout it names them, with a hint, and exits 3. A service of the run known to be
gone before tick 0 (its token withdrawn, or, under ``cpod run``, ``--supervised`` and the launcher's notice
on stdin that its process died) fails the start at once: exit 3, and a ``results.json`` whose ``error`` says
why. Each tick k it puts the Tick, the ground truth and every SensorFrame, then collects the Controls of
tick k:

- ``lockstep``: until every vehicle's Control k is in, or ``--tick-timeout-s``; a late vehicle's command is
  held and logged;
- ``realtime``: until the wall clock reaches the next tick; a late command is held.

At the end it puts a Tick with ``done``, waits for the bridge's last reports and the ego's byte count, and
writes ``<out>/results.json``.

Faults (docs/faults.md): an obstacle vehicle whose liveliness token goes away mid-run is *lost*: the world
stops waiting for it and brakes it to a stop (it stays in the world as an obstacle); the event goes into
``results.json`` and the recording. When the ego is lost and its Control is missing at the tick timeout,
the run ends with one error line, partial results and exit code 4. A signal ends the run with partial results.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from pathlib import Path

from cpod_common.runner import run_console
from cpod_common.planning.planner_config import load_scenario
from cpod_common.world import scenarios
from cpod_common.wire import signing
from cpod_common.wire.keys import Keys
from cpod_common.runner.launcher import WORLD_UP, RunLog, finite_or_null
from cpod_common.wire.liveliness import roster_of, token_key
from cpod_common.wire.messages import (Control, Decision, LinkStats, MessageError, RunManifest, RxStats, Tick,
                                       UplinkStats, decode_as, encode)
from cpod_common.wire.rejections import Rejections, attacks_seen, summary as rejected_summary
from cpod_common.wire.roster import WORLD, members
from cpod_common.runner.run_manifest import as_dict, describe, differences, manifest_of
from cpod_common.runner.recording import (WorldRecording, add_recording_args, blueprint, close_recording, log_event,
                                   open_recording, recording_options, set_time)
from cpod_common.world.sensing import visibility
from cpod_common.runner.simulation import iov_of, recorder_for
from cpod_common.wire.transport import (BRIDGE_ID, DEFAULT_ROUTER, EXIT_STARTUP, WAIT_REPORT_S, Inbox, ServiceParser,
                                        Startup, UsageError, add_clock_args, add_transport_args, close_session,
                                        declare_answer, declare_publisher, install_stop_signals, is_put, log, monotonic,
                                        open_session, parse_or_exit, payload, seconds_arg, writable_out_dir)
from cpod_common.world.truth import World

SERVICE = "world"
EXIT_EGO_LOST = 4  # the ego went away mid-run; results.json is partial
FAILSAFE_DECEL = 4.0  # a lost vehicle's fail-safe braking, to a stop, steering held [m/s²] (docs/faults.md)
FINAL_WAIT_S = 5.0  # at the end: how long to wait for the bridge's last reports and the ego's count [s]
EGO_REPORT = "ego.json"
BRIDGE_REPORT = "v2v_bridge.json"
STATS_BEHIND = 3  # LinkStats of a tick more than this far behind the world's are rejected (late) [ticks]


class WorldNode:
    def __init__(self, args, session, scenario, trial, out: Path | None, keyring: signing.KeyRing | None = None):
        self.args, self.session, self.scenario, self.out = args, session, scenario, out
        self.keys = keys = Keys(args.run_id)
        keyring = keyring if keyring is not None else signing.keyring_for(args, scenario, WORLD)
        self.roster = roster_of(keys, scenario, keyring)  # who may hold which token (cpod_common.wire.liveliness)
        self.world = World(scenario, trial)
        self.ego = scenario.ego.id
        self.iov = iov_of(scenario)
        self.goal_s = scenario.network.routes[scenario.ego.route].length - scenario.sim.goal_margin
        self.recorder = recorder_for(scenario, self.world)  # as the in-process Simulation's
        self.log = RunLog()
        self.sources = [v.id for v in scenario.vehicles if v.connected]
        self.inbox = Inbox()
        self.stopping = install_stop_signals(self.inbox)
        self.alive: set[tuple[str, str]] = set()
        # the liveliness tokens (service, id) the run needs: every vehicle and the bridge
        self.need = {(m.service, m.id) for m in members(scenario) if m.id != WORLD}
        self.controls: dict[int, dict[str, Control]] = {}
        self.decisions: dict[int, Decision] = {}
        self.ego_rx: RxStats | None = None  # the ego's newest count of what it accepted over V2V
        self.in_force: Decision | None = None  # the ego's latest decision, as the recorder wants it
        self.link_totals: dict[tuple[str, str], int] = {}  # delivered bytes per (src, dst), from the bridge
        self.final_reports: set[str] = set()
        self.done_tick: int | None = None
        self.stale_controls = 0  # Controls of a tick already stepped (held instead)
        # faults (docs/faults.md): services whose liveliness went away after tick 0
        self.started = False
        self.lost: dict[str, int] = {}  # vehicle or bridge id -> the tick it was noticed at
        self.lost_at: dict[str, float] = {}  # -> when [monotonic s]
        self.events: list[dict] = []
        self.error: str | None = None  # why the run ended early (the ego lost), or could not start
        self.wall_s: float | None = None
        self.rejected = Rejections(lambda text: log(SERVICE, text))  # docs/security.md
        self.stats_tick: dict[tuple[str, str], int] = {}  # per link, the newest LinkStats tick taken
        self.uplink_tick: dict[str, int] = {}  # per source, the newest UplinkStats tick taken
        if out is not None:  # an earlier run's reports (rejected_entry waits for this run's)
            for name in [BRIDGE_REPORT] + [f"iov-{v}.json" for v in self.world.ids if v != self.ego]:
                (out / name).unlink(missing_ok=True)
        # wiring
        self.tick_pub = declare_publisher(session, keys.tick())
        self.truth_pub = declare_publisher(session, keys.truth())
        self.sensor_pubs = {vid: declare_publisher(session, keys.sensors(vid)) for vid in self.world.ids}
        self.subs = [session.declare_subscriber(keys.control_all(), self.inbox.handler("control")),
                     session.declare_subscriber(keys.decision(self.ego), self.inbox.handler("decision")),
                     session.declare_subscriber(keys.received(self.ego), self.inbox.handler("received")),
                     session.declare_subscriber(keys.v2v_stats(), self.inbox.handler("stats")),
                     session.declare_subscriber(keys.v2v_uplink(), self.inbox.handler("uplink")),
                     session.liveliness().declare_subscriber(keys.alive_all(), self.inbox.handler("alive"),
                                                             history=True)]
        self.manifest = manifest_of(SERVICE, SERVICE, args, scenario)
        self.refused: dict[str, str] = {}  # service/vehicle -> how its manifest differs from the run's
        self.manifest_answer = declare_answer(session, keys.manifest(), self.answer_manifest)
        self.token = session.liveliness().declare_token(token_key(keys, keyring.private, members(scenario)[0]))
        # recording (Rerun): the scene, Fig. 5's series and the events; this process sends the one blueprint
        record, connect = recording_options(args)
        hidden = next((v.id for v in scenario.vehicles if v.role == "obstacle"), None)
        self.rec = open_recording(SERVICE, args.run_id, out, record=record, connect=connect,
                                  blueprint=blueprint(scenario, hidden))
        links = [(s, d) for s in self.sources for d in self.world.ids if d != s]
        self.recording = WorldRecording(self.rec, scenario, links) if self.rec is not None else None

    def answer_manifest(self, data: bytes) -> bytes:
        """On Zenoh's thread: the run's manifest for whoever asks; an asker whose own differs is queued."""
        try:
            theirs = decode_as(data, RunManifest)
        except MessageError as e:
            self.inbox.put("manifest_bad", str(e))
        else:
            diffs = differences(self.manifest, theirs)
            if diffs:
                who = f"{theirs.service}/{theirs.vehicle}"
                self.inbox.put("refused", (who, describe(diffs, "world", who)))
        return encode(self.manifest)

    # ------------------------------------------------------------------ events
    def handle(self, ev) -> None:
        kind, value = ev
        if kind == "stop":
            return
        if kind == "refused":
            who, text = value
            if self.refused.get(who) != text:
                log(SERVICE, f"{who} refuses this run: its manifest differs: {text}")
            self.refused[who] = text
            return
        if kind == "manifest_bad":
            self.rejected.error("manifest", MessageError(value))
            return
        if kind == "notice":
            self.on_notice(value)
            return
        try:
            if kind == "control":
                self.on_control(self.keys.parse_control(value.key_expr), decode_as(payload(value), Control))
            elif kind == "decision":
                self.on_decision(decode_as(payload(value), Decision))
            elif kind == "received":
                self.on_received(decode_as(payload(value), RxStats))
            elif kind == "stats":
                self.on_stats(decode_as(payload(value), LinkStats))
            elif kind == "uplink":
                self.on_uplink(decode_as(payload(value), UplinkStats))
            elif kind == "alive":
                member = self.roster.member_of(value.key_expr, is_put(value), self.rejected)
                token = None if member is None else (member.service, member.id)
                if token is None:
                    pass
                elif is_put(value):
                    self.alive.add(token)
                else:
                    self.alive.discard(token)
                    if token in self.need and self.done_tick is None:
                        if self.started:
                            self.mark_lost(*token)
                        else:  # the run cannot start without it (it is never taken back)
                            self.fail_start(f"{member.token_name} went away (its liveliness token) before tick 0")
        except MessageError as e:
            self.rejected.error(kind, e)
        except ValueError as e:  # a key that does not parse
            self.rejected.add(kind, "invalid", str(e))

    def on_notice(self, line: str) -> None:
        """A line of the launcher on stdin (``--supervised``): ``gone <child> <why>``: a child process of the run
        died. Before tick 0 the start fails at once; later the liveliness watch decides (docs/faults.md)."""
        what, _, rest = line.partition(" ")
        if what != "gone" or not rest:
            log(SERVICE, f"ignored a line on stdin that is no launcher notice: {line[:80]!r}")
        elif not self.started:
            self.fail_start(f"{rest} before tick 0")

    def fail_start(self, why: str) -> None:
        if self.error is None:
            self.error = f"the run cannot start: {why}"
            log(SERVICE, self.error)

    # The semantic checks (docs/security.md): a valid message with a wrong sender, tick or seq is rejected and
    # counted, never held, and changes nothing. The tick collected is ``world.tick``.
    def on_control(self, vid: str, c: Control) -> None:
        k = self.world.tick
        if c.vehicle != vid or vid not in self.world.ids:
            self.rejected.add("control", "wrong_sender", f"a Control of {c.vehicle!r} on the key of {vid!r}")
        elif c.tick < k:  # a tick already stepped: a late Control, or an old replay (held instead)
            self.stale_controls += 1
            self.rejected.add("control", "late", f"Control {c.tick} of {vid} at tick {k}")
        elif c.tick > k:
            self.rejected.add("control", "wrong_tick", f"Control {c.tick} of {vid} at tick {k}")
        elif vid in self.controls.get(k, {}):
            self.rejected.add("control", "replay", f"a second Control {k} of {vid}")
        else:
            self.controls.setdefault(k, {})[vid] = c

    def on_received(self, r: RxStats) -> None:
        """The ego's count of what it accepted over V2V, put before its Control ``r.tick``: the newest one stands
        (a count, so one that comes after the world has gone on, with a late Control, is still the newest)."""
        k = self.world.tick
        if r.vehicle != self.ego:
            self.rejected.add("received", "wrong_sender", f"an RxStats of {r.vehicle!r}")
        elif r.tick > k:
            self.rejected.add("received", "wrong_tick", f"RxStats {r.tick} at tick {k}")
        elif self.ego_rx is not None and r.tick <= self.ego_rx.tick:
            self.rejected.add("received", "replay", f"RxStats {r.tick} after {self.ego_rx.tick}")
        else:
            self.ego_rx = r

    def on_decision(self, d: Decision) -> None:
        k = self.world.tick
        if d.vehicle != self.ego:
            self.rejected.add("decision", "wrong_sender", f"a Decision of {d.vehicle!r}")
        elif d.tick != k:  # the ego puts Decision k before its Control k
            self.rejected.add("decision", "late" if d.tick < k else "wrong_tick", f"Decision {d.tick} at tick {k}")
        elif k in self.decisions:
            self.rejected.add("decision", "replay", f"a second Decision {k}")
        else:
            self.decisions[k] = d

    def on_uplink(self, up: UplinkStats) -> None:
        """The bridge has settled tick ``up.tick`` for source ``up.src``; after the done Tick, its last."""
        if up.src not in self.sources:
            self.rejected.add("uplink", "wrong_sender", f"UplinkStats of {up.src!r}")
        elif up.tick > self.world.tick + 1:  # the bridge settles tick k + 1 once the Controls k are in
            self.rejected.add("uplink", "wrong_tick", f"UplinkStats of tick {up.tick} at tick {self.world.tick}")
        elif up.tick < self.world.tick - STATS_BEHIND:
            self.rejected.add("uplink", "late", f"UplinkStats of tick {up.tick} at tick {self.world.tick}")
        elif up.tick <= self.uplink_tick.get(up.src, -1):
            self.rejected.add("uplink", "replay", f"UplinkStats of {up.src} of tick {up.tick} again")
        else:
            self.uplink_tick[up.src] = up.tick
            if self.done_tick is not None and up.tick >= self.done_tick:
                self.final_reports.add(up.src)

    def on_stats(self, st: LinkStats) -> None:
        link = (st.src, st.dst)
        if st.src not in self.sources or st.src == st.dst or st.dst not in self.world.ids:
            self.rejected.add("stats", "wrong_sender", f"LinkStats {st.src!r} -> {st.dst!r}")
        elif st.tick > self.world.tick + 1:  # the bridge reports tick k once the truth k is out
            self.rejected.add("stats", "wrong_tick", f"LinkStats of tick {st.tick} at tick {self.world.tick}")
        elif st.tick < self.world.tick - STATS_BEHIND:  # a replay of an old tick (the bridge is never this far behind)
            self.rejected.add("stats", "late", f"LinkStats of tick {st.tick} at tick {self.world.tick}")
        elif st.tick <= self.stats_tick.get(link, -1):
            self.rejected.add("stats", "replay", f"LinkStats {st.src} -> {st.dst} of tick {st.tick} again")
        else:
            self.stats_tick[link] = st.tick
            self.link_totals[link] = max(self.link_totals.get(link, 0), st.bytes_total)

    def rejected_entry(self, ego: dict | None, wait: bool) -> dict:
        """``results.json``'s ``rejected``: per service {"<key>/<reason>": count} (None: no report), and the total.
        The bridge and the obstacle vehicles write theirs at the end of the run (``<out>/<name>.json``)."""
        per = {"world": self.rejected.as_dict(), "ego": (ego or {}).get("rejected")}
        names = {BRIDGE_REPORT: BRIDGE_ID} | {f"iov-{vid}.json": vid for vid in self.world.ids if vid != self.ego}
        deadline = monotonic() + (FINAL_WAIT_S if wait else 0.0)
        for name, vid in names.items():
            path = None if self.out is None else self.out / name
            while path is not None and not path.is_file() and vid not in self.lost and monotonic() < deadline:
                time.sleep(0.01)
            try:
                per[name.removesuffix(".json")] = json.loads(path.read_text()).get("rejected")
            except (OSError, ValueError, AttributeError, TypeError):
                per[name.removesuffix(".json")] = None
        return rejected_summary(per)

    def wait_for(self, ready, deadline: float) -> bool:
        """Handle events until ``ready()`` or ``deadline`` (monotonic); False on a timeout or a stop."""
        return self.inbox.pump_until(ready, deadline, self.handle, self.stopping)

    # ------------------------------------------------------------------ the run
    def wait_for_peers(self, startup: Startup) -> set[tuple[str, str]]:
        """Until every service of the run is up (or one is known gone: ``error``), saying every few seconds which
        are not; the missing ones."""
        ready = lambda: self.need <= self.alive or self.error is not None  # noqa: E731
        while not self.stopping.is_set() and startup.left() > 0:
            if self.wait_for(ready, monotonic() + min(startup.left(), WAIT_REPORT_S)):
                break
            if not self.stopping.is_set():
                startup.waiting(self.missing_text(self.need - self.alive))
        return self.need - self.alive

    def missing_text(self, missing) -> str:
        """The missing services, each with how its manifest differs when it asked with another one."""
        return ", ".join(f"{s}/{v}" + (f" (it refused: {self.refused[f'{s}/{v}']})" if f"{s}/{v}" in self.refused
                                       else "") for s, v in sorted(missing))

    def publish_tick(self, frames):
        w = self.world
        self.last_published = w.tick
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
            print(run_console.header(w.ids), flush=True)
        t0 = monotonic()
        self.wall_start = time.perf_counter()
        self.started = True
        for token in sorted(self.need - self.alive):  # gone between the start-up wait and now
            self.mark_lost(*token)
        try:
            return self._loop(quiet, lockstep, per_second, t0)
        finally:
            self.wall_s = time.perf_counter() - self.wall_start

    def mark_lost(self, service: str, vid: str) -> None:
        """A service of the run whose liveliness token went away after the start: lost for good from the tick
        being collected."""
        if vid in self.lost:
            return
        k = self.world.tick
        self.lost[vid], self.lost_at[vid] = k, monotonic()
        kind = "bridge_lost" if service == "v2v_bridge" else "vehicle_lost"
        self.events.append({"tick": k, "kind": kind, ("service" if service == "v2v_bridge" else "vehicle"): vid})
        what = ("the ego: the run ends at the tick timeout" if vid == self.ego else
                "the V2V bridge: no more V2V" if service == "v2v_bridge" else
                f"brakes to a stop at {FAILSAFE_DECEL:g} m/s², an obstacle")
        log(SERVICE, f"tick {k}: lost {service}/{vid} (liveliness): {what}")
        if self.rec is not None:
            set_time(self.rec, k, k * self.world.dt)
            log_event(self.rec, SERVICE, f"tick {k}: {kind.replace('_', ' ')}: {vid} ({what})", "ERROR",
                      (255, 120, 0))

    def controls_in(self, k: int, got: dict) -> bool:
        """Tick k may step: every vehicle's Control is here, but for lost obstacle vehicles (the ego is always
        waited for, up to the timeout)."""
        return all(vid in got for vid in self.world.ids if vid == self.ego or vid not in self.lost)

    def _loop(self, quiet: bool, lockstep: bool, per_second: int, t0: float) -> bool:
        w = self.world
        while not self.done():
            if self.stopping.is_set():
                return False
            k = w.tick
            frames = w.sensor_frames()
            self.recorder.observe_maps(k, {vid: f.map for vid, f in frames.items()})
            truth = self.publish_tick(frames)
            if self.recording is not None:
                self.record_scene(truth)
            deadline = monotonic() + self.args.tick_timeout_s if lockstep else t0 + (k + 1) * w.dt
            got = self.controls.setdefault(k, {})
            self.wait_for(lambda: self.controls_in(k, got), deadline)
            if self.stopping.is_set():
                return False
            controls = dict(self.controls.pop(k, {}))
            if self.ego in self.lost and self.ego not in controls and (
                    lockstep or monotonic() - self.lost_at[self.ego] >= self.args.tick_timeout_s):
                self.error = (f"tick {k}: lost the ego (ego/{self.ego}: no liveliness token, no Control within "
                              f"{self.args.tick_timeout_s:g} s); the run ends with partial results")
                return False
            for vid in self.lost:  # fail-safe: a lost vehicle brakes to a stop, steering held
                if vid in w.controls and vid not in controls:
                    controls[vid] = Control(vid, k, -FAILSAFE_DECEL, w.controls[vid].steer)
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
                                  decision is not None, w.s[self.ego] >= self.goal_s, w.states[self.ego].speed,
                                  w.states[self.iov].speed if self.iov is not None else None)
            self.recorder.observe_footprints(w.footprint_gaps(self.ego), w.s[self.ego], w.contacts)
            if not quiet and w.tick % per_second == 0:
                print(run_console.line(w.t, w, w.ids, clearance, self.in_force), flush=True)
            if not lockstep:
                self.wait_for(lambda: False, t0 + (k + 1) * w.dt)  # hold the wall clock; late Controls are stale
        return True

    def end_reason(self, interrupted: bool) -> str:
        w = self.world
        if self.error is not None:
            return "ego_lost" if self.started else "start_failed"
        if interrupted:
            return "signal"
        return self.recorder.end(w, self.goal_s, self.scenario.sim.resolve_standstill) or "time_limit"

    def record_end(self, interrupted: bool = False) -> None:
        """The last state (tick N, after the last step) and why the run ended."""
        if self.recording is None:
            return
        w = self.world
        self.record_scene(w.truth())
        why = {"ego_lost": "the ego was lost (partial results)", "signal": "stopped by a signal (partial results)",
               "collision": "the ego collided", "goal": "the ego reached its goal",
               "resolved": "resolved: the ego stood still behind the stopped IOV ([sim] resolve_standstill_s)",
               "time_limit": "time limit"}[self.end_reason(interrupted)]
        self.recording.end(w.tick, w.t, why)

    def done(self) -> bool:
        return self.recorder.end(self.world, self.goal_s, self.scenario.sim.resolve_standstill) is not None

    def finish(self) -> None:
        """Tell every service the run is over, and collect the bridge's last reports (of a run that started)."""
        w = self.world
        # the done Tick is always the next in the sequence: after an early end (a signal, the ego lost) the Tick
        # of w.tick is already out, and receivers take each Tick number once, in turn
        n = max(w.tick, getattr(self, "last_published", -1) + 1)
        self.done_tick = n
        self.tick_pub.put(encode(Tick(n, n * w.dt, w.dt, True)))
        if not self.started:
            return
        self.wait_for(lambda: set(self.sources) <= self.final_reports | self.reported_since(n) or BRIDGE_ID in self.lost,
                      monotonic() + FINAL_WAIT_S)

    def reported_since(self, n: int) -> set[str]:
        """The sources whose uplink report of tick ``n`` or later is already here: with a vehicle lost, the bridge
        may have settled that tick before the done Tick (it waits for no Control of the vehicle lost)."""
        uplink = getattr(self, "uplink_tick", {})
        return {s for s in self.sources if uplink.get(s, -1) >= n}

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
        partial = interrupted or self.error is not None
        ego = self.ego_report() if not partial else None
        sim_s = w.tick * w.dt
        wall = self.wall_s
        rejected = self.rejected_entry(ego, wait=not partial)
        return self.log.results(
            scenario=sc.name, mode=(ego or {}).get("mode", os.environ.get("CPOD_EGO_MODE")), seed=self.args.seed,
            ticks=w.tick, collisions=list(w.collisions), metrics=self.recorder.summary(len(w.collisions)),
            late=list(w.late), v2v_bytes_bridge=bridge_bytes,
            v2v_bytes_ego=None if self.ego_rx is None else self.ego_rx.bytes_total,
            end_reason=self.end_reason(interrupted), partial=partial,
            events=self.events, lost=self.lost, error=self.error,
            extra={"engine": "distributed", "clock": self.args.clock, "run_id": self.args.run_id,
                   "manifest": as_dict(self.manifest),
                   "interrupted": interrupted, "sim_s": sim_s,
                   "wall_s": round(wall, 3) if wall else None,
                   "realtime_factor": round(sim_s / wall, 2) if wall else None,
                   "links": {f"{s}->{d}": b for (s, d), b in sorted(self.link_totals.items())},
                   "ego_v2v": {k: ego[k] for k in ("v2v_messages", "ignored", "bad_messages") if k in ego} if ego else None,
                   "stale_controls": self.stale_controls, "rejected": rejected,
                   "attacks_seen": attacks_seen(rejected)})

    def close(self) -> None:
        close_recording(self.rec)  # first: the token goes with the session, and the others end when it goes
        close_session(self.session, self.subs + [self.manifest_answer])


def build_parser():
    p = ServiceParser(prog="cpod-world", description="The simulated world: clock, kinematics, sensors, truth, metrics.")
    add_transport_args(p)
    add_clock_args(p)
    p.add_argument("--out", type=Path, default=None, help="run folder for results.json [CPOD_OUT, default runs/<run_id>]")
    p.add_argument("--start-delay-s", default=None,
                   help="once every service is up, wait this long before tick 0: time for a viewer or an attached "
                        "tool (cpod_common.runner.hostile) to connect [CPOD_START_DELAY_S, default 0]")
    p.add_argument("--quiet", action="store_true", help="no line per simulated second")
    p.add_argument("--supervised", action="store_true",
                   help="started by `cpod run`: its notices on stdin (`gone <child> <why>`: a process of the run "
                        "died) fail the start at once when they come before tick 0")
    signing.add_key_dir_arg(p)
    add_recording_args(p)
    return p


def read_notices(inbox: Inbox) -> None:
    """Queue every line of stdin (the launcher's notices), on a thread of its own, until end of file."""
    def read():
        for line in sys.stdin:
            if line.strip():
                inbox.put("notice", line.strip())

    threading.Thread(target=read, name="launcher-notices", daemon=True).start()


def write_results(out: Path, res: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "results.json.tmp"
    tmp.write_text(json.dumps(finite_or_null(res), indent=2) + "\n")
    tmp.replace(out / "results.json")  # whole or not at all, even when killed while writing
    log(SERVICE, f"results: {out / 'results.json'}")


def main(argv=None) -> int:
    # config
    args = parse_or_exit(build_parser(), argv)
    try:
        delay = seconds_arg(args, "start_delay_s", "CPOD_START_DELAY_S", "0", positive=False)
    except UsageError as e:
        print(f"cpod-world: error: {e}", file=sys.stderr)
        return 2
    out = writable_out_dir(args, "cpod-world", Path("runs") / args.run_id)
    try:
        scenario = load_scenario(args.scenario)
    except scenarios.ScenarioError as e:
        print(f"cpod-world: error: --scenario: {e}", file=sys.stderr)
        return 2
    trial = scenario.draw(args.seed)
    keyring = signing.service_keyring("cpod-world", args, scenario, WORLD)
    # session, wiring
    startup = Startup("cpod-world", args.startup_timeout_s)
    session = open_session(args, "cpod-world", startup)
    node = WorldNode(args, session, scenario, trial, out, keyring=keyring)
    if args.supervised:
        read_notices(node.inbox)
    try:
        missing = node.wait_for_peers(startup)
        if node.stopping.is_set():
            return 0
        if missing and node.error is None:
            where = (f"the same Zenoh router (by default every service is a client of {DEFAULT_ROUTER}: `cpod router` "
                     f"starts one; the README has the recipe)" if args.mode == "client" else
                     "a Zenoh network that reaches this world (give each one --connect to it)")
            node.error = (f"after {startup.timeout_s:g} s these services are not up: {node.missing_text(missing)}; "
                          f"start each with --run-id {args.run_id} on {where}")
        if node.error is None:
            log(SERVICE, f"{WORLD_UP}{f'; tick 0 in {delay:g} s' if delay > 0 else ''}")  # the launcher reads it
        if node.error is None and delay > 0:  # a service gone during the delay fails the start too
            node.wait_for(lambda: node.error is not None, monotonic() + delay)
            if node.stopping.is_set():
                return 0
        if node.error is not None:  # the start failed: end the others, leave results.json, and say why (last)
            node.finish()
            write_results(out, node.results(interrupted=False))
            print(f"cpod-world: error: {node.error}", file=sys.stderr, flush=True)
            return EXIT_STARTUP
        # loop
        completed = node.run(args.quiet)
        interrupted = not completed and node.error is None
        node.record_end(interrupted)
        if node.error is not None:
            print(f"cpod-world: error: {node.error}", file=sys.stderr, flush=True)
        node.finish()
        # shutdown: the results (partial when stopped early: docs/faults.md)
        write_results(out, node.results(interrupted=interrupted))
        return EXIT_EGO_LOST if node.error is not None else 0
    finally:
        node.close()
