"""Wire messages: round trips, strict validation and a hostile decoding corpus."""

from __future__ import annotations

import copy
import dataclasses
import math
import random
import time

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from cpod_common.wire import messages as m
from cpod_common.wire.messages import (
    ACC_ACTIONS, CPOD_ACTIONS, INTENTIONS, MAX_ITEMS, MAX_PAYLOAD, SCHEMA_VERSION,
    Control, Decision, GroundTruth, LinkRequest, LinkStats, MessageError, ObjectState, OwnState,
    PlannerStats, RunManifest, SensingMap, SensorFrame, SensorSpec, Tick, UplinkStats, RxStats, VehicleTruth,
    decode, decode_as, encode, tick_out_of_order, validate,
)

NAN, INF = math.nan, math.inf
EYE = tuple(float(i == j) for i in range(4) for j in range(4))


# --------------------------------------------------------------------------
# Hand-made valid samples (including boundary values)
# --------------------------------------------------------------------------

def obj(i: int = 0, **kw) -> ObjectState:
    base = dict(id=f"o{i}", x=1.5 * i, y=-2.0, heading=0.3, speed=5.0, length=4.5,
                width=1.8, cov=EYE, age_ms=100)
    base.update(kw)
    return ObjectState(**base)


def smap(n: int = 3, sender: str = "veh1", **kw) -> SensingMap:
    base = dict(sender=sender, seq=7, t=1.5, ref_pose=(10.0, -3.0, 1.2),
                sensor=SensorSpec(50.0, 2.0), objects=tuple(obj(i) for i in range(n)))
    base.update(kw)
    return SensingMap(**base)


def planner() -> PlannerStats:
    return PlannerStats(trials=120, time_s=0.08, value=-3.5, lower=-10.0, upper=2.0)


def decision(**kw) -> Decision:
    base = dict(vehicle="ego", tick=3, t=0.3, a_acc="DECELERATE", a_cpod="ACTIVE", iov="veh2",
                beliefs={"veh2": (0.1, 0.2, 0.3, 0.4), "veh3": (0.0, 0.0, 1.0, 0.0)},
                planner=planner())
    base.update(kw)
    return Decision(**base)


def vtruth(vid: str = "ego", **kw) -> VehicleTruth:
    base = dict(id=vid, role="ego", x=1.0, y=2.0, heading=0.0, speed=3.0, length=4.5,
                width=1.8, intention="NONE", route="south_north")
    base.update(kw)
    return VehicleTruth(**base)


SAMPLES = [
    obj(),
    obj(1, speed=-1.0, length=30.0, width=10.0, age_ms=60000, x=-1e4, y=1e4,
        cov=(1, 0.5, 0, 0, 0.5, 2, 0, 0, 0, 0, 3, 0.1, 0, 0, 0.1, 4)),
    SensorSpec(range_m=1000.0, fov_rad=2 * math.pi),
    smap(0),
    smap(5),
    OwnState(x=1.0, y=2.0, heading=-0.5, speed=100.0),
    SensorFrame(vehicle="veh1", tick=0, t=0.0, own=OwnState(0.0, 0.0, 0.0, 0.0), map=smap(2)),
    Control(vehicle="veh1", tick=2**63 - 1, acc=-20.0, steer=1.0),
    Tick(tick=10, t=1.0, dt=0.1, done=False),
    Tick(tick=11, t=1.1, dt=10.0, done=True),
    planner(),
    decision(),
    decision(iov=None, beliefs={}, a_acc="CONSTANT", a_cpod="DEACTIVE"),
    LinkStats(src="veh1", dst="ego", tick=4, bytes_total=1000, bytes_tick=200, messages=5,
              dropped=1),
    UplinkStats(src="iov", tick=5, bytes_total=3000, bytes_tick=600, messages=5),
    RxStats(vehicle="ego", tick=5, bytes_total=3000, messages=5),
    LinkRequest(sender="ego", seq=2, t=0.5, tick=6, sources=("iov",)),
    LinkRequest(sender="ego", seq=3, t=1.0, tick=11, sources=()),
    vtruth(),
    vtruth("veh2", role="crossing", intention="AGGRESSIVE"),
    GroundTruth(tick=1, t=0.1, vehicles=(vtruth(), vtruth("veh2")), collisions=(("ego", "veh2"),)),
    GroundTruth(tick=2, t=0.2, vehicles=(), collisions=()),
    RunManifest(service="iov", vehicle="hidden", run_id="r1", scenario="t_junction", scenario_sha256="ab" * 32,
                seed=3, clock="realtime", dt_s=0.1, versions={"cpod": "0.1.0", "messages": "1"}),
]


def test_every_message_type_has_a_sample():
    assert {type(s) for s in SAMPLES} == set(m.MESSAGE_TYPES)


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_round_trip(msg):
    data = encode(msg)
    assert isinstance(data, bytes)
    assert decode(data) == msg
    assert decode(data, expect=type(msg)) == msg
    assert decode_as(bytearray(data), type(msg)) == msg
    assert decode(memoryview(data)) == msg
    validate(msg)


def test_wire_format_is_self_describing():
    wire = msgpack.unpackb(encode(smap(1)), raw=False)
    assert list(wire)[:2] == ["v", "kind"]
    assert wire["v"] == SCHEMA_VERSION and wire["kind"] == "SensingMap"
    assert wire["sensor"] == {"range_m": 50.0, "fov_rad": 2.0}
    assert set(wire["objects"][0]) == {"id", "x", "y", "heading", "speed", "length", "width",
                                       "cov", "age_ms"}


def test_action_constants():
    assert ACC_ACTIONS == ("ACCELERATE", "DECELERATE", "CONSTANT")
    assert CPOD_ACTIONS == ("ACTIVE", "DEACTIVE")
    assert INTENTIONS == ("STOPPING", "HESITATING", "NORMAL", "AGGRESSIVE")


# --------------------------------------------------------------------------
# Hypothesis: generated valid instances round-trip
# --------------------------------------------------------------------------

def fl(lo, hi, **kw):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False, **kw)


ids = st.from_regex(r"[A-Za-z0-9_.-]{1,64}", fullmatch=True)
roles = st.from_regex(r"[A-Za-z0-9_.-]{1,32}", fullmatch=True)
u63 = st.integers(0, 2**63 - 1)
times = fl(0, 1e9)
heading = fl(-1e3, 1e3)
speed = fl(-1, 100)
wxy = fl(-1e5, 1e5)
any_float = fl(-1e300, 1e300) | st.integers(-2**53, 2**53)   # ints are fine for floats


@st.composite
def covs(draw):
    diag = draw(st.lists(fl(0, 1e6), min_size=4, max_size=4))
    off = iter(draw(st.lists(fl(-1e6, 1e6), min_size=6, max_size=6)))
    c = [[0.0] * 4 for _ in range(4)]
    for i in range(4):
        c[i][i] = diag[i]
        for j in range(i + 1, 4):
            c[i][j] = c[j][i] = next(off)
    return tuple(v for row in c for v in row)


@st.composite
def beliefs(draw):
    raw = draw(st.lists(fl(0.001, 1.0), min_size=4, max_size=4))
    s = sum(raw)
    return tuple(x / s for x in raw)


object_states = st.builds(
    ObjectState, id=ids, x=fl(-1e4, 1e4), y=fl(-1e4, 1e4), heading=heading, speed=speed,
    length=fl(0, 30, exclude_min=True), width=fl(0, 10, exclude_min=True), cov=covs(),
    age_ms=st.integers(0, 60000))
sensor_specs = st.builds(SensorSpec, range_m=fl(0, 1000, exclude_min=True),
                         fov_rad=fl(0, 2 * math.pi, exclude_min=True))
sensing_maps = st.builds(
    SensingMap, sender=ids, seq=u63, t=times, ref_pose=st.tuples(wxy, wxy, heading),
    sensor=sensor_specs,
    objects=st.lists(object_states, max_size=8, unique_by=lambda o: o.id).map(tuple))
own_states = st.builds(OwnState, x=wxy, y=wxy, heading=heading, speed=speed)
sensor_frames = st.builds(
    lambda mp, tick, t, own: SensorFrame(vehicle=mp.sender, tick=tick, t=t, own=own, map=mp),
    sensing_maps, u63, times, own_states)
controls = st.builds(Control, vehicle=ids, tick=u63, acc=fl(-20, 20), steer=fl(-1, 1))
ticks = st.builds(Tick, tick=u63, t=times, dt=fl(0, 10, exclude_min=True), done=st.booleans())
planner_stats = st.builds(PlannerStats, trials=u63, time_s=times, value=any_float,
                          lower=any_float, upper=any_float)
decisions = st.builds(
    Decision, vehicle=ids, tick=u63, t=times, a_acc=st.sampled_from(ACC_ACTIONS),
    a_cpod=st.sampled_from(CPOD_ACTIONS), iov=st.none() | ids,
    beliefs=st.dictionaries(ids, beliefs(), max_size=6), planner=planner_stats)
link_stats = st.builds(LinkStats, src=ids, dst=ids, tick=u63, bytes_total=u63,
                       bytes_tick=u63, messages=u63, dropped=u63)
uplink_stats = st.builds(UplinkStats, src=ids, tick=u63, bytes_total=u63, bytes_tick=u63, messages=u63)
rx_stats = st.builds(RxStats, vehicle=ids, tick=u63, bytes_total=u63, messages=u63)
vehicle_truths = st.builds(
    VehicleTruth, id=ids, role=roles, x=wxy, y=wxy, heading=heading, speed=speed,
    length=fl(0, 30, exclude_min=True), width=fl(0, 10, exclude_min=True),
    intention=st.sampled_from(INTENTIONS + ("NONE",)), route=ids)
ground_truths = st.builds(
    GroundTruth, tick=u63, t=times,
    vehicles=st.lists(vehicle_truths, max_size=6, unique_by=lambda v: v.id).map(tuple),
    collisions=st.lists(st.tuples(ids, ids), max_size=4).map(tuple))

any_message = st.one_of(object_states, sensor_specs, sensing_maps, own_states, sensor_frames,
                        controls, ticks, planner_stats, decisions, link_stats, uplink_stats, rx_stats, vehicle_truths,
                        ground_truths)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(any_message)
def test_hypothesis_round_trip(msg):
    assert decode(encode(msg), expect=type(msg)) == msg


# --------------------------------------------------------------------------
# Field rules and boundaries (encode and decode agree)
# --------------------------------------------------------------------------

def rejects(msg, *fragments):
    """msg must fail both encode and (when hand-packed) decode, naming fragments."""
    with pytest.raises(MessageError) as ei:
        encode(msg)
    for f in fragments:
        assert f in str(ei.value), (f, str(ei.value))
    return str(ei.value)


@pytest.mark.parametrize("msg, path", [
    (obj(speed=-1.0001), "ObjectState.speed"),
    (obj(speed=100.5), "ObjectState.speed"),
    (obj(length=0.0), "ObjectState.length"),
    (obj(length=30.01), "ObjectState.length"),
    (obj(width=0), "ObjectState.width"),
    (obj(width=10.5), "ObjectState.width"),
    (obj(x=1e4 + 1), "ObjectState.x"),
    (obj(y=-1e4 - 1), "ObjectState.y"),
    (obj(age_ms=60001), "ObjectState.age_ms"),
    (obj(age_ms=-1), "ObjectState.age_ms"),
    (obj(age_ms=1.0), "ObjectState.age_ms"),
    (obj(cov=EYE[:15]), "ObjectState.cov"),
    (obj(cov=EYE + (0.0,)), "ObjectState.cov"),
    (obj(cov=(1, 0.5, 0, 0, 0.4, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1)), "ObjectState.cov"),
    (obj(cov=(1, 0, 0, 0, 0, -1e-9, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1)), "ObjectState.cov[5]"),
    (obj(id=""), "ObjectState.id"),
    (obj(id="a" * 65), "ObjectState.id"),
    (obj(id="a/b"), "ObjectState.id"),
    (obj(id="a*"), "ObjectState.id"),
    (obj(id="$x"), "ObjectState.id"),
    (obj(id="a#b"), "ObjectState.id"),
    (obj(id="a?b"), "ObjectState.id"),
    (obj(id="a b"), "ObjectState.id"),
    (obj(id="é"), "ObjectState.id"),
    (SensorSpec(0.0, 1.0), "SensorSpec.range_m"),
    (SensorSpec(1000.1, 1.0), "SensorSpec.range_m"),
    (SensorSpec(10.0, 2 * math.pi + 1e-9), "SensorSpec.fov_rad"),
    (smap(seq=2**63), "SensingMap.seq"),
    (smap(seq=-1), "SensingMap.seq"),
    (smap(t=-0.1), "SensingMap.t"),
    (smap(ref_pose=(0.0, 0.0)), "SensingMap.ref_pose"),
    (smap(ref_pose=(0.0, 0.0, 0.0, 0.0)), "SensingMap.ref_pose"),
    (smap(ref_pose=(0.0, 2e5, 0.0)), "SensingMap.ref_pose[1]"),
    (smap(objects=(obj(1), obj(2), obj(1))), "SensingMap.objects[2].id"),
    (smap(objects=tuple(obj(i) for i in range(MAX_ITEMS + 1))), "SensingMap.objects"),
    (smap(objects=(obj(), SensorSpec(1, 1))), "SensingMap.objects[1]"),
    (smap(sensor=OwnState(0, 0, 0, 0)), "SensingMap.sensor"),
    (SensorFrame("veh2", 0, 0.0, OwnState(0, 0, 0, 0), smap(1, sender="veh1")),
     "SensorFrame.map.sender"),
    (Control("v", 0, 20.01, 0.0), "Control.acc"),
    (Control("v", 0, 0.0, -1.01), "Control.steer"),
    (Control("v", True, 0.0, 0.0), "Control.tick"),
    (Control("v", 1, True, 0.0), "Control.acc"),
    (Tick(0, 0.0, 0.0, False), "Tick.dt"),
    (Tick(0, 0.0, 10.5, False), "Tick.dt"),
    (Tick(0, 0.0, 0.1, 1), "Tick.done"),
    (PlannerStats(-1, 0.0, 0.0, 0.0, 0.0), "PlannerStats.trials"),
    (PlannerStats(1, -0.1, 0.0, 0.0, 0.0), "PlannerStats.time_s"),
    (PlannerStats(1, 0.1, INF, 0.0, 0.0), "PlannerStats.value"),
    (decision(a_acc="BRAKE"), "Decision.a_acc"),
    (decision(a_cpod="active"), "Decision.a_cpod"),
    (decision(iov="a/b"), "Decision.iov"),
    (decision(beliefs={"v": (0.5, 0.5, 0.5, 0.5)}), "Decision.beliefs['v']"),
    (decision(beliefs={"v": (0.25, 0.25, 0.25, 0.2)}), "Decision.beliefs['v']"),
    (decision(beliefs={"v": (1.1, -0.1, 0.0, 0.0)}), "Decision.beliefs['v'][0]"),
    (decision(beliefs={"v": (0.5, 0.5, 0.0)}), "Decision.beliefs['v']"),
    (decision(beliefs={"a/b": (1.0, 0.0, 0.0, 0.0)}), "Decision.beliefs: bad key"),
    (decision(beliefs={1: (1.0, 0.0, 0.0, 0.0)}), "Decision.beliefs: bad key"),
    (decision(beliefs={f"v{i}": (1.0, 0, 0, 0) for i in range(MAX_ITEMS + 1)}),
     "Decision.beliefs: too many"),
    (decision(planner=None), "Decision.planner"),
    (LinkStats("a", "b", 0, -1, 0, 0, 0), "LinkStats.bytes_total"),
    (LinkStats("a", "b", 0, 0, 0, 0, 2**64), "LinkStats.dropped"),
    (UplinkStats("a/b", 0, 0, 0, 0), "UplinkStats.src"),
    (UplinkStats("a", -1, 0, 0, 0), "UplinkStats.tick"),
    (RxStats("ego", 0, -1, 0), "RxStats.bytes_total"),
    (vtruth(role="r" * 33), "VehicleTruth.role"),
    (vtruth(intention="EVIL"), "VehicleTruth.intention"),
    (vtruth(route="north/south"), "VehicleTruth.route"),
    (GroundTruth(0, 0.0, (vtruth("a"), vtruth("a")), ()), "GroundTruth.vehicles[1].id"),
    (GroundTruth(0, 0.0, (), (("a",),)), "GroundTruth.collisions[0]"),
    (GroundTruth(0, 0.0, (), (("a", "*"),)), "GroundTruth.collisions[0][1]"),
])
def test_invalid_values_rejected_on_encode_and_decode(msg, path):
    where = path.split(":")[0]
    assert rejects(msg, path).startswith(where)
    # The same violation arriving from the wire is rejected at the same field.
    try:
        data = pack(raw_wire(msg))
    except (OverflowError, TypeError):
        return                          # not representable in msgpack at all
    text = bad(data)
    if "malformed" not in text:         # e.g. int map keys die inside msgpack
        assert text.startswith(where), (where, text)


def raw_wire(msg, top=True):
    """The wire tree of msg built WITHOUT validation (to smuggle bad values)."""
    if dataclasses.is_dataclass(msg):
        body = {f.name: raw_wire(getattr(msg, f.name), False) for f in dataclasses.fields(msg)}
        return {"v": SCHEMA_VERSION, "kind": type(msg).__name__, **body} if top else body
    if isinstance(msg, (tuple, list)):
        return [raw_wire(x, False) for x in msg]
    if isinstance(msg, dict):
        return {k: raw_wire(x, False) for k, x in msg.items()}
    return msg


def test_boundary_values_accepted():
    for msg in [obj(speed=-1.0), obj(speed=100), obj(length=30), obj(width=1e-9),
                obj(age_ms=0), obj(id="a" * 64), obj(id="A-z_0.9"),
                decision(beliefs={"v": (0.25, 0.25, 0.25, 0.2509)}),
                decision(beliefs={"v": (0.25, 0.25, 0.25, 0.2491)}),
                obj(cov=(1, 0.5, 0, 0, 0.5 + 1e-9, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1)),
                Control("v", 0, 20, -1), Tick(0, 0.0, 1e-9, True), vtruth(role="r" * 32)]:
        assert decode(encode(msg)) == msg


def test_encode_accepts_numpy_and_lists():
    cov = np.eye(4).ravel()
    msg = ObjectState(id="o", x=np.float32(1.5), y=np.float64(2.0), heading=np.int64(0),
                      speed=np.float16(3.0), length=4.5, width=1.8, cov=cov,
                      age_ms=np.int32(10))
    back = decode(encode(msg))
    assert back.cov == EYE and type(back.cov) is tuple
    assert back.x == 1.5 and type(back.x) is float and type(back.heading) is float
    assert back.age_ms == 10 and type(back.age_ms) is int
    t = decode(encode(Tick(np.int64(3), 0.5, 0.1, np.bool_(True))))
    assert t == Tick(3, 0.5, 0.1, True) and type(t.done) is bool
    mp = decode(encode(smap(objects=[obj(1)], ref_pose=[1, 2, 3])))
    assert mp.objects == (obj(1),) and mp.ref_pose == (1.0, 2.0, 3.0)


def test_encode_rejects_non_messages():
    for bad in [None, 1, "x", {"v": 1}, object(), [obj()]]:
        with pytest.raises(MessageError):
            encode(bad)
    with pytest.raises(MessageError, match="ObjectState.x"):
        encode(obj(x=np.nan))
    with pytest.raises(MessageError, match="ObjectState.x"):
        encode(obj(x=10**400))
    with pytest.raises(MessageError, match="ObjectState.x"):
        encode(obj(x=np.bool_(True)))
    with pytest.raises(MessageError, match="ObjectState.x"):
        encode(obj(x="1.0"))
    with pytest.raises(MessageError, match=r"ObjectState.cov: expected 16 entries"):
        encode(obj(cov=np.eye(4)))   # must be flattened


def test_expect_checks_kind():
    data = encode(Control("v", 0, 0.0, 0.0))
    with pytest.raises(MessageError, match="kind"):
        decode(data, expect=Tick)
    with pytest.raises(MessageError, match="kind"):
        decode_as(data, SensingMap)
    with pytest.raises(TypeError):
        decode(data, expect=int)


# --------------------------------------------------------------------------
# The hostile corpus: only MessageError, naming the field
# --------------------------------------------------------------------------

def wire_of(msg) -> dict:
    """The plain (mutable) msgpack tree of a valid message."""
    def mutable(x):
        if isinstance(x, dict):
            return {k: mutable(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [mutable(v) for v in x]
        return x
    return mutable(msgpack.unpackb(encode(msg), raw=False))


def pack(tree) -> bytes:
    return msgpack.packb(tree, use_bin_type=True)


def bad(data, *fragments) -> str:
    with pytest.raises(MessageError) as ei:
        decode(data)
    text = str(ei.value)
    for f in fragments:
        assert f in text, (f, text)
    return text


def nodes(tree, path=()):
    """Yield (path, value, is_dict_key_map) for every node below the root."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield path + (k,), v
            yield from nodes(v, path + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield path + (i,), v
            yield from nodes(v, path + (i,))


def render(kind: str, path) -> str:
    out, parent = kind, None
    for seg in path:
        if isinstance(seg, int):
            out += f"[{seg}]"
        elif parent == "beliefs":
            out += f"[{seg!r}]"
        else:
            out += f".{seg}"
        parent = seg
    return out


def setpath(tree, path, value):
    t = copy.deepcopy(tree)
    node = t
    for seg in path[:-1]:
        node = node[seg]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return t


_DELETE = object()

WRONG = {
    float: ["1.0", None, True, False, [], {}, b"\x00", NAN, INF, -INF],
    int: [1.5, 1.0, True, False, "1", None, [], -1, 2**64 - 1, msgpack.ExtType(1, b"x")],
    bool: [0, 1, 1.0, "true", None, []],
    str: [1, 1.5, None, True, b"id", "", "a/b", "*", "**", "$*", "x?", "x" * 65, [], {}],
    type(None): [1, True, "a/b", "", [], {}],
    dict: [None, [], "x", 1, True, 1.5],
    list: [None, {}, "x", 1, True, 1.5, b"\x00" * 16],
}


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_wrong_types_nan_inf_in_every_field(msg):
    tree = wire_of(msg)
    kind = tree["kind"]
    count = 0
    for path, value in nodes(tree):
        if path[0] in ("v", "kind"):
            continue
        field = next(s for s in reversed(path) if isinstance(s, str))
        where = render(kind, path)
        for wrong in WRONG[type(value)]:
            if type(value) is float and isinstance(wrong, float) and math.isfinite(wrong):
                continue
            if wrong is None and field == "iov":
                continue                 # Optional: None is valid there
            text = bad(pack(setpath(tree, path, wrong)), field)
            # The error is reported at this node (or, for a beliefs entry, at the map).
            assert text.startswith(where) or text.startswith(render(kind, path[:-1])), \
                (where, text)
            count += 1
    assert count > 0


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_missing_and_extra_fields(msg):
    tree = wire_of(msg)
    kind = tree["kind"]
    struct_paths = [()] + [p for p, v in nodes(tree) if isinstance(v, dict) and p[-1] not in ("beliefs", "versions")]  # maps, not structs
    for sp in struct_paths:
        node = tree
        for seg in sp:
            node = node[seg]
        for key in list(node):
            text = bad(pack(setpath(tree, sp + (key,), _DELETE)), key)
            if key not in ("v", "kind"):
                assert text.startswith(render(kind, sp + (key,)) + ": missing"), text
        text = bad(pack(setpath(tree, sp + ("bogus_field",), 1)), "bogus_field", "unknown key")
        assert text.startswith(render(kind, sp) + ":"), text
        bad(pack(setpath(tree, sp + (b"bytes_key",), 1)), "bytes_key")


@pytest.mark.parametrize("v", [0, SCHEMA_VERSION - 1, SCHEMA_VERSION + 1, -1, str(SCHEMA_VERSION), float(SCHEMA_VERSION),
                               True, None, [SCHEMA_VERSION], 2**64 - 1])
def test_unknown_versions(v):
    tree = wire_of(Control("v", 0, 0.0, 0.0))
    bad(pack(setpath(tree, ("v",), v)), "message.v", "version")


@pytest.mark.parametrize("kind", ["Nope", "", 1, None, True, "control", "_Struct", "Message",
                                  "MessageError", b"Control", [], "x" * 100000])
def test_unknown_kinds(kind):
    tree = wire_of(Control("v", 0, 0.0, 0.0))
    text = bad(pack(setpath(tree, ("kind",), kind)), "message.kind")
    assert len(text) < 300


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_every_truncation(msg):
    data = encode(msg)
    for i in range(len(data)):
        with pytest.raises(MessageError):
            decode(data[:i])
    with pytest.raises(MessageError, match="malformed"):
        decode(data + b"\x00")   # ExtraData


@pytest.mark.parametrize("top", [[], [1, 2], 1, -1, 1.5, "x", None, True, b"bytes",
                                 msgpack.ExtType(3, b"abc"), msgpack.Timestamp(1, 0)])
def test_top_level_non_map(top):
    bad(msgpack.packb(top, use_bin_type=True), "message")


@pytest.mark.parametrize("data", [
    b"", b"\xc1", b"\x81\x01\x02", b"\x81\xc0\x01", b"\x81\x91\x01\x01",
    b"\xd6\xff\x00", b"\xc7\x03\xff\x00\x00\x00", b"\x81\xa1\xff\x01",   # bad timestamp, bad utf-8
    b"\xdd\xff\xff\xff\xff", b"\xdf\xff\xff\xff\xff", b"\xdb\xff\xff\xff\xff",
    b"\xc6\xff\xff\xff\xff", b"\xc9\xff\xff\xff\xff\x05",
    b"\x91" * 100000 + b"\xc0", b"\x81\xa1a" * 100000 + b"\xc0",
])
def test_malformed_msgpack(data):
    bad(data, "message")


@pytest.mark.parametrize("data", ["string", None, 123, 1.5, [b"\x80"], {"v": 1}])
def test_non_bytes_input(data):
    with pytest.raises(MessageError, match="expected bytes"):
        decode(data)


def test_oversized_payload():
    bad(b"\x80" + b"\x00" * MAX_PAYLOAD, "too large")
    bad(memoryview(b"\x00" * (MAX_PAYLOAD + 1)), "too large")


def test_huge_lists_and_strings():
    tree = wire_of(smap(1))
    bad(pack(setpath(tree, ("objects",), [0] * 100000)), "SensingMap.objects", "too many")
    bad(pack(setpath(tree, ("objects",), [tree["objects"][0]] * (MAX_ITEMS + 1))),
        "SensingMap.objects", "too many")
    bad(pack(setpath(tree, ("objects", 0, "cov"), [0.0] * 100000)), "SensingMap.objects[0].cov")
    bad(pack(setpath(tree, ("sender",), "a" * 500000)), "SensingMap.sender", "length")
    bad(pack(setpath(tree, ("sender",), "é" * 1000)), "SensingMap.sender")
    dtree = wire_of(decision())
    bad(pack(setpath(dtree, ("beliefs",), {f"k{i}": None for i in range(100000)})),
        "Decision.beliefs", "too many")
    bad(pack(setpath(dtree, ("beliefs", "veh2"), [0.25] * 100000)), "Decision.beliefs['veh2']")
    gtree = wire_of(SAMPLES[-2])
    bad(pack(setpath(gtree, ("collisions",), [["a", "b"]] * 100000)), "GroundTruth.collisions")
    # A whole message above the payload limit.
    bad(pack(setpath(tree, ("sender",), "a" * MAX_PAYLOAD)), "too large")


def test_deep_nesting_inside_a_field():
    tree = wire_of(smap(1))
    tree["objects"] = "@@MARK@@"
    packed = pack(tree)
    marker = msgpack.packb("@@MARK@@")
    for depth in (10, 500, 5000, 200000):
        data = packed.replace(marker, b"\x91" * depth + b"\xc0")
        text = bad(data)
        if depth <= 500:
            assert text.startswith("SensingMap.objects[0]"), text


def test_ext_types_in_fields():
    tree = wire_of(smap(1))
    for ext in [msgpack.ExtType(1, b"ab"), msgpack.ExtType(127, b""), msgpack.Timestamp(0, 5),
                msgpack.Timestamp(2**40, 999)]:
        bad(pack(setpath(tree, ("t",), ext)), "SensingMap.t")
        bad(pack(setpath(tree, ("objects", 0, "id"), ext)), "SensingMap.objects[0].id")
        bad(pack(setpath(tree, ("objects",), ext)), "SensingMap.objects")


def test_map_keys_that_are_not_strings():
    tree = wire_of(Control("v", 0, 0.0, 0.0))
    data = pack(tree)
    # Add an int key: strict_map_key rejects it inside msgpack.
    bad(b"\x85" + data[1:] + b"\x01\x02", "message")
    tree[b"v"] = 1
    bad(pack(tree), "Control")
    bad(pack({b"v": 1, b"kind": "Control"}), "message.v")


def decode_or_error(data):
    try:
        msg = decode(data)
    except MessageError as e:
        assert str(e)
        return None
    # Anything accepted is a valid message that survives a round trip.
    assert isinstance(msg, m.MESSAGE_TYPES)
    assert decode(encode(msg)) == msg
    return msg


def test_random_bytes():
    rng = random.Random(20240601)
    for _ in range(3000):
        n = rng.choice((1, 2, 5, 16, 64, 300))
        prefix = rng.choice((b"", b"\x82", b"\x83\xa1v\x01", b"\x86\xa1v\x01\xa4kind\xa4Tick"))
        decode_or_error(prefix + rng.randbytes(n))


def test_mutated_valid_encodings():
    rng = np.random.default_rng(7)
    accepted = 0
    for msg in SAMPLES:
        data = np.frombuffer(encode(msg), dtype=np.uint8)
        for _ in range(150):
            mutated = data.copy()
            k = int(rng.integers(1, 4))
            idx = rng.integers(0, len(data), size=k)
            mutated[idx] = rng.integers(0, 256, size=k, dtype=np.uint8)
            accepted += decode_or_error(mutated.tobytes()) is not None
    assert accepted >= 0   # some flips are still valid messages (e.g. inside a float)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=512))
def test_hypothesis_binary(data):
    decode_or_error(data)


@settings(max_examples=200, deadline=None)
@given(st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats() | st.text(max_size=8)
    | st.binary(max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=6), children, max_size=4),
    max_leaves=20))
def test_hypothesis_structured_garbage(value):
    tree = wire_of(decision())
    for key in list(tree):
        if key not in ("v", "kind"):
            decode_or_error(pack(setpath(tree, (key,), value)))
    decode_or_error(pack(value))


def test_decode_speed():
    data = encode(smap(50))
    decode(data)
    n = 100
    t0 = time.perf_counter()
    for _ in range(n):
        decode(data)
    per = (time.perf_counter() - t0) / n
    assert per < 0.02, f"{per * 1e3:.2f} ms per 50-object SensingMap"


def test_tick_out_of_order_takes_each_tick_in_turn_and_the_closing_repeat():
    def t(n, done=False):
        return Tick(tick=n, t=0.1 * n, dt=0.1, done=done)

    assert tick_out_of_order(t(7), -1) is None  # the first one seen
    assert tick_out_of_order(t(8), 7) is None
    assert tick_out_of_order(t(7, done=True), 7) is None  # the world's closing Tick repeats the last tick
    assert tick_out_of_order(t(7), 7) == "replay" and tick_out_of_order(t(3), 7) == "replay"
    assert tick_out_of_order(t(9), 7) == "wrong_tick"


@pytest.mark.parametrize("sources, problem", [(("ego",), "its own map"), (("iov", "iov"), "duplicate source")])
def test_a_link_request_asks_for_other_vehicles_once_each(sources, problem):
    with pytest.raises(MessageError, match=problem):
        encode(LinkRequest(sender="ego", seq=1, t=0.0, tick=0, sources=sources))
