"""The V2V bridge service (``cpod-v2v-bridge``): the emulated radio between vehicles, on demand and metered.

For every connected source ``src`` and every other vehicle ``dst`` it holds an rx publisher on
``v2v/rx/<dst>/<src>``. A link is *open* while ``dst`` asks for it, in a LinkRequest signed by ``dst``'s key on
``v2v/request/<dst>`` (the newest one due), and that publisher is matched (``dst`` subscribes): a subscriber
that nobody asked for opens nothing, is refused (``subscription/unrequested``) and gets nothing from the
bridge. The bridge subscribes to ``v2v/tx/<src>`` only while one of ``src``'s links is open, so an unwanted
map is never even encoded at the source. Per tick k, in two phases (docs/services.md, "Lockstep and V2V
timing"):

- **settle k** (once every vehicle's Control k-1 has arrived here; or the world's Tick k has, plus the wait
  of one tick timeout, when the world went on without a vehicle): take the requests due and the matching
  status of every rx publisher, (un)declare the tx subscriptions, then put one uplink report
  ``UplinkStats(src, k)`` per connected source (on ``v2v/uplink``). A source handles its frame k only after its
  report, by which time it has seen the bridge's tx declaration (same link, sent earlier).
- **deliver k** (once the truth k and the map k of every subscribed source are here): apply the link model
  (:mod:`cpod_common.world.link_model`; range from the world's truth, see below), put the delivered maps on rx, then
  put ``LinkStats(src, dst, k)`` for each open link: the receiver acts once it holds these reports.

A vehicle whose liveliness token goes away mid-run is *gone* (docs/faults.md): the bridge waits for
neither its Control nor its map any more, and its links as a source close (no more reports for them).

It announces itself (its liveliness token, with its proof: cpod_common.wire.liveliness) as soon as it is wired,
and says every few seconds which vehicles it still waits for before tick 0; it counts only genuine tokens. Like a vehicle, it first agrees with the world's run manifest,
and after the run stays until the world has gone.

Range uses the true positions of the tick (``world/truth``), exactly as the in-process Simulation does; the
bridge stands for the radio channel, which is part of the environment. No vehicle reads the truth.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from cpod_common.planning.planner_config import load_scenario
from cpod_common.world import scenarios
from cpod_common.wire import signing
from cpod_common.wire.keys import Keys
from cpod_common.world.link_model import Link, link_rng
from cpod_common.wire.liveliness import roster_of, token_key
from cpod_common.wire.messages import (Control, GroundTruth, LinkStats, MessageError, Tick, UplinkStats, decode_as,
                                       encode, tick_out_of_order)
from cpod_common.wire.rejections import Rejections
from cpod_common.wire.roster import Member
from cpod_common.runner.run_manifest import agree_with_world, manifest_of
from cpod_common.runner.recording import (add_recording_args, close_recording, log_event, log_link_bytes, open_recording,
                                   recording_options, set_time)
from cpod_common.wire.transport import (BRIDGE_ID, WAIT_REPORT_S, Inbox, ServiceParser, Startup, add_after_world_arg,
                                        add_clock_args, add_transport_args, close_session, declare_publisher,
                                        install_stop_signals, is_put, log, missing_text, monotonic, open_session,
                                        parse_or_exit, payload, stay_while, world_gone, writable_out_dir)

SERVICE = "v2v_bridge"
BRIDGE_REPORT = "v2v_bridge.json"  # what the bridge rejected, for the world's results.json
KEY_KINDS = {"map": "tx", "request": "request", "truth": "truth", "control": "control", "tick": "tick",
             "alive": "alive"}
REALTIME_WAIT_SHARE = 0.3  # realtime: wait at most this share of a tick for late maps [dt]
VEHICLE_SERVICES = ("ego", "iov")
AFTER_RUN_S = 30.0  # after the run, the bridge waits at most this long for the world to go [s]


class LinkRequests:
    """The receivers' signed link requests: which links each one asks for, from which tick on.

    ``take(dst, data, tick)`` checks a request put on ``v2v/request/<dst>`` (``gate``: its envelope, sender and
    signature) and that it is newer than the last one taken from dst (else ``replay``), asks only for
    connected ``sources`` other than dst (``invalid``) and is for a tick at most two past ``tick``, the newest
    the bridge knows (``wrong_tick``); it returns ``(None, "")`` or ``(reason, detail)``. ``due(k)``: the links
    ``(src, dst)`` asked for at tick k, per receiver by its newest request whose tick is k or before."""

    AHEAD = 2  # ticks: a request made while acting on tick k is for k + 1, and may arrive before Tick k + 1

    def __init__(self, gate: signing.EnvelopeGate, sources):
        self.gate, self.sources = gate, frozenset(sources)
        self.pending: dict[str, list[tuple[int, frozenset]]] = {}  # per receiver: (from tick, sources), by seq
        self.seq: dict[str, int] = {}  # per receiver, the newest request seq taken

    def take(self, dst: str, data, tick: int) -> tuple[str | None, str]:
        req, reason, detail = self.gate.check(dst, data)
        if req is None:
            return reason, detail
        if req.seq <= self.seq.get(dst, -1):
            return "replay", f"{dst} link request seq {req.seq} after {self.seq[dst]}"
        if not set(req.sources) <= self.sources:
            return "invalid", f"{dst} asks for maps of {', '.join(req.sources)}, not all connected vehicles"
        if req.tick > tick + self.AHEAD:
            return "wrong_tick", f"{dst} link request for tick {req.tick} at tick {tick}"
        self.seq[dst] = req.seq
        self.pending.setdefault(dst, []).append((req.tick, frozenset(req.sources)))
        return None, ""

    def due(self, k: int) -> set[tuple[str, str]]:
        out = set()
        for dst, reqs in self.pending.items():
            due = [r for r in reqs if r[0] <= k]
            if due:
                self.pending[dst] = [due[-1]] + [r for r in reqs if r[0] > k]
                out |= {(src, dst) for src in due[-1][1]}
        return out


class Bridge:
    def __init__(self, args, session, scenario, rec=None, keyring: signing.KeyRing | None = None):
        self.args, self.session, self.scenario = args, session, scenario
        self.rec = rec  # the Rerun recording (bytes per link, links opening and closing), or None
        self.keys = keys = Keys(args.run_id)
        self.ids = [v.id for v in scenario.vehicles]
        self.sources = [v.id for v in scenario.vehicles if v.connected]
        dt = scenario.sim.dt
        self.wait_s = args.tick_timeout_s if args.clock == "lockstep" else REALTIME_WAIT_SHARE * dt
        self.inbox = Inbox()
        self.stopping = install_stop_signals(self.inbox)
        index = {v: i for i, v in enumerate(self.ids)}
        self.links = {(s, d): Link(scenario.link, dt, link_rng(args.seed, index[s], index[d]))
                      for s in self.sources for d in self.ids if d != s}
        # state
        self.alive: set[str] = set()
        self.world_alive = False
        self.settled = -1  # the newest tick whose link state is settled
        self.delivered = -1
        self.open: set[tuple[str, str]] = set()  # (src, dst) links open for the settled tick
        self.expect: set[str] = set()  # sources whose map of the settled tick is awaited
        self.truth: dict[int, dict[str, tuple[float, float]]] = {}
        self.truth_at: dict[int, float] = {}  # when the truth of a tick arrived [monotonic s]
        self.maps: dict[tuple[str, int], bytes] = {}
        self.controls: dict[int, set[str]] = {}
        self.world_tick = -1
        self.tick_at: dict[int, float] = {}  # when the world's Tick of a tick arrived [monotonic s]
        self.done_tick: int | None = None
        self.uplink = {s: [0, 0, 0] for s in self.sources}  # bytes total, bytes this tick, messages
        self.rejected = Rejections(lambda text: log(SERVICE, text))  # docs/security.md
        # a map is taken only signed by its source's key (cpod_common.wire.signing): a forged one is neither
        # delivered nor metered; a link opens only on its receiver's signed request
        keyring = keyring if keyring is not None else signing.keyring_for(args, scenario, BRIDGE_ID)
        self.gate = signing.MapGate(keyring, args.run_id, senders=self.sources)
        self.link_requests = LinkRequests(
            signing.EnvelopeGate(keyring, args.run_id, signing.REQUEST_KIND, senders=self.ids), self.sources)
        self.roster = roster_of(keys, scenario, keyring)
        self.unrequested: set[tuple[str, str]] = set()  # links matched at the last settle that nobody asked for
        # wiring
        self.stats_pub = declare_publisher(session, keys.v2v_stats())
        self.uplink_pub = declare_publisher(session, keys.v2v_uplink())
        self.rx_pubs = {(s, d): declare_publisher(session, keys.v2v_rx(d, s)) for (s, d) in self.links}
        self.tx_subs: dict[str, object] = {}
        self.subs = [session.declare_subscriber(keys.v2v_request_all(), self.inbox.handler("request")),
                     session.declare_subscriber(keys.truth(), self.inbox.handler("truth")),
                     session.declare_subscriber(keys.tick(), self.inbox.handler("tick")),
                     session.declare_subscriber(keys.control_all(), self.inbox.handler("control")),
                     session.liveliness().declare_subscriber(keys.alive_all(), self.inbox.handler("alive"),
                                                             history=True)]
        self.token = session.liveliness().declare_token(token_key(keys, keyring.private, Member(BRIDGE_ID, SERVICE)))

    # ------------------------------------------------------------------ events
    def handle(self, ev) -> None:
        kind, value = ev
        if kind == "stop":
            return
        try:
            if kind == "map":
                self.on_map(*value)
            elif kind == "request":
                self.on_request(self.keys.parse_v2v_request(value.key_expr), payload(value))
            elif kind == "truth":
                self.on_truth(decode_as(payload(value), GroundTruth))
            elif kind == "control":
                self.on_control(self.keys.parse_control(value.key_expr), decode_as(payload(value), Control))
            elif kind == "tick":
                self.on_tick(decode_as(payload(value), Tick))
            elif kind == "alive":
                member = self.roster.member_of(value.key_expr, is_put(value), self.rejected)
                if member is not None and member.service == "world":
                    self.world_alive = is_put(value)
                if member is not None and member.service in VEHICLE_SERVICES:
                    (self.alive.add if is_put(value) else self.alive.discard)(member.id)
        except MessageError as e:
            self.rejected.error(KEY_KINDS.get(kind, kind), e)
        except ValueError as e:  # a key that does not parse
            self.rejected.add(KEY_KINDS.get(kind, kind), "invalid", str(e))

    # The semantic checks (docs/security.md): a valid message with a wrong sender, tick or seq is rejected and
    # counted, and changes nothing.
    def on_map(self, src: str, data: bytes) -> None:
        """A map on ``v2v/tx/<src>``: signed by src, of the settled tick (or the next), not seen before. The
        signed body is not decoded here: the envelope's seq is signed, the envelope goes on unchanged and the
        receiver checks the body (docs/security.md)."""
        env, reason, detail = self.gate.check_envelope(src, data)
        if env is None:
            self.rejected.add("tx", reason, detail)
            return
        k = env.seq
        if k <= self.delivered:  # its tick is closed: an old replay, or a source past its timeout
            self.rejected.add("tx", "late", f"{src} map seq {k}, tick {self.delivered} already delivered")
        elif (src, k) in self.maps:
            self.rejected.add("tx", "replay", f"{src} map seq {k} again")
        elif k > self.settled + 1:
            self.rejected.add("tx", "wrong_tick", f"{src} map seq {k} at settled tick {self.settled}")
        else:
            self.maps[(src, k)] = data
            up = self.uplink[src]
            up[0] += len(data)
            up[1] += len(data)
            up[2] += 1

    def on_request(self, dst: str, data: bytes) -> None:
        """A LinkRequest on ``v2v/request/<dst>`` (:class:`LinkRequests`); a bad one is counted, nothing else."""
        reason, detail = self.link_requests.take(dst, data, max(self.world_tick, self.settled))
        if reason is not None:
            self.rejected.add("request", reason, detail)

    def on_truth(self, gt: GroundTruth) -> None:
        # the world puts a tick's truth right after its Tick (one session, in order)
        if gt.tick != self.world_tick:
            self.rejected.add("truth", "wrong_tick", f"truth of tick {gt.tick} at world tick {self.world_tick}")
        elif gt.tick in self.truth or gt.tick <= self.delivered:
            self.rejected.add("truth", "replay", f"truth of tick {gt.tick} again")
        else:
            self.truth[gt.tick] = {v.id: (v.x, v.y) for v in gt.vehicles}
            self.truth_at[gt.tick] = monotonic()

    def on_control(self, vid: str, c: Control) -> None:
        if c.vehicle != vid or vid not in self.ids:
            self.rejected.add("control", "wrong_sender", f"a Control of {c.vehicle!r} on the key of {vid!r}")
        elif c.tick < self.settled:  # settle k took the Controls of k - 1
            self.rejected.add("control", "late", f"Control {c.tick} of {vid} at settled tick {self.settled}")
        elif c.tick > max(self.world_tick, self.settled) + 2:
            self.rejected.add("control", "wrong_tick", f"Control {c.tick} of {vid} at world tick {self.world_tick}")
        else:
            self.controls.setdefault(c.tick, set()).add(c.vehicle)

    def on_tick(self, t: Tick) -> None:
        reason = tick_out_of_order(t, self.world_tick)
        if reason:
            self.rejected.add("tick", reason, f"Tick {t.tick} after {self.world_tick}")
            return
        self.world_tick = t.tick
        self.tick_at.setdefault(t.tick, monotonic())
        if t.done:
            self.done_tick = t.tick

    # ------------------------------------------------------------------ phases
    def present(self) -> set[str]:
        """The vehicles still there: a gone vehicle's Control and map are not waited for (docs/faults.md)."""
        return set(self.ids) & self.alive

    def settle_ready(self, k: int) -> bool:
        if k == 0:
            return set(self.ids) <= self.alive or self.done_tick is not None
        if self.present() <= self.controls.get(k - 1, set()) or self.done_tick is not None:
            return True
        # the world moved on without a vehicle: its Control may still be on the way here, so wait a little
        return k in self.tick_at and monotonic() - self.tick_at[k] >= self.wait_s

    def settle(self, k: int) -> None:
        """Fix the link state for tick k from the requests due and the rx matching status; report per source."""
        matched = {link for link, pub in self.rx_pubs.items() if pub.matching_status.matching}
        wanted = self.link_requests.due(k)
        for src, dst in sorted(matched - wanted - self.unrequested):  # a listener nobody asked for: nothing for it
            self.rejected.add("subscription", "unrequested", f"a subscriber on v2v/rx/{dst}/{src}, which {dst} has "
                                                             f"not asked for (no signed link request)")
        self.unrequested = matched - wanted
        now_open = {link for link in matched & wanted if link[0] in self.alive}
        if self.rec is not None and now_open != self.open:
            set_time(self.rec, k, k * self.scenario.sim.dt)
            for src, dst in sorted(now_open ^ self.open):
                log_event(self.rec, SERVICE, f"tick {k}: link {src} → {dst} {'opens' if (src, dst) in now_open else 'closes'}")
        for link in sorted(self.open - now_open):
            self.links[link].close()
        self.open = now_open
        need = {s for s, _ in now_open}
        for src in sorted(set(self.tx_subs) - need):
            self.tx_subs.pop(src).undeclare()
        for src in sorted(need - set(self.tx_subs)):
            self.tx_subs[src] = self.session.declare_subscriber(
                self.keys.v2v_tx(src), self.inbox.handler("map", lambda s, src=src: (src, payload(s))))
        # a source sends its map on [v2v] map_period_s ticks only (the rate the ego reads it, docs/services.md)
        self.expect = need if k % self.scenario.map_every == 0 else set()
        for src in self.sources:  # after the declarations: a source that gets this has seen them
            up = self.uplink[src]
            self.uplink_pub.put(encode(UplinkStats(src, k, up[0], up[1], up[2])))
            up[1] = 0
        self.controls.pop(k - 1, None)
        for t in [t for t in self.tick_at if t < k]:
            del self.tick_at[t]
        self.settled = k

    def deliver_ready(self, k: int) -> bool:
        if k not in self.truth:
            return False
        if all((s, k) in self.maps or s not in self.alive for s in self.expect):
            return True
        return monotonic() - self.truth_at[k] >= self.wait_s

    def deliver(self, k: int) -> None:
        pos = self.truth[k]
        missing = [s for s in sorted(self.expect) if (s, k) not in self.maps and s in self.alive]
        if missing:
            log(SERVICE, f"tick {k}: no map from {', '.join(missing)} in time")
        for src, dst in sorted(self.open):
            link = self.links[(src, dst)]
            data = self.maps.get((src, k))
            if data is not None and src in pos and dst in pos:
                (xs, ys), (xd, yd) = pos[src], pos[dst]
                link.offer(k, data, math.hypot(xs - xd, ys - yd))
            pub = self.rx_pubs[(src, dst)]
            for item in link.deliver(k):
                pub.put(item)
            self.stats_pub.put(encode(LinkStats(src, dst, k, link.bytes_total, link.bytes_tick, link.messages,
                                                link.dropped)))
        if self.rec is not None:
            log_link_bytes(self.rec, k, k * self.scenario.sim.dt,
                           {link: self.links[link].bytes_tick if link in self.open else 0 for link in self.links})
        for key in [key for key in self.maps if key[1] <= k]:
            del self.maps[key]
        for t in [t for t in self.truth if t <= k]:
            del self.truth[t], self.truth_at[t]
        self.delivered = k

    def progress(self) -> bool:
        """Run every phase that is ready; True when the run is over."""
        while True:
            if self.settled > self.delivered:
                k = self.settled
                if self.done_tick is not None and k >= self.done_tick:
                    return True
                if self.deliver_ready(k):
                    self.deliver(k)
                    continue
            elif self.settle_ready(self.settled + 1):
                self.settle(self.settled + 1)
                continue
            return False

    def next_timeout(self) -> float | None:
        k = self.settled
        if self.settled > self.delivered:
            since = self.truth_at.get(k)
        else:
            since = self.tick_at.get(k + 1)
        return None if since is None else max(0.0, since + self.wait_s - monotonic()) + 1e-3

    def run(self) -> int:
        world_seen, report_at = False, monotonic() + WAIT_REPORT_S
        while not self.stopping.is_set():
            timeout = self.next_timeout()
            if self.settled < 0:  # before tick 0: say which vehicles it waits for
                timeout = max(0.0, report_at - monotonic())
            ev = self.inbox.get(timeout)
            if ev is not None:
                self.handle(ev)
            world_seen |= self.world_alive
            if world_seen and not self.world_alive:
                code = world_gone("cpod-v2v-bridge", "", self.settled >= 0, self.world_tick, self.inbox, self.handle,
                                  lambda: self.world_alive or self.done_tick is not None, self.stopping)
                if code is not None:
                    return code
            if self.progress():
                return 0
            if self.settled < 0 and monotonic() >= report_at:
                missing = {("ego" if v == self.scenario.ego.id else "iov", v) for v in set(self.ids) - self.alive}
                log(SERVICE, f"waiting for {missing_text(missing)} before tick 0")
                report_at = monotonic() + WAIT_REPORT_S
        return 0

    def linger(self, timeout_s: float = AFTER_RUN_S) -> None:
        """After the run, stay until the world's token goes (the world is the last to end), at most ``timeout_s``."""
        stay_while(lambda: self.world_alive, self.inbox, self.handle, self.stopping, timeout_s, self.args.after_world_s)

    def close(self) -> None:
        close_session(self.session, list(self.tx_subs.values()) + self.subs)


def build_parser():
    p = ServiceParser(prog="cpod-v2v-bridge", description="The V2V radio link: range, loss, delay and bandwidth "
                                                          "from the scenario; forwards on demand; meters bytes.")
    add_transport_args(p)
    add_clock_args(p)
    p.add_argument("--out", type=Path, default=None, help="run folder for the recording and v2v_bridge.json [CPOD_OUT]")
    signing.add_key_dir_arg(p)
    add_after_world_arg(p)
    add_recording_args(p)
    return p


def main(argv=None) -> int:
    # config
    args = parse_or_exit(build_parser(), argv)
    try:
        scenario = load_scenario(args.scenario)
    except scenarios.ScenarioError as e:
        print(f"cpod-v2v-bridge: error: --scenario: {e}", file=sys.stderr)
        return 2
    out = writable_out_dir(args, "cpod-v2v-bridge")
    keyring = signing.service_keyring("cpod-v2v-bridge", args, scenario, BRIDGE_ID)
    record, connect = recording_options(args)
    rec = open_recording(SERVICE, args.run_id, out, record=record, connect=connect)
    # session, the run's manifest, wiring
    startup = Startup("cpod-v2v-bridge", args.startup_timeout_s)
    session = open_session(args, "cpod-v2v-bridge", startup)
    agree_with_world(session, manifest_of(SERVICE, BRIDGE_ID, args, scenario), startup, "cpod-v2v-bridge",
                     args.connect)
    bridge = Bridge(args, session, scenario, rec, keyring=keyring)
    # loop, shutdown
    try:
        code = bridge.run()
        if bridge.done_tick is not None and out is not None:  # what it rejected, for the world's results.json
            out.mkdir(parents=True, exist_ok=True)
            tmp = out / (BRIDGE_REPORT + ".tmp")
            tmp.write_text(json.dumps({"rejected": bridge.rejected.as_dict()}))
            tmp.replace(out / BRIDGE_REPORT)
        if bridge.done_tick is not None:
            bridge.linger()
        return code
    finally:
        bridge.close()
        close_recording(rec)
