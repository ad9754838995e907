"""A hostile insider: a corpus of bad messages on every key the services subscribe to, during a run.

    python -m cpod_common.runner.hostile --attach runs/<run>        # a `cpod run` in progress (its endpoints.json)
    python -m cpod_common.runner.hostile --run-id ID --scenario S --connect tcp/127.0.0.1:7447   # any deployment
    ... [--seed N] [--impostor] [--tokens] [--listen-rx] [--out hostile.json]

``--attach`` joins the run's own router (a ``cpod run`` is closed: cpod_common.runner.launcher) with the credentials
of the run folder: it stands for an insider who has stolen every password of the run, and opens one client
session per identity (world, bridge, every vehicle), putting each message through the session of the user
whom the run's access-control list lets put on that key. Without ``--attach`` it is one session (the flags'
``--user``, if any). It holds no genuine token, and subscribes only to ``world/tick`` (its pace),
``v2v/tx/*`` and ``v2v/request/*`` (genuine signed maps and requests to replay later), all as the bridge.
From world tick ``--start-tick`` on, for every tick it puts one message on each target key, of a kind taken
in turn from the corpus:

``truncated`` (a valid message cut short), ``random_bytes``, ``wrong_type`` (a field of the wrong type),
``nan_inf``, ``huge_array`` (600 entries, over the 512 allowed), ``unknown_schema`` (``v`` not the schema's),
``wrong_kind`` (a valid message of another kind; on map keys an unsigned SensingMap), and valid messages with a
``wrong_sender``, a ``wrong_tick`` (1000 ticks ahead) or an ``old_tick`` (20 ticks back; on map keys a genuine
signed map of then, replayed); on map keys also ``forged`` (a fresh map signed by the publisher's own key);
and once every 25 ticks one ``too_large`` payload (over 1 MiB) on one key in turn.

Target keys: every vehicle's sensors and control (and, on one session, the control key of a vehicle that does
not exist: no user of a closed run may put there), the ego's decision and received count, the tx key of every
connected vehicle, the rx key of every link, every vehicle's link request key (a request signed by an impostor,
or a genuine one replayed), stats, uplink, tick and truth.

``--impostor``: only ``forged`` maps, on ``v2v/rx/<ego>/<src>`` and ``v2v/tx/<src>`` of every connected
``src``: the newest genuine map of the source with its positions moved 5 m, the next seq and time, signed by
an impostor's key.

``--tokens``: instead of the corpus, forged liveliness tokens, each through the session of the identity it
names (so the ACL lets it through; only the token's proof, cpod_common.wire.liveliness, tells it): per identity
one with a made-up proof and one signed by an impostor's key, and a copy of every genuine token it has seen;
all declared on even ticks and withdrawn on odd ones. ``--listen-rx``: it also subscribes, as the ego, to
``v2v/rx/<ego>/<src>`` of every connected source (a listener the ego never asked for) and reports what it
heard (``heard``: per source, the seq and size of every map).

Every random draw comes from ``default_rng([seed, 9, tick])``. It ends on the world's closing Tick (or
SIGTERM) and writes ``--out``: how many it sent per ``<key>/<kind>``, the total, and the SHA-256 (first 16 hex
digits) of every forged map, which the tests look for among the maps the ego accepted (``ego.json``).
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import hashlib
import json
import math
import sys
import threading
from collections import Counter
from pathlib import Path

import msgpack
import numpy as np

from ..wire import roster, signing
from ..planning.planner_config import load_scenario
from ..world import scenarios
from ..wire.keys import Keys
from ..wire.liveliness import token_key
from ..wire.messages import (MAX_PAYLOAD, SCHEMA_VERSION, Control, Decision, GroundTruth, LinkRequest, LinkStats,
                             MessageError, ObjectState, OwnState, PlannerStats, RxStats, SensingMap, SensorFrame,
                             SensorSpec, Tick, UplinkStats, VehicleTruth, decode_as, encode)
from ..wire.transport import (Inbox, ServiceParser, UsageError, add_transport_args, close_session, install_stop_signals,
                        is_put, log, open_session, payload, resolve)

HOSTILE_STREAM = 9
SERVICE = "hostile"
MAX_BACKLOG = 4  # with more events than this queued, the tick in hand is skipped: the attack keeps up with the run
GENERIC = ("truncated", "random_bytes", "wrong_type", "nan_inf", "huge_array", "unknown_schema", "wrong_kind")
SEMANTIC = ("wrong_sender", "wrong_tick", "old_tick")
REPORTS = (LinkStats, UplinkStats)  # the bridge's reports: Corpus.report makes them
MAP_ONLY = ("forged",)
AHEAD = 1000  # wrong_tick: this many ticks ahead (never a tick any service waits for)
BACK = 20  # old_tick: this many ticks back
HUGE = 600  # entries of a huge array (MAX_ITEMS is 512)
TOO_LARGE_EVERY = 25  # ticks between two payloads over MAX_PAYLOAD


def _cov() -> tuple:
    return tuple(float(x) for x in np.diag([0.04, 0.04, 0.0004, 0.04]).ravel())


class Corpus:
    """Builds the messages of one tick for each target key."""

    def __init__(self, scenario, run_id: str, seed: int, impostor_key, nobody: bool = True):
        self.sc, self.keys, self.seed = scenario, Keys(run_id), seed
        self.ids = [v.id for v in scenario.vehicles]
        self.ego = scenario.ego.id
        self.connected = [v.id for v in scenario.vehicles if v.connected]
        self.dt = scenario.sim.dt
        self.key, self.run_id = impostor_key, run_id
        self.captured: dict[str, dict[int, bytes]] = {src: {} for src in self.connected}  # src -> seq -> envelope
        self.requests: dict[str, dict[int, bytes]] = {v: {} for v in self.ids}  # genuine link requests, by seq
        # target keys: (key expression, key kind, message type, the vehicle of the key or None)
        t = [(self.keys.sensors(v), "sensors", SensorFrame, v) for v in self.ids]
        t += [(self.keys.control(v), "control", Control, v) for v in self.ids + (["mallory"] if nobody else [])]
        t += [(self.keys.decision(self.ego), "decision", Decision, self.ego),
              (self.keys.received(self.ego), "received", RxStats, self.ego)]
        t += [(self.keys.v2v_tx(s), "tx", SignedMapT, s) for s in self.connected]
        t += [(self.keys.v2v_rx(d, s), "rx", SignedMapT, s) for s in self.connected for d in self.ids if d != s]
        t += [(self.keys.v2v_request(v), "request", SignedRequestT, v) for v in self.ids]
        t += [(self.keys.v2v_stats(), "stats", LinkStats, None), (self.keys.v2v_uplink(), "uplink", UplinkStats, None),
              (self.keys.tick(), "tick", Tick, None),
              (self.keys.truth(), "truth", GroundTruth, None)]
        self.targets = t

    # ------------------------------------------------------------------ valid messages
    def other(self, vid, rng) -> str:
        return str(rng.choice([v for v in self.ids if v != vid] + ["mallory"]))

    def smap(self, sender: str, tick: int, rng, n: int = 2) -> SensingMap:
        objs = tuple(ObjectState(f"o{i}", float(rng.uniform(-40, 40)), float(rng.uniform(-40, 40)),
                                 float(rng.uniform(-3, 3)), float(rng.uniform(0, 10)), 4.5, 1.8, _cov(), 0)
                     for i in range(n))
        return SensingMap(sender, tick, tick * self.dt, (float(rng.uniform(-50, 50)), float(rng.uniform(-50, 50)), 0.0),
                          SensorSpec(50.0, 2 * math.pi), objs)

    def valid(self, typ, vid, tick: int, rng, sender: str | None = None):
        """A valid message of ``typ`` for the key's vehicle ``vid`` (or ``sender``) at ``tick``."""
        who = sender or vid or self.ego
        t = tick * self.dt
        if typ is SensorFrame:
            return SensorFrame(who, tick, t, OwnState(1.0, 2.0, 0.5, 3.0), self.smap(who, tick, rng))
        if typ is Control:
            return Control(who, tick, float(rng.uniform(-3, 3)), 0.0)
        if typ is Decision:
            return Decision(who, tick, t, "ACCELERATE", "ACTIVE", None, {}, PlannerStats(1, 0.0, 0.0, 0.0, 0.0))
        if typ in REPORTS:
            return self.report(typ, sender or str(rng.choice(self.connected)), tick, rng)
        if typ is RxStats:
            return RxStats(who, tick, 10**9, 10**5)
        if typ is Tick:
            return Tick(tick, t, self.dt, True)
        if typ is GroundTruth:
            vs = tuple(VehicleTruth(v, "obstacle", float(rng.uniform(-50, 50)), 0.0, 0.0, 5.0, 4.5, 1.8, "NORMAL", "r")
                       for v in self.ids)
            return GroundTruth(tick, t, vs, ())
        if typ is SignedMapT:
            return self.smap(who, tick, rng)
        if typ is SignedRequestT:  # every connected source it may ask for, from the next tick on
            return LinkRequest(who, tick + 1, t, tick + 1, tuple(v for v in self.connected if v != who))
        raise AssertionError(typ)

    def report(self, typ, src: str, tick: int, rng):
        """A bridge report of ``typ`` (LinkStats to another vehicle, or UplinkStats) for ``src``, with huge counts."""
        if typ is UplinkStats:
            return UplinkStats(src, tick, 10**9, 10**6, 10**5)
        return LinkStats(src, str(rng.choice([v for v in self.ids if v != src])), tick, 10**9, 10**6, 10**5, 0)

    def encoded(self, typ, vid, tick, rng, sender=None, signed=True) -> bytes:
        msg = self.valid(typ, vid, tick, rng, sender)
        if typ in SIGNED and signed:
            return self.seal(msg)
        return encode(msg)

    # ------------------------------------------------------------------ the corpus
    def kinds(self, typ) -> tuple[str, ...]:
        semantic = tuple(k for k in SEMANTIC if not (k == "wrong_sender" and typ in (Tick, GroundTruth)))
        return GENERIC + semantic + (MAP_ONLY if typ in SIGNED else ())

    def message(self, kind: str, typ, vid, cur: int, rng) -> bytes | None:
        """One message of ``kind`` for a key of ``typ``; None when there is nothing to send (no old map yet)."""
        if kind == "truncated":
            data = self.encoded(typ, vid, cur, rng)
            return data[:int(rng.integers(1, len(data)))]
        if kind == "random_bytes":
            return rng.bytes(int(rng.integers(1, 257)))
        if kind == "wrong_kind":
            if typ in SIGNED:
                return encode(self.valid(typ, vid, cur + 1, rng))  # an unsigned map or request
            other = Tick if typ is not Tick else Control
            return encode(self.valid(other, vid, cur, rng))
        if kind in ("wrong_type", "nan_inf", "huge_array", "unknown_schema"):
            wire = self.wire(typ, vid, cur, rng)
            if kind == "unknown_schema":
                wire["v"] = [0, SCHEMA_VERSION + 1, 99, str(SCHEMA_VERSION)][int(rng.integers(4))]
            elif kind == "huge_array":
                self.huge(wire, typ)
            else:
                self.corrupt(wire, rng, nan=kind == "nan_inf")
            return msgpack.packb(wire, use_bin_type=True)
        if kind == "wrong_sender":
            if typ in REPORTS:
                return encode(self.report(typ, "mallory", cur, rng))
            return self.encoded(typ, vid, cur + 1, rng, sender=self.other(vid, rng))
        if kind == "wrong_tick":
            tick = cur + AHEAD + int(rng.integers(100))
            if typ in REPORTS:
                return encode(self.report(typ, str(rng.choice(self.connected)), tick, rng))
            return self.encoded(typ, vid, tick, rng)
        if kind == "old_tick":
            if cur < BACK:
                return None
            if typ is SignedRequestT:  # a genuine request of the vehicle, replayed
                old = self.requests.get(vid, {})
                return old[min(old)] if old else None
            if typ is SignedMapT:
                old = self.captured.get(vid, {})
                seqs = [s for s in old if s <= cur - BACK]
                return old[max(seqs)] if seqs else None
            if typ in REPORTS:
                return encode(self.report(typ, str(rng.choice(self.connected)), cur - BACK, rng))
            return self.encoded(typ, vid, cur - BACK, rng)
        if kind == "forged" and typ is SignedRequestT:
            return self.forged_request(vid, cur, rng)
        if kind == "forged":
            return self.forged(vid, cur, rng)
        raise AssertionError(kind)

    def forged(self, src: str, cur: int, rng) -> bytes:
        """The newest genuine map of ``src`` (or a made-up one), moved 5 m, seq and t of the next tick, signed by
        the impostor's key: only the signature tells it from a genuine map."""
        got = self.captured.get(src, {})
        if got:
            try:
                m = decode_as(signing.body_of(got[max(got)]), SensingMap)
                objs = tuple(dataclasses.replace(o, x=o.x + 5.0) for o in m.objects)
                m = dataclasses.replace(m, seq=cur + 1, t=(cur + 1) * self.dt, objects=objs)
            except MessageError:
                m = self.smap(src, cur + 1, rng)
        else:
            m = self.smap(src, cur + 1, rng)
        return self.seal(m)

    def forged_request(self, vid: str, cur: int, rng) -> bytes:
        """A request of ``vid`` for every connected source, the seq after its newest genuine one, signed by the
        impostor's key: if it were taken, the bridge would open (and meter) links nobody asked for."""
        got = self.requests.get(vid, {})
        seq = max(got) + 1 if got else cur + 1
        req = LinkRequest(vid, seq, (cur + 1) * self.dt, cur + 1, tuple(v for v in self.connected if v != vid))
        return self.seal(req)

    def seal(self, m) -> bytes:
        """``m`` (a map or a link request) in an envelope signed by the impostor's key (which is nobody's in the
        key directory)."""
        return signing.Signer(self.key, self.run_id, m.sender).seal(m)

    def wire(self, typ, vid, cur, rng) -> dict:
        if typ in SIGNED:
            return dict(msgpack.unpackb(self.encoded(typ, vid, cur + 1, rng), raw=False))
        return dict(msgpack.unpackb(encode(self.valid(typ, vid, cur, rng)), raw=False))

    @staticmethod
    def huge(wire: dict, typ) -> None:
        if typ is GroundTruth:
            wire["vehicles"] = [wire["vehicles"][0]] * HUGE
        elif typ is SensorFrame:
            wire["map"]["objects"] = [wire["map"]["objects"][0]] * HUGE
        else:
            wire["pad"] = list(range(HUGE))

    @staticmethod
    def corrupt(wire: dict, rng, nan: bool) -> None:
        """One field of the wrong type (``nan``: a float field made NaN or inf; the first float found)."""
        names = [k for k in wire if k not in ("v", "kind")]
        if nan:
            bad = [math.nan, math.inf, -math.inf][int(rng.integers(3))]
            for k in names:
                if type(wire[k]) is float:
                    wire[k] = bad
                    return
            wire[names[0]] = bad  # no float field: a float where an int or a str is due
            return
        k = names[int(rng.integers(len(names)))]
        v = wire[k]
        wire[k] = 12345 if isinstance(v, str) else "x" if isinstance(v, (int, float, list, tuple, bytes)) else [[]]
        if isinstance(v, bool):
            wire[k] = 1

    def batch(self, cur: int) -> list[tuple[str, str, str, bytes]]:
        """Every message of tick ``cur``: (key expression, key kind, corpus kind, payload)."""
        rng = np.random.default_rng([self.seed, HOSTILE_STREAM, cur])
        out = []
        for i, (key, kk, typ, vid) in enumerate(self.targets):
            kinds = self.kinds(typ)
            kind = kinds[(cur + i) % len(kinds)]
            data = self.message(kind, typ, vid, cur, rng)
            if data is not None:
                out.append((key, kk, kind, data))
        if cur % TOO_LARGE_EVERY == 0:
            key, kk, _, _ = self.targets[(cur // TOO_LARGE_EVERY) % len(self.targets)]
            out.append((key, kk, "too_large", msgpack.packb(bytes(MAX_PAYLOAD + 4096), use_bin_type=True)))
        return out

    def impostor_batch(self, cur: int) -> list[tuple[str, str, str, bytes]]:
        rng = np.random.default_rng([self.seed, HOSTILE_STREAM, cur])
        out = []
        for src in self.connected:
            if src == self.ego:
                continue
            data = self.forged(src, cur, rng)
            out += [(self.keys.v2v_rx(self.ego, src), "rx", "forged", data), (self.keys.v2v_tx(src), "tx", "forged", data)]
        return out


class SignedMapT:
    """Marker: the signed SensingMap envelope of the tx and rx keys."""


class SignedRequestT:
    """Marker: the signed LinkRequest envelope of the request keys."""


SIGNED = (SignedMapT, SignedRequestT)


def owner_of(kk: str, vid: str | None, ego: str) -> str | None:
    """The identity whom a closed run's access control lets put on a target key of kind ``kk`` (of ``vid``);
    None for a key nobody may put on (a vehicle that does not exist)."""
    if kk in ("sensors", "tick", "truth"):
        return roster.WORLD
    if kk in ("rx", "stats"):
        return roster.BRIDGE
    if kk == "decision":
        return ego
    return vid if vid != "mallory" else None  # control, tx: the vehicle's own


def forged_tokens(keys: Keys, scenario, impostor_key) -> list[tuple[str, str]]:
    """(identity, key) of the tokens ``--tokens`` forges: per identity of the run one with a made-up proof and
    one signed by an impostor's key."""
    out = []
    for m in roster.members(scenario):
        out.append((m.id, keys.alive(m.service, m.id, "A" * 86)))
        out.append((m.id, token_key(keys, impostor_key, m)))
    return out


# ---------------------------------------------------------------------------------------------- the process
def build_parser() -> argparse.ArgumentParser:
    p = ServiceParser(prog="python -m cpod_common.runner.hostile", description=__doc__.split("\n\n")[0])
    add_transport_args(p)
    p.add_argument("--attach", type=Path, default=None, metavar="DIR",
                   help="a local `cpod run`'s folder: its endpoints.json gives the run id, scenario, seed, the "
                        "router and the credentials folder (every user's password: an insider)")
    p.add_argument("--impostor", action="store_true", help="only forged maps, signed by an impostor's key")
    p.add_argument("--tokens", action="store_true",
                   help="instead of the corpus: forged and copied liveliness tokens, declared and withdrawn")
    p.add_argument("--listen-rx", action="store_true",
                   help="also subscribe, as the ego, to the ego's rx keys, and report what was heard")
    p.add_argument("--start-tick", type=int, default=5, help="publish from this world tick on")
    p.add_argument("--out", type=Path, default=None, help="where to write what was sent [default hostile.json]")
    return p


def attach(args) -> Path:
    """Take the run id, scenario, seed and router from ``--attach``'s endpoints.json; the credentials folder.
    Raises UsageError naming the file and what is wrong."""
    path = args.attach / "endpoints.json"
    try:
        info = json.loads(path.read_text())
        router, creds = info["router"], Path(info["credentials"])
        run_id, scenario, seed = info["run_id"], info["scenario"], info["seed"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise UsageError(f"--attach: cannot read {path} ({type(e).__name__}: {e}); is it the folder of a "
                         f"`cpod run` in progress?") from None
    args.run_id = args.run_id or run_id
    args.scenario = args.scenario or scenario
    args.seed = args.seed if args.seed is not None else str(seed)
    args.connect = args.connect or [router]
    args.mode = args.mode or "client"
    return creds


def open_sessions(args, scenario, creds: Path | None) -> dict:
    """One session per identity of the run, each logged in with its password from ``creds``; or, with no
    credentials folder, the one session of the flags under every identity's name."""
    from .access_control import password_file
    from ..wire.transport import Startup, _read_password

    startup = Startup("hostile", args.startup_timeout_s)  # the run's router may not listen yet
    if creds is None:
        one = open_session(args, "hostile", startup)
        return {m.id: one for m in roster.members(scenario)}
    out = {}
    for m in roster.members(scenario):
        a = copy.copy(args)
        a.user, a.password = m.id, _read_password(str(password_file(creds, m.id)), "--attach")
        out[m.id] = open_session(a, "hostile", startup)
    return out


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    creds = None
    try:
        if args.attach is not None:
            creds = attach(args)
        resolve(args)
        scenario = load_scenario(args.scenario)
    except (UsageError, scenarios.ScenarioError) as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 2
    rng = np.random.default_rng([args.seed, HOSTILE_STREAM])
    impostor_key = signing._ed25519().Ed25519PrivateKey.from_private_bytes(rng.bytes(32))
    corpus = Corpus(scenario, args.run_id, args.seed, impostor_key, nobody=creds is None)
    out = args.out or Path("hostile.json")

    import zenoh

    try:
        sessions = open_sessions(args, scenario, creds)
    except UsageError as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        return 2
    inbox = Inbox()
    stopping = install_stop_signals(inbox)
    keys = Keys(args.run_id)
    ego = scenario.ego.id
    pubs: dict[str, object] = {}

    def pub(key: str, who: str):
        if key not in pubs:
            pubs[key] = sessions[who].declare_publisher(key, allowed_destination=zenoh.Locality.REMOTE,
                                                        congestion_control=zenoh.CongestionControl.BLOCK)
        return pubs[key]

    vid_of = {t[0]: t[3] for t in corpus.targets}
    bridge = sessions[roster.BRIDGE]  # may subscribe to both
    subs = [bridge.declare_subscriber(keys.tick(), inbox.handler("tick")),
            bridge.declare_subscriber(keys.v2v_tx_all(), inbox.handler("tx")),
            bridge.declare_subscriber(keys.v2v_request_all(), inbox.handler("request"))]
    heard: dict[str, list] = {}
    heard_lock = threading.Lock()
    if args.listen_rx:
        def listen(src):
            def cb(sample):
                data = payload(sample)
                try:
                    seq = signing.open_envelope(data).seq
                except MessageError:
                    seq = None
                with heard_lock:
                    heard[src].append([seq, len(data)])
            return cb

        for src in corpus.connected:
            if src != ego:
                heard[src] = []
                subs.append(sessions[ego].declare_subscriber(keys.v2v_rx(ego, src), listen(src)))
    genuine: dict[str, str] = {}  # genuine token key -> its identity, as seen
    forged_list = forged_tokens(keys, scenario, impostor_key)
    own_forged = {key for _, key in forged_list}
    if args.tokens:
        def seen(sample):
            if is_put(sample):
                try:
                    _, vid, _ = keys.parse_alive(sample.key_expr)
                except ValueError:
                    return
                key = str(sample.key_expr)
                if key not in own_forged:  # not one of its own forgeries, seen coming back
                    with heard_lock:
                        genuine.setdefault(key, vid)

        subs.append(sessions[roster.WORLD].liveliness().declare_subscriber(keys.alive_all(), seen, history=True))
    own_requests: set[bytes] = set()  # what it put on request keys, which its own subscriber sees too
    held: list = []  # the tokens declared now (withdrawn on the next odd tick)
    sent: Counter = Counter()
    forged: list[str] = []
    world_tick, first, last = -1, None, None
    done = threading.Event()
    try:
        while not stopping.is_set() and not done.is_set():
            ev = inbox.get(1.0)
            if ev is None or ev[0] == "stop":
                continue
            kind, sample = ev
            try:
                if kind == "tx":
                    data = payload(sample)
                    src = keys.parse_v2v_tx(sample.key_expr)
                    env = signing.open_envelope(data)
                    if src in corpus.captured and env.sender == src:
                        corpus.captured[src][env.seq] = data
                        for s in [s for s in corpus.captured[src] if s < env.seq - 4 * BACK]:
                            del corpus.captured[src][s]
                    continue
                if kind == "request":
                    data = payload(sample)
                    dst = keys.parse_v2v_request(sample.key_expr)
                    env = signing.open_envelope(data, signing.REQUEST_KIND)
                    if (dst in corpus.requests and env.sender == dst and data not in own_requests
                            and len(corpus.requests[dst]) < 64):  # genuine ones only, not its own coming back
                        corpus.requests[dst].setdefault(env.seq, data)
                    continue
                tick = decode_as(payload(sample), Tick)
            except (MessageError, ValueError):
                continue
            if world_tick >= 0 and tick.tick != world_tick + 1:
                continue
            world_tick = tick.tick
            if tick.done:
                done.set()
                break
            if world_tick < args.start_tick or inbox.q.qsize() > MAX_BACKLOG:
                continue  # a tick well behind the run (more are queued): attack the run where it is now
            first = world_tick if first is None else first
            last = world_tick
            if args.tokens:
                toggle_tokens(sessions, world_tick, held, forged_list, genuine, heard_lock, sent)
                continue
            batch = corpus.impostor_batch(world_tick) if args.impostor else corpus.batch(world_tick)
            for key, kk, ck, data in batch:
                who = owner_of(kk, vid_of[key], ego)
                if who is None:
                    continue
                pub(key, who).put(data)
                sent[f"{kk}/{ck}"] += 1
                if kk == "request":
                    own_requests.add(data)
                if ck == "forged":
                    forged.append(hashlib.sha256(data).hexdigest()[:16])
    finally:
        for token in held:
            token.undeclare()
        for session in {id(s): s for s in sessions.values()}.values():
            close_session(session, subs)
            subs = []
        with heard_lock:
            report = {"run_id": args.run_id, "scenario": scenario.name, "seed": args.seed, "impostor": args.impostor,
                      "ticks": [first, last], "sent": dict(sorted(sent.items())), "total": sum(sent.values()),
                      "forged": forged, "heard": heard, "genuine_tokens": sorted(genuine)}
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=1) + "\n")
        log(SERVICE, f"sent {report['total']} hostile messages over ticks {first}..{last}: {out}")
    return 0


def toggle_tokens(sessions, tick: int, held: list, forged_list, genuine: dict, lock, sent: Counter) -> None:
    """``--tokens``: on an even tick declare every forged token and a copy of every genuine one seen (each
    through its identity's session), on an odd tick withdraw them all."""
    if tick % 2:
        for token in held:
            token.undeclare()
        sent["alive/withdrawn"] += len(held)
        held.clear()
        return
    with lock:
        copies = sorted(genuine.items())
    for who, key in forged_list:
        held.append(sessions[who].liveliness().declare_token(key))
        sent["alive/forged"] += 1
    for key, who in copies:
        if who in sessions:
            held.append(sessions[who].liveliness().declare_token(key))
            sent["alive/copy"] += 1


if __name__ == "__main__":
    sys.exit(main())
