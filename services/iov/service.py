"""The vehicle service: one process per vehicle (``cpod-iov --vehicle ID``); the ego service runs the same loop.

Each tick k:
1. the world's SensorFrame k arrives;
2. a connected vehicle waits for the bridge's uplink report of tick k (the link state is then settled, see
   docs/services.md) and, only while its ``v2v/tx/<id>`` publisher is matched, encodes its map and puts it;
3. for every connected source it subscribes to, it waits for the bridge's LinkStats of tick k: the maps of
   tick k (if the link delivered any) have arrived before it;
4. the agent acts on the frame and the newest V2V maps; the subscriptions follow ``agent.v2v_sources()``
   (declared or undeclared *before* the Control goes out); then the Control k is published.
The run ends on the world's Tick with ``done``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable

from cpod_common import scenarios
from cpod_common.keys import Keys
from cpod_common.messages import LinkStats, MessageError, SensingMap, SensorFrame, Tick, decode_as, encode
from cpod_common.service_agents import AgentUnavailable, make_agent
from cpod_common.transport import (BRIDGE_ID, Inbox, ServiceParser, add_clock_args, add_transport_args,
                                   close_session, install_stop_signals, is_put, log, monotonic, open_session,
                                   parse_or_exit, payload)

SERVICE = "iov"
REALTIME_WAIT_SHARE = 0.3  # realtime: wait at most this share of a tick for the bridge [dt]


def bench_raw_key(keys: Keys, src: str) -> str:
    """Latency probe only: the same map put straight to the receivers, bypassing the bridge."""
    return f"{keys.ns}/bench/raw/{src}"


class VehicleNode:
    """One vehicle on Zenoh, around any agent of the VehicleAgent protocol."""

    def __init__(self, service: str, args, session, scenario, agent, latency_probe: bool = False):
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
        self.v2v_bytes = 0  # every rx payload, as the bridge counts what it delivers [bytes]
        self.v2v_messages = 0
        self.ignored = 0  # maps of a wrong seq (not newer than one already taken), a wrong sender, or unsubscribed
        self.bad_messages = 0
        self.received: list[tuple[int, str, int, int]] = []  # (tick in hand on arrival, src, seq, bytes)
        self.uplink_report = -1  # newest tick of the bridge's uplink report for this vehicle
        self.reports: set[tuple[str, int]] = set()  # (src, tick) of LinkStats towards this vehicle
        self.pending: dict[str, list[SensingMap]] = {}  # maps received per source, not yet given to the agent
        self.last_seq: dict[str, int] = {}
        self.tick = -1  # the tick being handled
        self.done_tick: int | None = None
        self.next_frame: SensorFrame | None = None
        self.latency_probe = latency_probe
        self.latency: dict[str, list] = {"tx": [], "rx": [], "raw": []}  # (src, seq, monotonic s)
        # wiring: publishers and subscribers first, the liveliness token last (peers see it after them)
        self.control_pub = session.declare_publisher(keys.control(vid))
        self.decision_pub = session.declare_publisher(keys.decision(vid)) if hasattr(agent, "last_decision") else None
        self.tx_pub = session.declare_publisher(keys.v2v_tx(vid)) if self.connected else None
        self.raw_pub = session.declare_publisher(bench_raw_key(keys, vid)) if self.connected and latency_probe else None
        self.subs = [session.declare_subscriber(keys.sensors(vid), self.inbox.handler("frame")),
                     session.declare_subscriber(keys.tick(), self.inbox.handler("tick")),
                     session.declare_subscriber(keys.v2v_stats(), self.inbox.handler("stats"))]
        if latency_probe:
            self.subs.append(session.declare_subscriber(f"{keys.ns}/bench/raw/*", self.inbox.handler("raw")))
        self.rx_subs: dict[str, object] = {}
        self.follow_sources(agent.v2v_sources())
        self.token = session.liveliness().declare_token(keys.alive(service, vid))

    # ------------------------------------------------------------------ V2V subscriptions
    def follow_sources(self, sources) -> None:
        """Declare ``v2v/rx/<me>/<src>`` for each wanted source, undeclare the others (on demand)."""
        want = set(sources)
        for src in sorted(set(self.rx_subs) - want):
            self.rx_subs.pop(src).undeclare()
        for src in sorted(want - set(self.rx_subs)):
            self.rx_subs[src] = self.session.declare_subscriber(
                self.keys.v2v_rx(self.vid, src), self.inbox.handler("map", lambda s, src=src: (src, payload(s))))

    # ------------------------------------------------------------------ events
    def handle(self, ev) -> None:
        kind, value = ev
        if kind == "stop":
            return
        try:
            if kind == "frame":
                frame = decode_as(payload(value), SensorFrame)
                if self.next_frame is None or frame.tick > self.next_frame.tick:
                    self.next_frame = frame
            elif kind == "tick":
                tick = decode_as(payload(value), Tick)
                if tick.done:
                    self.done_tick = tick.tick
            elif kind == "stats":
                st = decode_as(payload(value), LinkStats)
                if st.dst == BRIDGE_ID and st.src == self.vid:
                    self.uplink_report = max(self.uplink_report, st.tick)
                elif st.dst == self.vid:
                    self.reports.add((st.src, st.tick))
            elif kind == "map":
                self.on_map(*value)
            elif kind == "raw":
                if is_put(value):
                    smap = decode_as(payload(value), SensingMap)
                    if smap.sender != self.vid:
                        self.latency["raw"].append((smap.sender, smap.seq, monotonic()))
        except MessageError as e:
            self.bad_messages += 1
            log(self.service, f"{self.vid}: ignored a bad {kind} message: {e}")

    def on_map(self, src: str, data: bytes) -> None:
        self.v2v_bytes += len(data)
        self.v2v_messages += 1
        try:
            smap = decode_as(data, SensingMap)
        except MessageError as e:
            self.bad_messages += 1
            log(self.service, f"{self.vid}: ignored a bad map from {src}: {e}")
            return
        if self.latency_probe:
            self.latency["rx"].append((src, smap.seq, monotonic()))
        self.received.append((self.tick, src, smap.seq, len(data)))
        if smap.sender != src or src not in self.rx_subs or smap.seq <= self.last_seq.get(src, -1):
            self.ignored += 1
            return
        self.pending.setdefault(src, []).append(smap)

    def take_maps(self, k: int) -> dict[str, SensingMap]:
        """Per subscribed source, the newest map with seq <= k not yet given; later seqs wait for their tick."""
        v2v = {}
        for src, maps in list(self.pending.items()):
            now = [m for m in maps if m.seq <= k]
            self.pending[src] = [m for m in maps if m.seq > k]
            if src in self.rx_subs and now:
                newest = max(now, key=lambda m: m.seq)
                if newest.seq > self.last_seq.get(src, -1):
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
            if not self.wait_for(lambda: self.uplink_report >= k, self.wait_s) and not self.stopping.is_set():
                log(self.service, f"{self.vid}: tick {k}: no uplink report from the bridge; sending on the matching seen now")
            if self.tx_pub.matching_status.matching:  # on demand: no subscriber at the bridge, no encoding
                data = encode(frame.map)
                if self.latency_probe:
                    self.latency["tx"].append((self.vid, frame.map.seq, monotonic()))
                self.tx_pub.put(data)
                if self.raw_pub is not None:
                    self.raw_pub.put(data)
        expect = [src for src in sorted(self.rx_subs) if src in self.connected_ids]
        if expect and not self.wait_for(lambda: all((s, k) in self.reports for s in expect), self.wait_s):
            if not self.stopping.is_set():
                missing = [s for s in expect if (s, k) not in self.reports]
                log(self.service, f"{self.vid}: tick {k}: no link report for {', '.join(missing)}; acting without")
        self.reports = {r for r in self.reports if r[1] > k}
        v2v = self.take_maps(k)
        control = self.agent.act(frame, v2v)
        decision = getattr(self.agent, "last_decision", None)
        if self.decision_pub is not None and decision is not None and decision.tick == k:
            self.decision_pub.put(encode(decision))
        self.follow_sources(self.agent.v2v_sources())  # before the Control: the bridge sees it in that order
        self.control_pub.put(encode(control))

    def run(self) -> int:
        while not self.stopping.is_set():
            if self.next_frame is not None:
                frame, self.next_frame = self.next_frame, None
                if frame.tick > self.tick:
                    self.on_frame(frame)
                continue
            if self.done_tick is not None:
                return 0
            ev = self.inbox.get(None)
            self.handle(ev)
        return 0

    def report(self) -> dict:
        return {"vehicle": self.vid, "v2v_bytes": self.v2v_bytes, "v2v_messages": self.v2v_messages,
                "ignored": self.ignored, "bad_messages": self.bad_messages,
                "received": [list(r) for r in self.received]}

    def write_latency(self, out: Path | None) -> None:
        if self.latency_probe and out is not None:
            out.mkdir(parents=True, exist_ok=True)
            (out / f"latency-{self.vid}.json").write_text(json.dumps(self.latency))

    def close(self) -> None:
        for sub in list(self.rx_subs.values()) + self.subs:
            try:
                sub.undeclare()
            except Exception:
                pass
        close_session(self.session)


def build_parser(prog: str = "cpod-iov", ego: bool = False) -> argparse.ArgumentParser:
    p = ServiceParser(prog=prog, description="A vehicle process: its agent on its own SensorFrame, and its V2V map "
                                             "on demand." if not ego else "The ego vehicle's process.")
    add_transport_args(p)
    add_clock_args(p)
    if not ego:
        p.add_argument("--vehicle", required=True, help="the vehicle id in the scenario (an obstacle vehicle)")
    p.add_argument("--out", type=Path, default=None, help="run folder for this process's reports [CPOD_OUT]")
    p.add_argument("--latency-probe", action="store_true", help="benchmark: also put maps on a raw key and log times")
    return p


def load_trial(prog: str, args):
    """The scenario and the trial of the seed, or exit 2 with the reason."""
    try:
        scenario = scenarios.load(args.scenario)
    except scenarios.ScenarioError as e:
        print(f"{prog}: error: --scenario: {e}", file=sys.stderr)
        sys.exit(2)
    return scenario, scenario.draw(args.seed)


def out_dir(args) -> Path | None:
    import os

    if args.out is not None:
        return args.out
    env = os.environ.get("CPOD_OUT")
    return Path(env) if env else None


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
    # session, wiring
    session = open_session(args)
    node = VehicleNode(SERVICE, args, session, scenario, agent, latency_probe=args.latency_probe)
    # loop, shutdown
    try:
        return node.run()
    finally:
        node.write_latency(out_dir(args))
        node.close()
