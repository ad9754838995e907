"""Wire messages of cpod: frozen dataclasses <-> strict msgpack maps.

Wire format
-----------
Every message is one msgpack map.  Two reserved keys come first::

    {"v": 2, "kind": "SensingMap", <one key per dataclass field>...}

``v`` is the schema version (an int, :data:`SCHEMA_VERSION`) and ``kind`` the
dataclass name.  Nested dataclasses are nested maps keyed by field name (never
positional arrays), so the wire format is self-describing; they carry no
``v``/``kind`` of their own.  Tuples are msgpack arrays, ``dict`` fields are
maps with id keys, ``None`` is nil, strings are UTF-8 str, floats are float64.

Units are SI and stated in the field comments: metres, radians, seconds,
m/s, m/s^2.  A pose is ``(x_m, y_m, heading_rad)``.

Validation
----------
:func:`decode` is strict and :func:`encode` applies the very same rules, so a
message that encodes always decodes back to an equal one:

* every key is required; unknown keys are rejected (duplicate keys inside
  one msgpack map cannot be seen: msgpack keeps the last one);
* types are exact: ``bool`` is never accepted as an int or a float, an int is
  accepted (and converted) where a float is expected, never the reverse;
* every float is finite (no NaN, no +-inf) and inside its documented range;
* ids are 1..64 characters of ``[A-Za-z0-9_.-]`` (:data:`ID_PATTERN`) since
  they become Zenoh key-expression chunks (see :mod:`cpod_common.wire.keys`);
* lists and maps hold at most :data:`MAX_ITEMS` (512) entries, a whole
  message is at most :data:`MAX_PAYLOAD` (1 MiB);
* cross-field rules: covariances are symmetric (within 1e-6 relative) with a
  non-negative diagonal, belief vectors sum to 1 within 1e-3, object ids are
  unique within a SensingMap, vehicle ids unique within a GroundTruth, and a
  SensorFrame's map is sent by the frame's vehicle.

Any violation raises :class:`MessageError` (a ``ValueError``) whose text
starts with the path of the offending field, e.g.
``"SensingMap.objects[3].speed: not finite (nan)"``; nothing else escapes
:func:`decode`.  Sequence fields decode as tuples (``encode`` also takes lists
and numpy arrays, and numpy scalars anywhere a number is expected); so build
messages with tuples if you want ``decode(encode(m)) == m``.

The dataclasses themselves do not validate on construction (that would
double the decoding cost); call :func:`validate` to check one explicitly.
They are frozen and compare by value; ``Decision`` holds a ``dict`` and is
therefore not hashable.

Field rules are declared once, as ``typing.Annotated`` metadata on the
dataclass fields (see the aliases such as :data:`Id` or :data:`Speed`), and
compiled into one decoder/encoder per class when the class is registered.
"""

from __future__ import annotations

import math
import numbers
import re
import types
import typing
from dataclasses import dataclass, fields as dc_fields
from typing import Annotated, Any, Callable, TypeVar, Union, overload

import msgpack

__all__ = [
    "SCHEMA_VERSION", "MAX_PAYLOAD", "MAX_ITEMS", "MAX_ID_LEN", "MAX_ROLE_LEN",
    "ID_PATTERN", "ACC_ACTIONS", "CPOD_ACTIONS", "INTENTIONS", "TRUTH_INTENTIONS",
    "MessageError", "is_valid_id",
    "ObjectState", "SensorSpec", "SensingMap", "OwnState", "SensorFrame",
    "Control", "Tick", "PlannerStats", "Decision", "LinkStats", "UplinkStats", "RxStats", "LinkRequest",
    "VehicleTruth", "GroundTruth", "RunManifest", "Message", "MESSAGE_TYPES",
    "encode", "decode", "decode_as", "validate",
]

SCHEMA_VERSION = 2  # 2: the bridge's uplink report is UplinkStats (no longer a LinkStats to "v2v_bridge"); RxStats
MAX_PAYLOAD = 1 << 20          # bytes per encoded message
MAX_ITEMS = 512                # entries per list / map field
MAX_ID_LEN = 64
MAX_ROLE_LEN = 32
ID_PATTERN = r"[A-Za-z0-9_.-]+"

ACC_ACTIONS = ("ACCELERATE", "DECELERATE", "CONSTANT")
CPOD_ACTIONS = ("ACTIVE", "DEACTIVE")
INTENTIONS = ("STOPPING", "HESITATING", "NORMAL", "AGGRESSIVE")
TRUTH_INTENTIONS = INTENTIONS + ("NONE",)   # "NONE": the ego / no intention model

LOCAL_XY_MAX = 1e4     # m, |x|, |y| of an object in the sender's local frame
WORLD_XY_MAX = 1e5     # m, |x|, |y| of a pose in the world frame
HEADING_MAX = 1e3      # rad, |heading| (headings need not be wrapped)
TIME_MAX = 1e9         # s
INT63_MAX = 2**63 - 1
COV_SYM_RTOL = 1e-6
BELIEF_SUM_TOL = 1e-3

_ID_RE = re.compile(ID_PATTERN)


def is_valid_id(value: object, max_len: int = MAX_ID_LEN) -> bool:
    """True iff ``value`` is a str of 1..max_len chars of ``[A-Za-z0-9_.-]``."""
    return (type(value) is str and 0 < len(value) <= max_len
            and _ID_RE.fullmatch(value) is not None)


class MessageError(ValueError):
    """Invalid message (on decode or encode); the text starts with the field path."""


class _Bad(Exception):
    """Internal: a rule failed; containers add path segments while it unwinds."""

    def __init__(self, reason: str, segment: str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.rpath: list[str] = [] if segment is None else [segment]   # innermost first

    def path(self, root: str) -> str:
        return root + "".join(reversed(self.rpath))


def _show(v: object, limit: int = 40) -> str:
    s = repr(v)
    return s if len(s) <= limit else s[:limit - 3] + "..."


def _tn(v: object) -> str:
    t = type(v)
    return t.__name__ if t.__module__ == "builtins" else f"{t.__module__}.{t.__qualname__}"


# --------------------------------------------------------------------------
# Field rules.  Each rule has dec(wire_value) -> python value and
# enc(python_value) -> wire value; both validate and raise _Bad.
# --------------------------------------------------------------------------

class _Rule:
    __slots__ = ()

    def dec(self, v: Any) -> Any:
        raise NotImplementedError

    def enc(self, v: Any) -> Any:
        raise NotImplementedError


class _Float(_Rule):
    """A finite float in [lo, hi] (or (lo, hi] when lo_open)."""
    __slots__ = ("lo", "hi", "lo_open")

    def __init__(self, lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False):
        self.lo, self.hi, self.lo_open = lo, hi, lo_open

    def _check(self, v: float) -> float:
        if self.lo <= v <= self.hi and v - v == 0.0 and not (self.lo_open and v == self.lo):
            return v
        if not math.isfinite(v):
            raise _Bad(f"not finite ({v})")
        lb = "(" if self.lo_open else "["
        raise _Bad(f"out of range {lb}{self.lo}, {self.hi}] ({v})")

    def dec(self, v: Any) -> float:
        t = type(v)
        if t is float:
            return self._check(v)
        if t is int:
            return self._check(float(v))      # msgpack ints are 64-bit: no overflow
        raise _Bad(f"expected float, got {_tn(v)}")

    def enc(self, v: Any) -> float:
        t = type(v)
        if t is not float:
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise _Bad(f"expected float, got {_tn(v)}")
            try:
                v = float(v)                  # numpy scalars, big ints, Fractions
            except (OverflowError, ValueError, TypeError):
                raise _Bad(f"out of range ({_show(v)})") from None
        return self._check(v)


class _Int(_Rule):
    __slots__ = ("lo", "hi")

    def __init__(self, lo: int, hi: int):
        self.lo, self.hi = lo, hi

    def dec(self, v: Any) -> int:
        if type(v) is not int:
            raise _Bad(f"expected int, got {_tn(v)}")
        if not self.lo <= v <= self.hi:
            raise _Bad(f"out of range [{self.lo}, {self.hi}] ({v})")
        return v

    def enc(self, v: Any) -> int:
        if type(v) is not int:
            if isinstance(v, bool) or not isinstance(v, numbers.Integral):
                raise _Bad(f"expected int, got {_tn(v)}")
            v = int(v)                        # numpy integers
        return self.dec(v)


class _Bool(_Rule):
    __slots__ = ()

    def dec(self, v: Any) -> bool:
        if type(v) is not bool:
            raise _Bad(f"expected bool, got {_tn(v)}")
        return v

    def enc(self, v: Any) -> bool:
        t = type(v)
        if t is not bool and t.__module__ == "numpy" and t.__name__ in ("bool", "bool_"):
            v = bool(v)
        return self.dec(v)


class _Str(_Rule):
    """A str of 1..max_len chars matching ID_PATTERN."""
    __slots__ = ("max_len",)

    def __init__(self, max_len: int):
        self.max_len = max_len

    def dec(self, v: Any) -> str:
        if type(v) is not str:
            raise _Bad(f"expected str, got {_tn(v)}")
        if not 0 < len(v) <= self.max_len:
            raise _Bad(f"length {len(v)} not in 1..{self.max_len}")
        if _ID_RE.fullmatch(v) is None:
            raise _Bad(f"invalid characters in {_show(v)} (allowed: {ID_PATTERN})")
        return v

    enc = dec


class _Choice(_Rule):
    __slots__ = ("choices", "allowed")

    def __init__(self, choices: tuple[str, ...]):
        self.choices, self.allowed = frozenset(choices), "|".join(choices)

    def dec(self, v: Any) -> str:
        if type(v) is not str:
            raise _Bad(f"expected str, got {_tn(v)}")
        if v not in self.choices:
            raise _Bad(f"{_show(v)} not one of {self.allowed}")
        return v

    enc = dec


class _Optional(_Rule):
    __slots__ = ("rule",)

    def __init__(self, rule: _Rule):
        self.rule = rule

    def dec(self, v: Any) -> Any:
        return None if v is None else self.rule.dec(v)

    def enc(self, v: Any) -> Any:
        return None if v is None else self.rule.enc(v)


def _as_seq(v: Any) -> Any:
    """Encoding side: accept tuple, list or anything with .tolist() (numpy)."""
    if type(v) is tuple or type(v) is list:
        return v
    if hasattr(v, "tolist") and not isinstance(v, (str, bytes)):
        v = v.tolist()
        if type(v) is list:
            return v
    raise _Bad(f"expected array, got {_tn(v)}")


def _map_items(rule: _Rule, method: str, seq: Any) -> tuple:
    """Apply rule.<method> to every item; on failure add the index to the path."""
    f = getattr(rule, method)
    try:
        return tuple(map(f, seq))
    except _Bad:
        pass
    for i, x in enumerate(seq):           # slow path: find the first bad index
        try:
            f(x)
        except _Bad as e:
            e.rpath.append(f"[{i}]")
            raise
    raise AssertionError("unreachable")   # pragma: no cover


class _List(_Rule):
    """A variable-length tuple of at most max_len items."""
    __slots__ = ("item", "max_len")

    def __init__(self, item: _Rule, max_len: int = MAX_ITEMS):
        self.item, self.max_len = item, max_len

    def _len(self, v: Any) -> None:
        if len(v) > self.max_len:
            raise _Bad(f"too many entries ({len(v)} > {self.max_len})")

    def dec(self, v: Any) -> tuple:
        if type(v) is not tuple:
            raise _Bad(f"expected array, got {_tn(v)}")
        self._len(v)
        return _map_items(self.item, "dec", v)

    def enc(self, v: Any) -> tuple:
        v = _as_seq(v)
        self._len(v)
        return _map_items(self.item, "enc", v)


class _Fixed(_Rule):
    """A fixed-length tuple; items holds one rule per position; post checks the whole."""
    __slots__ = ("items", "post")

    def __init__(self, items: tuple[_Rule, ...], post: Callable[[tuple], None] | None = None):
        self.items, self.post = items, post

    def _run(self, v: tuple, method: str) -> tuple:
        if len(v) != len(self.items):
            raise _Bad(f"expected {len(self.items)} entries, got {len(v)}")
        out = []
        i = 0
        try:
            for i, (rule, x) in enumerate(zip(self.items, v)):
                out.append(getattr(rule, method)(x))
        except _Bad as e:
            e.rpath.append(f"[{i}]")
            raise
        out = tuple(out)
        if self.post is not None:
            self.post(out)
        return out

    def dec(self, v: Any) -> tuple:
        if type(v) is not tuple:
            raise _Bad(f"expected array, got {_tn(v)}")
        return self._run(v, "dec")

    def enc(self, v: Any) -> tuple:
        return self._run(tuple(_as_seq(v)), "enc")


class _Dict(_Rule):
    """A map from ids to values, at most max_len entries."""
    __slots__ = ("key", "value", "max_len")

    def __init__(self, key: _Rule, value: _Rule, max_len: int = MAX_ITEMS):
        self.key, self.value, self.max_len = key, value, max_len

    def _run(self, v: Any, method: str) -> dict:
        if not isinstance(v, dict):
            raise _Bad(f"expected map, got {_tn(v)}")
        if len(v) > self.max_len:
            raise _Bad(f"too many entries ({len(v)} > {self.max_len})")
        kf, vf = getattr(self.key, method), getattr(self.value, method)
        out = {}
        for k, x in v.items():
            try:
                k = kf(k)
            except _Bad as e:
                raise _Bad(f"bad key {_show(k)}: {e.reason}") from None
            try:
                out[k] = vf(x)
            except _Bad as e:
                e.rpath.append(f"[{k!r}]")
                raise
        return out

    def dec(self, v: Any) -> dict:
        return self._run(v, "dec")

    def enc(self, v: Any) -> dict:
        return self._run(v, "enc")


class _Struct(_Rule):
    """A registered dataclass <-> a map with exactly its field names as keys."""
    __slots__ = ("cls", "names", "rules", "keyset", "top_keyset", "check")

    def __init__(self, cls: type, rules: dict[str, _Rule], check: Callable[[Any], None] | None):
        self.cls = cls
        self.names = tuple(rules)
        self.rules = tuple(rules.items())
        self.keyset = frozenset(self.names)
        self.top_keyset = self.keyset | {"v", "kind"}
        self.check = check

    def _keys_error(self, d: dict, keyset: frozenset) -> _Bad:
        for name in self.names:
            if name not in d:
                return _Bad("missing required field", "." + name)
        extra = sorted((k for k in d if k not in keyset), key=repr)
        return _Bad(f"unknown key{'s' if len(extra) > 1 else ''} "
                    f"{', '.join(_show(k, 30) for k in extra[:5])}"
                    f"{', ...' if len(extra) > 5 else ''}")

    def dec(self, d: Any, keyset: frozenset | None = None) -> Any:
        if type(d) is not dict:
            raise _Bad(f"expected map, got {_tn(d)}")
        keyset = keyset or self.keyset
        if d.keys() != keyset:
            raise self._keys_error(d, keyset)
        args = []
        name = ""
        try:
            for name, rule in self.rules:
                args.append(rule.dec(d[name]))
        except _Bad as e:
            e.rpath.append("." + name)
            raise
        obj = self.cls(*args)
        if self.check is not None:
            self.check(obj)
        return obj

    def enc(self, obj: Any) -> dict:
        if type(obj) is not self.cls:
            raise _Bad(f"expected {self.cls.__name__}, got {_tn(obj)}")
        out = {}
        name = ""
        try:
            for name, rule in self.rules:
                out[name] = rule.enc(getattr(obj, name))
        except _Bad as e:
            e.rpath.append("." + name)
            raise
        if self.check is not None:
            self.check(obj)
        return out


# --------------------------------------------------------------------------
# Cross-field checks (raise _Bad with the relative path of the culprit).
# --------------------------------------------------------------------------

_COV_NAMES = ("x", "y", "heading", "speed")


def _check_cov(c: tuple) -> None:
    for i in range(4):
        if c[5 * i] < 0.0:
            raise _Bad(f"negative {_COV_NAMES[i]} variance ({c[5 * i]})", f"[{5 * i}]")
        for j in range(i + 1, 4):
            a, b = c[4 * i + j], c[4 * j + i]
            if abs(a - b) > COV_SYM_RTOL * max(1.0, abs(a), abs(b)):
                raise _Bad(f"not symmetric: [{4 * i + j}]={a} vs [{4 * j + i}]={b}")


def _check_probs(p: tuple) -> None:
    s = math.fsum(p)
    if abs(s - 1.0) > BELIEF_SUM_TOL:
        raise _Bad(f"probabilities sum to {s}, not 1 (tolerance {BELIEF_SUM_TOL})")


def _unique_ids(items: tuple, field: str) -> None:
    seen = set()
    for i, it in enumerate(items):
        if it.id in seen:
            raise _Bad(f"duplicate id {it.id!r}", f".{field}[{i}].id")
        seen.add(it.id)


# --------------------------------------------------------------------------
# Field types.  The Annotated metadata is the rule; the plain type is for
# readers and type checkers.  Unannotated float = any finite float; bool,
# tuple[...], X | None, dict[K, V] and registered dataclasses are derived.
# --------------------------------------------------------------------------

Id = Annotated[str, _Str(MAX_ID_LEN)]
Role = Annotated[str, _Str(MAX_ROLE_LEN)]
TickNo = Annotated[int, _Int(0, INT63_MAX)]
Count = Annotated[int, _Int(0, INT63_MAX)]
Seconds = Annotated[float, _Float(0.0, TIME_MAX)]
LocalXY = Annotated[float, _Float(-LOCAL_XY_MAX, LOCAL_XY_MAX)]
WorldXY = Annotated[float, _Float(-WORLD_XY_MAX, WORLD_XY_MAX)]
Heading = Annotated[float, _Float(-HEADING_MAX, HEADING_MAX)]
Speed = Annotated[float, _Float(-1.0, 100.0)]                      # m/s
Length = Annotated[float, _Float(0.0, 30.0, lo_open=True)]         # m
Width = Annotated[float, _Float(0.0, 10.0, lo_open=True)]          # m
Pose = tuple[WorldXY, WorldXY, Heading]                            # (x_m, y_m, heading_rad)
Cov4 = Annotated[tuple[float, ...], _Fixed((_Float(),) * 16, _check_cov)]
Prob = Annotated[float, _Float(0.0, 1.0)]
Belief = Annotated[tuple[float, float, float, float], _Fixed((Prob.__metadata__[0],) * 4, _check_probs)]

_STRUCTS: dict[type, _Struct] = {}
_KINDS: dict[str, _Struct] = {}


def _rule_for(tp: Any, where: str) -> _Rule:
    """Compile a field annotation into a rule (once per class, at import)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Annotated:
        rule = tp.__metadata__[0]
        assert isinstance(rule, _Rule), where
        return rule
    if tp is float:
        return _Float()
    if tp is bool:
        return _Bool()
    if tp in _STRUCTS:
        return _STRUCTS[tp]
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return _List(_rule_for(args[0], where))
        return _Fixed(tuple(_rule_for(a, where) for a in args))
    if origin is dict:
        return _Dict(_rule_for(args[0], where), _rule_for(args[1], where))
    if origin in (Union, types.UnionType) and len(args) == 2 and type(None) in args:
        return _Optional(_rule_for(next(a for a in args if a is not type(None)), where))
    raise TypeError(f"{where}: no wire rule for annotation {tp!r}")


T = TypeVar("T")


def _message(check: Callable[[Any], None] | None = None) -> Callable[[type[T]], type[T]]:
    def register(cls: type[T]) -> type[T]:
        hints = typing.get_type_hints(cls, include_extras=True)
        rules = {f.name: _rule_for(hints[f.name], f"{cls.__name__}.{f.name}")
                 for f in dc_fields(cls)}
        _STRUCTS[cls] = _KINDS[cls.__name__] = _Struct(cls, rules, check)
        return cls
    return register


# --------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------

@_message()
@dataclass(frozen=True, slots=True)
class ObjectState:
    """One perceived object (after the ETSI CPM perceived object), sender's local frame."""
    id: Id
    x: LocalXY                      # m
    y: LocalXY                      # m
    heading: Heading                # rad
    speed: Speed                    # m/s, in [-1, 100]
    length: Length                  # m, in (0, 30]
    width: Width                    # m, in (0, 10]
    cov: Cov4                       # 4x4 covariance of (x, y, heading, speed), row-major
    age_ms: Annotated[int, _Int(0, 60_000)]   # ms since the object was last measured


@_message()
@dataclass(frozen=True, slots=True)
class SensorSpec:
    range_m: Annotated[float, _Float(0.0, 1000.0, lo_open=True)]       # m
    fov_rad: Annotated[float, _Float(0.0, 2 * math.pi, lo_open=True)]  # rad


@_message(check=lambda m: _unique_ids(m.objects, "objects"))
@dataclass(frozen=True, slots=True)
class SensingMap:
    """A vehicle's local sensing map; objects relative to ref_pose."""
    sender: Id
    seq: Count                      # per-sender sequence number
    t: Seconds                      # s, sim time of the measurement
    ref_pose: Pose                  # sender's pose in the world frame
    sensor: SensorSpec
    objects: tuple[ObjectState, ...]


@_message()
@dataclass(frozen=True, slots=True)
class OwnState:
    """A vehicle's own (noisy) state, world frame."""
    x: WorldXY                      # m
    y: WorldXY                      # m
    heading: Heading                # rad
    speed: Speed                    # m/s


def _check_frame(f: SensorFrame) -> None:
    if f.map.sender != f.vehicle:
        raise _Bad(f"{f.map.sender!r} != vehicle {f.vehicle!r}", ".map.sender")


@_message(check=_check_frame)
@dataclass(frozen=True, slots=True)
class SensorFrame:
    """What the world gives one vehicle each tick."""
    vehicle: Id
    tick: TickNo
    t: Seconds                      # s
    own: OwnState
    map: SensingMap                 # the vehicle's local map; map.sender == vehicle


@_message()
@dataclass(frozen=True, slots=True)
class Control:
    vehicle: Id
    tick: TickNo
    acc: Annotated[float, _Float(-20.0, 20.0)]     # m/s^2
    steer: Annotated[float, _Float(-1.0, 1.0)]     # rad


@_message()
@dataclass(frozen=True, slots=True)
class Tick:
    tick: TickNo
    t: Seconds                                       # s
    dt: Annotated[float, _Float(0.0, 10.0, lo_open=True)]   # s
    done: bool


def tick_out_of_order(tick: Tick, last: int) -> str | None:
    """Why a service whose newest Tick was ``last`` (-1: none yet) must refuse ``tick``: ``"replay"`` or
    ``"wrong_tick"``; None when it is next. Each Tick comes in turn (the first seen, then +1), and the world's
    closing Tick may repeat the last tick."""
    if last < 0 or tick.tick == last + 1 or (tick.done and tick.tick == last):
        return None
    return "replay" if tick.tick <= last else "wrong_tick"


@_message()
@dataclass(frozen=True, slots=True)
class PlannerStats:
    trials: Count
    time_s: Seconds
    value: float
    lower: float
    upper: float


@_message()
@dataclass(frozen=True, slots=True)
class Decision:
    vehicle: Id
    tick: TickNo
    t: Seconds
    a_acc: Annotated[str, _Choice(ACC_ACTIONS)]
    a_cpod: Annotated[str, _Choice(CPOD_ACTIONS)]
    iov: Id | None                  # the vehicle of interest, if any
    beliefs: dict[Id, Belief]       # per vehicle: P(STOPPING, HESITATING, NORMAL, AGGRESSIVE)
    planner: PlannerStats


@_message()
@dataclass(frozen=True, slots=True)
class LinkStats:
    """The bridge's report of the link ``src`` -> ``dst`` (two vehicles) once it has delivered tick ``tick``:
    what it has delivered on it (the metered cost of communication) and dropped."""
    src: Id
    dst: Id
    tick: TickNo
    bytes_total: Count
    bytes_tick: Count
    messages: Count
    dropped: Count


@_message()
@dataclass(frozen=True, slots=True)
class UplinkStats:
    """The bridge's uplink report of source ``src`` once it has settled tick ``tick``: its links for that tick
    are (un)declared, so ``src`` may send its map; and what the bridge has taken from it so far."""
    src: Id
    tick: TickNo
    bytes_total: Count
    bytes_tick: Count
    messages: Count


@_message()
@dataclass(frozen=True, slots=True)
class RxStats:
    """What ``vehicle`` has accepted over V2V by the time it acts on tick ``tick``: the payload bytes and the
    number of the maps it took (signed by their source, fresh), counted as the bridge meters them. A vehicle
    puts it just before its Control ``tick``, on the same session, so it arrives first."""
    vehicle: Id
    tick: TickNo
    bytes_total: Count
    messages: Count


def _check_request(r: "LinkRequest") -> None:
    if r.sender in r.sources:
        raise _Bad(f"{r.sender!r} asks for its own map", ".sources")
    if len(set(r.sources)) != len(r.sources):
        raise _Bad("duplicate source", ".sources")


@_message(check=_check_request)
@dataclass(frozen=True, slots=True)
class LinkRequest:
    """A vehicle asks the bridge for the maps of ``sources`` from settle tick ``tick`` on (none: no link at
    all); sent signed (cpod_common.wire.signing) whenever the vehicle's V2V sources change."""
    sender: Id                      # the receiving vehicle
    seq: Count                      # per-sender request number: each is newer than the one before
    t: Seconds                      # s, sim time at which it was made
    tick: TickNo                    # the first tick the links are (not) wanted for
    sources: tuple[Id, ...]         # the vehicles whose maps it wants, none but connected ones


@_message()
@dataclass(frozen=True, slots=True)
class VehicleTruth:
    id: Id
    role: Role
    x: WorldXY
    y: WorldXY
    heading: Heading
    speed: Speed
    length: Length
    width: Width
    intention: Annotated[str, _Choice(TRUTH_INTENTIONS)]
    route: Id


@_message(check=lambda m: _unique_ids(m.vehicles, "vehicles"))
@dataclass(frozen=True, slots=True)
class GroundTruth:
    tick: TickNo
    t: Seconds
    vehicles: tuple[VehicleTruth, ...]
    collisions: tuple[tuple[Id, Id], ...]


@_message()
@dataclass(frozen=True, slots=True)
class RunManifest:
    """What a service runs (cpod_common.runner.run_manifest): the world's is the run's, and every other service's must
    equal it in everything but who it is."""

    service: Id                     # world, v2v_bridge, ego, iov
    vehicle: Id                     # the vehicle it drives, else its service name
    run_id: Id
    scenario: Id                    # the scenario's name
    scenario_sha256: Id             # of its content (cpod_common.runner.run_manifest.scenario_digest), hex
    seed: Count
    clock: Annotated[str, _Choice(("lockstep", "realtime"))]
    dt_s: Annotated[float, _Float(0.0, 10.0, lo_open=True)]   # the physics tick [s]
    versions: dict[Id, Id]          # cpod, the message schema, eclipse-zenoh


Message = Union[ObjectState, SensorSpec, SensingMap, OwnState, SensorFrame, Control, Tick,
                PlannerStats, Decision, LinkStats, UplinkStats, RxStats, LinkRequest, VehicleTruth, GroundTruth, RunManifest]
MESSAGE_TYPES: tuple[type, ...] = tuple(_STRUCTS)

M = TypeVar("M")


# --------------------------------------------------------------------------
# Public functions
# --------------------------------------------------------------------------

def _to_wire(msg: Any) -> dict:
    struct = _STRUCTS.get(type(msg))
    if struct is None:
        raise MessageError(f"message: not a message type ({_tn(msg)})")
    try:
        body = struct.enc(msg)
    except _Bad as e:
        raise MessageError(f"{e.path(type(msg).__name__)}: {e.reason}") from None
    return {"v": SCHEMA_VERSION, "kind": type(msg).__name__, **body}


def validate(msg: Message) -> None:
    """Raise MessageError unless ``msg`` satisfies every wire rule."""
    _to_wire(msg)


def encode(msg: Message) -> bytes:
    """Validate ``msg`` and return its msgpack encoding (raises MessageError)."""
    data = msgpack.packb(_to_wire(msg), use_bin_type=True)
    if len(data) > MAX_PAYLOAD:
        raise MessageError(f"{type(msg).__name__}: encoded size {len(data)} > {MAX_PAYLOAD} bytes")
    return data


@overload
def decode(data: bytes, expect: None = None) -> Message: ...
@overload
def decode(data: bytes, expect: type[M]) -> M: ...


def decode(data, expect=None):
    """Decode and validate one message; with ``expect`` the kind must match.

    ``data`` is bytes, bytearray or memoryview.  Any bad input raises
    MessageError; an ``expect`` that is not a message class is a TypeError.
    """
    want = None
    if expect is not None:
        want = _STRUCTS.get(expect)
        if want is None:
            raise TypeError(f"expect must be a message class, got {expect!r}")
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(f"message: expected bytes, got {_tn(data)}")
    size = data.nbytes if isinstance(data, memoryview) else len(data)
    if size > MAX_PAYLOAD:
        raise MessageError(f"message: payload too large ({size} > {MAX_PAYLOAD} bytes)")
    try:
        obj = msgpack.unpackb(
            data, raw=False, strict_map_key=True, use_list=False,
            max_str_len=MAX_PAYLOAD, max_bin_len=MAX_PAYLOAD, max_ext_len=MAX_PAYLOAD,
            max_array_len=MAX_PAYLOAD, max_map_len=MAX_PAYLOAD // 2)
    except Exception as e:   # ExtraData, OutOfData, StackError, ValueError, UnicodeDecodeError...
        detail = f": {_show(str(e), 80)}" if str(e) else ""
        raise MessageError(f"message: malformed msgpack ({_tn(e)}{detail})") from None
    if type(obj) is not dict:
        raise MessageError(f"message: expected a map at top level, got {_tn(obj)}")
    if "v" not in obj:
        raise MessageError("message.v: missing schema version")
    v = obj["v"]
    if type(v) is not int or v != SCHEMA_VERSION:
        raise MessageError(f"message.v: unsupported schema version {_show(v)} "
                           f"(expected {SCHEMA_VERSION})")
    if "kind" not in obj:
        raise MessageError("message.kind: missing")
    kind = obj["kind"]
    struct = _KINDS.get(kind) if type(kind) is str else None
    if struct is None:
        raise MessageError(f"message.kind: unknown kind {_show(kind)}")
    if want is not None and struct is not want:
        raise MessageError(f"message.kind: expected {want.cls.__name__!r}, got {kind!r}")
    try:
        return struct.dec(obj, struct.top_keyset)
    except _Bad as e:
        raise MessageError(f"{e.path(kind)}: {e.reason}") from None
    except RecursionError:   # pragma: no cover - structures are schema-bounded
        raise MessageError(f"{kind}: nested too deeply") from None


def decode_as(data: bytes, cls: type[M]) -> M:
    """``decode(data, expect=cls)`` with the precise return type."""
    return decode(data, expect=cls)
