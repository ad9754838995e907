"""The vehicle service: one process per vehicle (``cpod-iov --vehicle ID``); the ego service runs the same loop.

Each tick k:
1. the world's SensorFrame k arrives;
2. a connected vehicle waits for the bridge's uplink report of tick k (the link state is then settled, see
   docs/services.md) and, only while its ``v2v/tx/<id>`` publisher is matched, encodes its map and puts it;
3. for every connected source it subscribes to, it waits for the bridge's LinkStats of tick k: the maps of
   tick k (if the link delivered any) have arrived before it;
4. the agent acts on the frame and the newest V2V maps; the subscriptions follow ``agent.v2v_sources()``
   (declared or undeclared, and when they changed a LinkRequest signed by this vehicle's key put on
   ``v2v/request/<id>``, *before* the Control goes out: the bridge opens a link only on such a request);
   then the Control k is published.
The run ends on the world's Tick with ``done``; the vehicle then stays until the world has gone (at most
:data:`AFTER_RUN_S`), so that the world, which writes the results, is the first process of a run to end.

Before its liveliness token, a vehicle asks the world for the run's manifest (cpod_common.runner.run_manifest) and
refuses to run a different trial (exit 2), then waits for the bridge's token; while it waits it says for
what, and after the startup timeout it gives up (exit 3), as it does when the world goes away before tick 0.

Every vehicle watches the liveliness of the connected vehicles and of the bridge (docs/faults.md), counting
a token only with its owner's proof (cpod_common.wire.liveliness; a forged one is refused and counted). A source
whose token goes away mid-run is *lost*: the vehicle waits for its link reports no more, drops its
subscription and tells the agent (``set_cooperative_available(src, False)``, when the agent has it); with
the bridge lost, every source is. ``report()`` (the ego's ``ego.json``) keeps when each loss was noticed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Callable

from cpod_common.planning.planner_config import load_scenario
from cpod_common.world import scenarios
from cpod_common.wire import signing
from cpod_common.wire.keys import Keys
from cpod_common.wire.liveliness import roster_of, token_key
from cpod_common.runner.run_manifest import agree_with_world, manifest_of
from cpod_common.wire.messages import (LinkRequest, LinkStats, MessageError, RxStats, SensingMap, SensorFrame, Tick,
                                       UplinkStats, decode_as, encode, tick_out_of_order)
from cpod_common.wire.rejections import Rejections
from cpod_common.wire.roster import Member
from cpod_common.runner.service_agents import AgentUnavailable, make_agent
from cpod_common.wire.transport import (BRIDGE_ID, Inbox, ServiceParser, Startup, add_after_world_arg, add_clock_args,
                                        add_transport_args, await_token, close_session, declare_publisher,
                                        install_stop_signals, is_put, log, monotonic, open_session, parse_or_exit,
                                        payload, stay_while, world_gone, writable_out_dir)

SERVICE = "iov"
KEY_KINDS = {"frame": "sensors", "tick": "tick", "stats": "stats", "uplink": "uplink", "map": "rx", "raw": "raw",
             "alive": "alive"}
REALTIME_WAIT_SHARE = 0.3  # realtime: wait at most this share of a tick for the bridge [dt]
AFTER_RUN_S = 30.0  # after the run, a vehicle waits at most this long for the world to go [s]


def bench_raw_key(keys: Keys, src: str) -> str:
    """Latency probe only: the same map put straight to the receivers, bypassing the bridge."""
    return f"{keys.ns}/bench/raw/{src}"


class VehicleNode:
    """One vehicle on Zenoh, around any agent of the VehicleAgent protocol."""

    def __init__(self, service: str, args, session, scenario, agent, latency_probe: bool = False,
                 keyring: signing.KeyRing | None = None):
        self.service, self.args, self.session, self.agent = service, args, session, agent
        self.keys = keys = Keys(args.run_id)
        self.vid = vid = agent.vehicle_id
        self.scenario = scenario
        self.connected = scenario.vehicle(vid).connected
        self.connected_ids = {v.id for v in scenario.vehicles if v.connected and v.id != vid}
        dt = scenario.sim.dt
        self.wait_s = args.tick_timeout_s if args.clock == "lockstep" else REALTIME_WAIT_SHARE * dt
        self.inbox = Inbox()
        self.stopping = install_stop_signals(self.inbox)
        # counters
        self.v2v_bytes = 0  # every rx payload accepted (signed by its source), as the bridge counts [bytes]
        self.v2v_messages = 0
        self.rejected = Rejections(lambda text: log(self.service, text), f"{vid}: ")  # docs/security.md
        self.received: list[tuple] = []  # accepted maps: (tick in hand on arrival, src, seq, bytes, sha256[:16])
        # receive-path checks (docs/security.md): ids of the run, the world's clock, what was taken per source
        self.ids = {v.id for v in scenario.vehicles}
        self.sources = {v.id for v in scenario.vehicles if v.connected}
        self.world_tick = -1  # the newest world Tick taken (each must be the one after)
        self.report_tick: dict[str, int] = {}  # per source, the newest link report towards this vehicle
        self.keyring = keyring if keyring is not None else signing.keyring_for(args, scenario, vid)
        self.gate = signing.MapReceiver(self.keyring, args.run_id, scenario.link.max_map_age_s, senders=self.sources)
        self.signer = signing.Signer(self.keyring.private, args.run_id, vid)  # its maps and link requests
        self.roster = roster_of(keys, scenario, self.keyring)
        self.request_seq = 0
        self.uplink_report = -1  # newest tick of the bridge's uplink report for this vehicle
        self.reports: set[tuple[str, int]] = set()  # (src, tick) of LinkStats towards this vehicle
        self.pending: dict[str, list[SensingMap]] = {}  # maps received per source, not yet given to the agent
        self.last_seq: dict[str, int] = {}
        self.tick = -1  # the tick being handled
        self.done_tick: int | None = None
        self.next_frame: SensorFrame | None = None
        self.latency_probe = latency_probe
        self.latency: dict[str, list] = {"tx": [], "rx": [], "raw": []}  # (src, seq, monotonic s)
        self.peers: set[str] = set()  # connected vehicles and the bridge, seen alive
        self.world_alive = False  # the world's liveliness token is there
        self.lost: dict[str, dict] = {}  # the ones gone since: id -> {service, tick, monotonic, time}
        # wiring: publishers and subscribers first, the liveliness token last (peers see it after them)
        self.control_pub = declare_publisher(session, keys.control(vid))
        self.decision_pub = declare_publisher(session, keys.decision(vid)) if hasattr(agent, "last_decision") else None
        self.received_pub = declare_publisher(session, keys.received(vid))
        self.tx_pub = declare_publisher(session, keys.v2v_tx(vid)) if self.connected else None
        self.request_pub = declare_publisher(session, keys.v2v_request(vid))
        self.raw_pub = declare_publisher(session, bench_raw_key(keys, vid)) if self.connected and latency_probe else None
        self.subs = [session.declare_subscriber(keys.sensors(vid), self.inbox.handler("frame")),
                     session.declare_subscriber(keys.tick(), self.inbox.handler("tick")),
                     session.declare_subscriber(keys.v2v_stats(), self.inbox.handler("stats")),
                     session.declare_subscriber(keys.v2v_uplink(), self.inbox.handler("uplink"))]
        if latency_probe:
            self.subs.append(session.declare_subscriber(f"{keys.ns}/bench/raw/*", self.inbox.handler("raw")))
        self.subs.append(session.liveliness().declare_subscriber(  # timed on arrival: the main thread may be planning
            keys.alive_all(), self.inbox.handler("alive", lambda s: (s, monotonic(), time.time())), history=True))
        self.rx_subs: dict[str, object] = {}
        self.follow_sources(agent.v2v_sources(), 0)
        self.token = session.liveliness().declare_token(token_key(keys, self.keyring.private, Member(vid, service)))

    # ------------------------------------------------------------------ V2V subscriptions
    def follow_sources(self, sources, tick: int) -> None:
        """Declare ``v2v/rx/<me>/<src>`` for each wanted source, undeclare the others (on demand); never a lost
        source's, nor any with the bridge lost. When that changes the set, ask the bridge for it from ``tick``
        on, in a signed LinkRequest (after the declarations, so the bridge has seen them when it takes it)."""
        # only connected vehicles have a map to send: a request naming another would be refused whole
        want = set() if BRIDGE_ID in self.lost else (set(sources) & self.sources) - set(self.lost)
        changed = want != set(self.rx_subs)  # the subscriptions are the last request's sources (none at first)
        for src in sorted(set(self.rx_subs) - want):
            self.rx_subs.pop(src).undeclare()
        for src in sorted(want - set(self.rx_subs)):
            self.rx_subs[src] = self.session.declare_subscriber(
                self.keys.v2v_rx(self.vid, src), self.inbox.handler("map", lambda s, src=src: (src, payload(s))))
        if changed:
            self.request_seq += 1
            req = LinkRequest(self.vid, self.request_seq, tick * self.scenario.sim.dt, tick, tuple(sorted(want)))
            self.request_pub.put(self.signer.seal(req))

    # ------------------------------------------------------------------ events
    def handle(self, ev) -> None:
        kind, value = ev
        if kind == "stop":
            return
        try:
            if kind == "frame":
                self.on_sensor_frame(decode_as(payload(value), SensorFrame))
            elif kind == "tick":
                self.on_tick(decode_as(payload(value), Tick))
            elif kind == "stats":
                self.on_stats(decode_as(payload(value), LinkStats))
            elif kind == "uplink":
                self.on_uplink(decode_as(payload(value), UplinkStats))
            elif kind == "map":
                self.on_map(*value)
            elif kind == "alive":
                self.on_alive(value)
            elif kind == "raw":  # the benchmark's direct path: the same checks as a map on rx, then timed
                src = str(value.key_expr).rsplit("/", 1)[-1]
                if is_put(value) and src != self.vid:
                    smap, reason, detail = self.gate.check(src, payload(value))
                    if smap is None:
                        self.rejected.add(KEY_KINDS[kind], reason, detail)
                    else:
                        self.latency["raw"].append((smap.sender, smap.seq, monotonic()))
        except MessageError as e:
            self.rejected.error(KEY_KINDS.get(kind, kind), e)

    # The semantic checks (docs/security.md): a valid message with a wrong sender, tick or seq is rejected and
    # counted, and changes nothing. A vehicle takes each world Tick in turn (the first it sees, then +1), a
    # frame only of the Tick in hand, and link reports only of known links, no later than the next tick.
    def on_tick(self, tick: Tick) -> None:
        reason = tick_out_of_order(tick, self.world_tick)
        if reason:
            self.rejected.add("tick", reason, f"Tick {tick.tick} after {self.world_tick}")
            return
        self.world_tick = tick.tick
        if tick.done:
            self.done_tick = tick.tick

    def on_sensor_frame(self, frame: SensorFrame) -> None:
        if frame.vehicle != self.vid:
            self.rejected.add("sensors", "wrong_sender", f"a frame of {frame.vehicle!r}")
        elif frame.tick <= max(self.tick, self.next_frame.tick if self.next_frame is not None else -1):
            self.rejected.add("sensors", "replay", f"frame {frame.tick} at tick {self.tick}")
        elif frame.tick != self.world_tick:
            self.rejected.add("sensors", "wrong_tick", f"frame {frame.tick} at world tick {self.world_tick}")
        else:
            self.next_frame = frame

    def on_uplink(self, up: UplinkStats) -> None:
        """The bridge has settled tick ``up.tick`` for source ``up.src``: this vehicle's own may send its map."""
        if up.src not in self.sources:
            self.rejected.add("uplink", "wrong_sender", f"UplinkStats of {up.src!r}")
        elif up.tick > self.world_tick + 1:
            self.rejected.add("uplink", "wrong_tick", f"UplinkStats of tick {up.tick} at world tick {self.world_tick}")
        elif up.src == self.vid:
            if up.tick <= self.uplink_report:
                self.rejected.add("uplink", "replay", f"uplink report {up.tick} after {self.uplink_report}")
            else:
                self.uplink_report = up.tick

    def on_stats(self, st: LinkStats) -> None:
        if st.src not in self.sources or st.src == st.dst or st.dst not in self.ids:
            self.rejected.add("stats", "wrong_sender", f"LinkStats {st.src!r} -> {st.dst!r}")
        elif st.tick > self.world_tick + 1:
            self.rejected.add("stats", "wrong_tick", f"LinkStats of tick {st.tick} at world tick {self.world_tick}")
        elif st.dst == self.vid:
            if st.tick < self.tick:  # a tick already acted on
                self.rejected.add("stats", "late", f"link report {st.src} {st.tick} at tick {self.tick}")
            elif st.tick <= self.report_tick.get(st.src, -1):
                self.rejected.add("stats", "replay", f"link report {st.src} {st.tick}")
            else:
                self.report_tick[st.src] = st.tick
                self.reports.add((st.src, st.tick))

    def on_alive(self, arrival) -> None:
        """A liveliness token of the run came or went; a watched peer that goes mid-run is lost for good.

        ``arrival``: (sample, monotonic and wall time of its arrival on Zenoh's thread); the loss keeps both that
        (``monotonic``, ``time``) and when this thread acted on it (``handled``): a planning ego acts after its
        decision in hand."""
        sample, at, wall = arrival
        member = self.roster.member_of(sample.key_expr, is_put(sample), self.rejected)
        if member is None:
            return
        service, vid = member.service, member.id
        if service == "world":
            self.world_alive = is_put(sample)
            return
        if vid not in self.connected_ids and not (service == "v2v_bridge" and vid == BRIDGE_ID):
            return
        if is_put(sample):
            self.peers.add(vid)
        elif vid in self.peers and vid not in self.lost and self.done_tick is None:
            self.lost[vid] = {"service": service, "tick": self.tick, "monotonic": at, "time": wall,
                              "handled": monotonic()}
            log(self.service, f"{self.vid}: tick {self.tick}: lost {service}/{vid} (liveliness): "
                              f"cooperative perception from {'every source' if vid == BRIDGE_ID else vid} unavailable")
            hook = getattr(self.agent, "set_cooperative_available", None)
            if hook is not None:
                for src in sorted(self.connected_ids) if vid == BRIDGE_ID else [vid]:
                    hook(src, False)
            self.follow_sources(self.agent.v2v_sources(), self.tick + 1)

    def gone(self, src: str) -> bool:
        """No link reports will come for ``src``: it, or the bridge, is lost."""
        return src in self.lost or BRIDGE_ID in self.lost

    def on_map(self, src: str, data: bytes) -> None:
        """A map on ``v2v/rx/<me>/<src>``: taken only from a followed source, signed by that source's key (the
        envelope of cpod_common.wire.signing), with a seq newer than any taken and no later than the next tick."""
        if src not in self.rx_subs:
            self.rejected.add("rx", "unsubscribed", f"a map on the rx key of {src!r}, not followed now")
            return
        smap, reason, detail = self.gate.accept(src, data, self.world_tick)
        if smap is None:
            self.rejected.add("rx", reason, detail)
            return
        now = self.world_tick * self.scenario.sim.dt
        if now - smap.t > self.gate.max_age_s + 1e-9:  # too old to be used already (a replayed genuine map): not metered
            self.rejected.add("rx", "stale", f"{src} map of t={smap.t:g} s on arrival at t={now:g} s "
                                             f"(max age {self.gate.max_age_s:g} s)")
            return
        self.v2v_bytes += len(data)
        self.v2v_messages += 1
        if self.latency_probe:
            self.latency["rx"].append((src, smap.seq, monotonic()))
        self.received.append((self.tick, src, smap.seq, len(data), hashlib.sha256(data).hexdigest()[:16]))
        self.pending.setdefault(src, []).append(smap)

    def take_maps(self, k: int, t: float | None = None) -> dict[str, SensingMap]:
        """Per subscribed source, the newest map with seq <= k not yet given; later seqs wait for their tick.
        At time ``t`` [s], a map older than ``[v2v] max_map_age_s`` is stale: rejected, not given."""
        v2v = {}
        for src, maps in list(self.pending.items()):
            now = [m for m in maps if m.seq <= k]
            self.pending[src] = [m for m in maps if m.seq > k]
            if src in self.rx_subs and now:
                newest = max(now, key=lambda m: m.seq)
                if t is not None and self.gate.stale(newest, t):
                    self.rejected.add("rx", "stale", f"{src} map of t={newest.t:g} s at t={t:g} s "
                                                     f"(max age {self.gate.max_age_s:g} s)")
                elif newest.seq > self.last_seq.get(src, -1):
                    self.last_seq[src] = newest.seq
                    v2v[src] = newest
        return v2v

    def wait_for(self, ready: Callable[[], bool], timeout: float) -> bool:
        """Handle events until ``ready()`` or the timeout [s]; False on a timeout or a stop."""
        return self.inbox.pump_until(ready, monotonic() + timeout, self.handle, self.stopping)

    # ------------------------------------------------------------------ one tick
    def on_frame(self, frame: SensorFrame) -> None:
        k = self.tick = frame.tick
        if self.tx_pub is not None:
            if (not self.wait_for(lambda: self.uplink_report >= k or BRIDGE_ID in self.lost, self.wait_s)
                    and not self.stopping.is_set()):
                log(self.service, f"{self.vid}: tick {k}: no uplink report from the bridge; sending on the matching seen now")
            # on demand: no subscriber at the bridge, no encoding; and only every [v2v] map_period_s, the rate at
            # which the ego reads a map (docs/services.md): no metered byte goes unused
            if k % self.scenario.map_every == 0 and self.tx_pub.matching_status.matching:
                data = self.signer.seal(frame.map)
                if self.latency_probe:
                    self.latency["tx"].append((self.vid, frame.map.seq, monotonic()))
                self.tx_pub.put(data)
                if self.raw_pub is not None:
                    self.raw_pub.put(data)
        expect = [src for src in sorted(self.rx_subs) if src in self.connected_ids]
        if expect and not self.wait_for(lambda: all((s, k) in self.reports or self.gone(s) for s in expect),
                                        self.wait_s):
            if not self.stopping.is_set():
                missing = [s for s in expect if (s, k) not in self.reports and not self.gone(s)]
                log(self.service, f"{self.vid}: tick {k}: no link report for {', '.join(missing)}; acting without")
        self.reports = {r for r in self.reports if r[1] > k}
        v2v = self.take_maps(k, frame.t)
        control = self.agent.act(frame, v2v)
        decision = getattr(self.agent, "last_decision", None)
        if self.decision_pub is not None and decision is not None and decision.tick == k:
            self.decision_pub.put(encode(decision))
        self.follow_sources(self.agent.v2v_sources(), k + 1)  # before the Control: the bridge sees it in that order
        self.received_pub.put(encode(RxStats(self.vid, k, self.v2v_bytes, self.v2v_messages)))  # the world: before it
        self.control_pub.put(encode(control))

    def run(self) -> int:
        world_seen = False
        while not self.stopping.is_set():
            if self.next_frame is not None:
                frame, self.next_frame = self.next_frame, None
                if frame.tick > self.tick:
                    self.on_frame(frame)
                continue
            if self.done_tick is not None:
                return 0
            world_seen |= self.world_alive
            if world_seen and not self.world_alive:
                code = world_gone(f"cpod-{self.service}", f"{self.vid}: ", self.world_tick >= 0, self.world_tick,
                                  self.inbox, self.handle, lambda: self.world_alive or self.done_tick is not None,
                                  self.stopping)
                if code is not None:
                    return code
                continue  # its done Tick came (perhaps after a frame), its token is back, or a stop signal
            ev = self.inbox.get(None)
            self.handle(ev)
        return 0

    def linger(self, timeout_s: float = AFTER_RUN_S) -> None:
        """After the run, stay until the world's token goes (it is the last to end: compose ends on its exit),
        handling only liveliness; at most ``timeout_s``."""
        stay_while(lambda: self.world_alive, self.inbox, self.handle, self.stopping, timeout_s, self.args.after_world_s)

    def report(self) -> dict:
        return {"vehicle": self.vid, "v2v_bytes": self.v2v_bytes, "v2v_messages": self.v2v_messages,
                "rejected": self.rejected.as_dict(), "lost": self.lost,
                "received": [list(r) for r in self.received]}

    def write_latency(self, out: Path | None) -> None:
        if self.latency_probe and out is not None:
            out.mkdir(parents=True, exist_ok=True)
            (out / f"latency-{self.vid}.json").write_text(json.dumps(self.latency))

    def close(self) -> None:
        close_session(self.session, list(self.rx_subs.values()) + self.subs)


def build_parser(prog: str = "cpod-iov", ego: bool = False) -> argparse.ArgumentParser:
    p = ServiceParser(prog=prog, description="A vehicle process: its agent on its own SensorFrame, and its V2V map "
                                             "on demand." if not ego else "The ego vehicle's process.")
    add_transport_args(p)
    add_clock_args(p)
    if not ego:
        p.add_argument("--vehicle", required=True, help="the vehicle id in the scenario (an obstacle vehicle)")
    p.add_argument("--out", type=Path, default=None, help="run folder for this process's reports [CPOD_OUT]")
    p.add_argument("--latency-probe", action="store_true", help="benchmark: also put maps on a raw key and log times")
    add_after_world_arg(p)
    signing.add_key_dir_arg(p)
    return p


def write_report(out: Path | None, name: str, report: dict) -> None:
    """``<out>/<name>``, whole or not at all (the world polls for it at the end of the run)."""
    if out is None:
        return
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / (name + ".tmp")
    tmp.write_text(json.dumps(report))
    tmp.replace(out / name)


def load_trial(prog: str, args):
    """The scenario and the trial of the seed, or exit 2 with the reason."""
    try:
        scenario = load_scenario(args.scenario)
    except scenarios.ScenarioError as e:
        print(f"{prog}: error: --scenario: {e}", file=sys.stderr)
        sys.exit(2)
    return scenario, scenario.draw(args.seed)


def await_bridge(session, args, scenario, keyring, startup: Startup) -> None:
    """Until the bridge's genuine token is there: it declares its subscriptions before it, so a vehicle that has
    seen it knows them, and its Control of tick 0 (and its first link request) reaches the bridge too."""
    keys = Keys(args.run_id)
    await_token(session, keys.alive_of(BRIDGE_ID, BRIDGE_ID), startup, "the V2V bridge",
                f"start cpod-v2v-bridge with --run-id {args.run_id}", roster_of(keys, scenario, keyring).genuine)


def main(argv=None) -> int:
    # config
    args = parse_or_exit(build_parser(), argv)
    scenario, trial = load_trial("cpod-iov", args)
    ids = [v.id for v in scenario.vehicles]
    if args.vehicle not in ids or args.vehicle == scenario.ego.id:
        others = [v for v in ids if v != scenario.ego.id]
        print(f"cpod-iov: error: --vehicle: {args.vehicle!r} is not an obstacle vehicle of {scenario.name} "
              f"(one of {', '.join(others)})", file=sys.stderr)
        return 2
    try:
        agent = make_agent(scenario, trial, args.vehicle, "driver", args.seed)
    except AgentUnavailable as e:
        print(f"cpod-iov: error: {e}", file=sys.stderr)
        return 2
    keyring = signing.service_keyring("cpod-iov", args, scenario, args.vehicle)
    out = writable_out_dir(args, "cpod-iov")
    # session, the run's manifest, wiring
    startup = Startup("cpod-iov", args.startup_timeout_s)
    session = open_session(args, "cpod-iov", startup)
    agree_with_world(session, manifest_of(SERVICE, args.vehicle, args, scenario), startup, "cpod-iov",
                     args.connect)
    await_bridge(session, args, scenario, keyring, startup)  # before this vehicle's own token
    node = VehicleNode(SERVICE, args, session, scenario, agent, latency_probe=args.latency_probe, keyring=keyring)
    # loop, shutdown
    try:
        code = node.run()
        if node.done_tick is not None:  # what it rejected, for the world's results.json
            write_report(out, f"iov-{node.vid}.json", {"vehicle": node.vid, "rejected": node.rejected.as_dict()})
            node.linger()
        return code
    finally:
        node.write_latency(out)
        node.close()
