"""Scenarios as TOML files: road geometry, vehicles, and the per-trial distributions that a seed draws from.

A scenario file is plain TOML (see ``scenarios/t_junction.toml`` for a commented example). The loader is
strict: an unknown key, a wrong type or an out-of-range value raises :class:`ScenarioError`, whose message
names the file, the field and the problem, and for a typo the key meant. Every key is read through
:data:`SCHEMA`, its declared type, unit, default, range and meaning; ``docs/scenarios.md`` is generated from
that table (:mod:`cpod_common.runner.scenario_reference`). ``Scenario.draw(seed)`` gives one :class:`Trial`: the intentions,
initial positions and speeds of every vehicle, and when its intention switches, drawn in file order from
``numpy.random.default_rng(seed)``. A road user is a car or a pedestrian (``kind``: the same driver model and
kinematics on its route, its own footprint); the ``hazard`` among the obstacles is the one a trial asks about.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .driver_model import DriverParams
from .intention import Intention
from .sensing import SensorConfig
from .geometry import inset_polygon
from .roads import Building, Lane, Polyline, RoadNetwork, arc_points

# the scenarios shipped with cpod: inside an installed package (package data, pyproject.toml), else the source
# tree's scenarios/ folder
_PACKAGED = Path(__file__).resolve().parents[1] / "scenario_files"
SCENARIO_DIR = _PACKAGED if _PACKAGED.is_dir() else Path(__file__).resolve().parents[2] / "scenarios"
ROLES = ("ego", "iov", "obstacle")
KINDS = ("car", "pedestrian")  # what a road user is; a pedestrian walks its route on the same driver model
FOOTPRINT_M = {"car": (4.5, 1.8), "pedestrian": (0.5, 0.5)}  # default (length, width) of each kind [m]
ETA_SPEED_FLOOR_MPS = 0.5  # a timed start's or switch's reference vehicle counts as moving at least this fast
ID_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")
TYPO_CUTOFF = 0.8  # difflib's similarity above which an unknown key is named as a typo of a known one


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file, the field and the problem."""


class SchemaError(RuntimeError):
    """The loader asked for a key that :data:`SCHEMA` does not declare: a bug, never a user's mistake."""


# ------------------------------------------------------------------------------------------ the schema
# What a scenario file may hold, table by table: the loader reads every key through this table (a key it is
# not declared in raises SchemaError), and docs/scenarios.md is generated from it
# (python -m cpod_common.runner.scenario_reference --write; a test fails when that file is stale).
NUMBER, INTEGER, BOOL, STRING, ID, CHOICE, POINTS, PAIR, IDS, DIST, TABLE, TABLES = (
    "number", "integer", "boolean", "string", "id", "one of", "points", "pair", "list of ids", "distribution",
    "table", "array of tables")


@dataclass(frozen=True)
class Field:
    """One key of a scenario table. ``default`` None with ``required`` False: optional, no value when absent."""

    key: str
    kind: str
    meaning: str
    unit: str = ""
    default: Any = None
    required: bool = False
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    choices: tuple[str, ...] = ()
    min_len: int = 2  # points: at least this many
    table: str | None = None  # table, array of tables, distribution: the schema of the nested table
    default_text: str | None = None  # a default computed by the loader, in words


@dataclass(frozen=True)
class TableSpec:
    """A table of a scenario file (``path`` as in the loader's messages, arrays with ``[]``)."""

    path: str
    meaning: str
    fields: tuple[Field, ...] = ()
    owner: type | None = None  # the dataclass the table's keys are read into or validated by (its comments
    # document them), when its fields are not listed here

    def field(self, key: str) -> Field | None:
        return next((f for f in self.fields if f.key == key), None)


class _Table:
    """A TOML table being read against its :class:`TableSpec`: every getter checks the key's declared type and
    range; ``done`` rejects keys nobody asked for, naming the close match of a typo."""

    def __init__(self, file: str, path: str, data: Any, spec: "TableSpec"):
        self.file, self.path, self.spec = file, path, spec
        if not isinstance(data, dict):
            self.fail(f"expected a table, got {type(data).__name__}")
        self.data, self.seen = data, set()

    def fail(self, problem: str, key: str | None = None):
        where = f"{self.path}.{key}" if key and self.path else (key or self.path or "<top>")
        raise ScenarioError(f"{self.file}: {where}: {problem}")

    def declared(self, key: str, *kinds: str) -> Field:
        f = self.spec.field(key)
        if f is None or f.kind not in kinds:
            raise SchemaError(f"the loader reads {self.spec.path or '<top>'}.{key} as {'/'.join(kinds)}, but "
                              f"cpod_common.world.scenarios.SCHEMA declares it {'not at all' if f is None else f.kind}")
        return f

    def _typo(self, key: str, names) -> str | None:
        close = difflib.get_close_matches(key, list(names), n=1, cutoff=TYPO_CUTOFF)
        return close[0] if close else None

    def _get(self, f: Field, default):
        self.seen.add(f.key)
        if f.key not in self.data:
            if f.required:
                typo = self._typo(f.key, [k for k in self.data if self.spec.field(k) is None])
                if typo is not None:
                    self.fail(f"unknown key {typo!r}; did you mean {f.key!r}?")
                self.fail("missing required key", f.key)
            return default
        return self.data[f.key]

    def num(self, key, default=NotImplemented) -> float:
        f = self.declared(key, NUMBER)
        v = self._get(f, f.default if default is NotImplemented else default)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"expected a number, got {type(v).__name__} {v!r}", key)
        return self._in_range(float(v), f, key)

    def _in_range(self, v: float, f: Field, key: str, where: "_Table | None" = None) -> float:
        if not math.isfinite(v) or v < f.lo or v > f.hi or (f.lo_open and v == f.lo):
            lo_s = f"({f.lo}" if f.lo_open else f"[{f.lo}"
            (where or self).fail(f"{v} is out of range {lo_s}, {f.hi}]", key)
        return v

    def int_(self, key) -> int:
        f = self.declared(key, INTEGER)
        v = self._get(f, f.default)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(f"expected an integer, got {type(v).__name__} {v!r}", key)
        if v < f.lo or v > f.hi:
            self.fail(f"{v} is out of range [{f.lo:g}, {f.hi:g}]", key)
        return v

    def bool_(self, key) -> bool:
        f = self.declared(key, BOOL)
        v = self._get(f, f.default)
        if v is not None and not isinstance(v, bool):
            self.fail(f"expected true or false, got {type(v).__name__} {v!r}", key)
        return v

    def str_(self, key, default=NotImplemented) -> str:
        f = self.declared(key, STRING, ID, CHOICE)
        v = self._get(f, f.default if default is NotImplemented else default)
        if v is None:
            return v
        if not isinstance(v, str):
            self.fail(f"expected a string, got {type(v).__name__} {v!r}", key)
        if f.kind == CHOICE and v not in f.choices:
            self.fail(f"{v!r} is not one of {', '.join(f.choices)}", key)
        if f.kind == ID and (not v or len(v) > 64 or not set(v) <= ID_CHARS):
            self.fail(f"{v!r} is not an id (1-64 characters of letters, digits, '_', '-', '.')", key)
        return v

    def ids(self, key) -> list[str]:
        f = self.declared(key, IDS)
        v = self._get(f, f.default)
        if not isinstance(v, list) or not v or not all(isinstance(x, str) for x in v):
            self.fail("expected a non-empty list of ids", key)
        return v

    def points(self, key) -> np.ndarray | None:
        f = self.declared(key, POINTS)
        v = self._get(f, None)
        if v is None:
            return None
        if not isinstance(v, list) or len(v) < f.min_len:
            self.fail(f"expected a list of at least {f.min_len} [x, y] points", key)
        for i, p in enumerate(v):
            if (not isinstance(p, list) or len(p) != 2
                    or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in p)):
                self.fail(f"point {i} is not a pair of finite numbers: {p!r}", key)
        return np.array(v, dtype=float)

    def pair(self, key) -> tuple[float, float]:
        f = self.declared(key, PAIR)
        v = self._get(f, None)
        if (not isinstance(v, list) or len(v) != 2
                or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in v)):
            self.fail(f"expected [low, high], got {v!r}" if f.key == "uniform" else f"expected [x, y], got {v!r}", key)
        return float(v[0]), float(v[1])

    def table(self, key) -> "_Table | None":
        f = self.declared(key, TABLE)
        v = self._get(f, None)
        return None if v is None else _Table(self.file, f"{self.path}.{key}" if self.path else key, v, SCHEMA[f.table])

    def tables(self, key) -> list["_Table"]:
        f = self.declared(key, TABLES)
        v = self._get(f, [])
        if not isinstance(v, list):
            self.fail("expected an array of tables ([[...]])", key)
        return [_Table(self.file, f"{self.path + '.' if self.path else ''}{key}[{i}]", t, SCHEMA[f.table])
                for i, t in enumerate(v)]

    def dist(self, key) -> "Distribution | None":
        """A number (fixed) or a table ``{uniform = [a, b]}``, within the key's declared range."""
        f = self.declared(key, DIST)
        v = self._get(f, None)
        if v is None:
            return v
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            x = self._in_range(float(v), f, key)
            return Distribution(x, x)
        if isinstance(v, bool) or not isinstance(v, dict):
            self.fail(f"expected a number or {{uniform = [low, high]}}, got {type(v).__name__} {v!r}", key)
        t = _Table(self.file, f"{self.path}.{key}" if self.path else key, v, SCHEMA[f.table])
        a, b = t.pair("uniform")
        t.done()
        for val in (a, b):
            self._in_range(val, f, "uniform", where=t)
        if b < a:
            t.fail(f"the upper bound {b} is below the lower bound {a}", "uniform")
        return Distribution(a, b)

    def keys_of(self, names) -> dict[str, float]:
        """The numbers given for any of ``names`` (an owner dataclass's fields), each checked as declared."""
        return {k: self.num(k) for k in names if k in self.data}

    def done(self):
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            typo = self._typo(unknown[0], [f.key for f in self.spec.fields])
            self.fail(f"unknown key {unknown[0]!r}" + (f"; did you mean {typo!r}?" if typo else "")
                      + (f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""))


@dataclass(frozen=True)
class Distribution:
    """Uniform on ``[low, high]``; a fixed value when both are equal. Always consumes one draw."""

    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        u = rng.random()
        return float(self.low + u * (self.high - self.low))


@dataclass(frozen=True)
class StartSpec:
    """How a vehicle's initial arc length is drawn: absolute, behind/ahead of another, or timed to a zone."""

    s: Distribution | None = None  # absolute arc length along its route [m]
    ahead_of: str | None = None  # a vehicle drawn earlier; gap is bumper to bumper [m]
    gap: Distribution | None = None
    arrive_with: str | None = None  # reach the shared conflict zone this long after that vehicle [s]
    eta_offset: Distribution | None = None


@dataclass(frozen=True)
class VehicleSpec:
    id: str
    role: str
    route: str
    connected: bool
    length: float  # [m]
    width: float  # [m]
    start: StartSpec
    speed: Distribution  # initial speed [m/s]
    intentions: tuple[float, float, float, float]  # prior probability of each Intention at draw time
    switch_time: Distribution | None = None  # when the intention changes mid-run [s]; from switch_after's ETA
    switch_to: Intention | None = None
    switch_after: str | None = None  # a vehicle drawn earlier: switch_time counts from its ETA at the shared zone
    switch_duration: Distribution | None = None  # how long switch_to lasts [s]; None: for good
    kind: str = "car"  # one of KINDS
    hazard: bool = False  # the road user the trial's question is about (the loader's default: an obstacle)


@dataclass(frozen=True)
class TrafficSpec:
    """A ``[[traffic]]`` entry: the unseen vehicles the ego may assume on ``lane`` (the prior of its occluded-
    traffic hypotheses, ``[planner] occlusion = "hypotheses"``; :mod:`cpod_common.planning.occluded_traffic`)."""

    lane: str
    density_per_km: float  # a Poisson stream of this many vehicles per km of lane [1/km]
    intentions: tuple[float, float, float, float]  # each one's intention, weights over Intention (normalised)
    kind: str = "car"  # what road users they are (KINDS)


@dataclass(frozen=True)
class SimSpec:
    dt: float = 0.1  # physics tick [s]
    decision_period: float = 0.5  # ego decision period [s] (2 Hz, paper §V-A)
    max_time: float = 40.0  # a trial ends after this much simulated time [s]
    goal_margin: float = 5.0  # the ego's goal is this far before its route's end [m]
    # a trial ends as ``resolved`` once the ego has stood still behind a stopped IOV this long; None: never [s]
    resolve_standstill: float | None = None


@dataclass(frozen=True)
class LinkSpec:
    """The V2V link model applied by the bridge. Loss and delay are zero by default, as in the paper."""

    range_m: float = 300.0
    loss: float = 0.0  # probability a map is lost
    delay_ms: float = 0.0
    bandwidth_kbps: float = 6000.0
    max_map_age_s: float = 0.5  # a receiver drops a V2V map older than this when it is due (stale) [s]
    # a connected vehicle sends its map on ticks this far apart (from tick 0) while it is wanted; None: at the
    # decision period, the rate at which the ego reads maps, so that no metered byte goes unused [s]
    map_period_s: float | None = None


@dataclass(frozen=True)
class VehicleInit:
    id: str
    s: float  # [m] along its route
    speed: float  # [m/s]
    intention: Intention
    switch_time: float | None = None  # [s] from the start
    switch_to: Intention | None = None
    switch_until: float | None = None  # [s] from the start: back to ``intention`` from then on; None: for good

    def intention_at(self, t: float) -> Intention:
        """The intention in force at simulated time ``t`` [s]: ``switch_to`` from ``switch_time`` until
        ``switch_until`` (for good when None), else the drawn ``intention``."""
        if (self.switch_time is not None and t >= self.switch_time
                and (self.switch_until is None or t < self.switch_until)):
            return self.switch_to
        return self.intention


@dataclass(frozen=True)
class Trial:
    """One drawn situation of a scenario."""

    seed: int
    vehicles: dict[str, VehicleInit]


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path
    description: str
    sim: SimSpec
    sensor: SensorConfig
    link: LinkSpec
    network: RoadNetwork
    vehicles: tuple[VehicleSpec, ...]
    driver: DriverParams
    planner: dict = field(default_factory=dict)  # read by the planner's own config
    traffic: tuple[TrafficSpec, ...] = ()  # unseen traffic the ego may assume, per lane

    def vehicle(self, vid: str) -> VehicleSpec:
        for v in self.vehicles:
            if v.id == vid:
                return v
        raise KeyError(vid)

    @property
    def map_every(self) -> int:
        """Ticks between two V2V maps of a connected vehicle (``[v2v] map_period_s``): a map goes out on ticks
        that are multiples of it."""
        return max(1, round(self.link.map_period_s / self.sim.dt))

    @property
    def ego(self) -> VehicleSpec:
        return next(v for v in self.vehicles if v.role == "ego")

    def draw(self, seed: int) -> Trial:
        """Draw one trial. Vehicles are drawn in file order, each with a fixed number of draws."""
        rng = np.random.default_rng(seed)
        out: dict[str, VehicleInit] = {}
        for spec in self.vehicles:
            route = self.network.routes[spec.route]
            speed = spec.speed.draw(rng)
            intention = Intention(int(rng.choice(4, p=np.array(spec.intentions))))
            st = spec.start
            if st.ahead_of is not None:
                ref = out[st.ahead_of]
                s = ref.s + st.gap.draw(rng) + 0.5 * (spec.length + self.vehicle(st.ahead_of).length)
            elif st.arrive_with is not None:
                my_enter = self._zone(self.vehicle(st.arrive_with).route, spec.route).on(spec.route)[0]
                eta = self.eta_at_zone(st.arrive_with, spec.route, out) + st.eta_offset.draw(rng)
                s = my_enter - speed * max(eta, 0.0)
            else:
                s = st.s.draw(rng)
            # the switch's draws come last, and each only when its key is given: a file without them draws
            # exactly what it drew before they existed
            switch = spec.switch_time.draw(rng) if spec.switch_time is not None else None
            if switch is not None and spec.switch_after is not None:
                switch = self.eta_at_zone(spec.switch_after, spec.route, out) + switch
            until = switch + spec.switch_duration.draw(rng) if spec.switch_duration is not None else None
            out[spec.id] = VehicleInit(spec.id, float(np.clip(s, 0.0, route.length)), speed, intention,
                                       switch, spec.switch_to if switch is not None else None, until)
        return Trial(seed, out)

    def eta_at_zone(self, ref_id: str, route: str, drawn: dict[str, VehicleInit]) -> float:
        """When [s] vehicle ``ref_id``, at its ``drawn`` start and speed, reaches (its front at the entry of) the
        conflict zone its route shares with ``route``; never negative (already in or past it: 0)."""
        ref, ref_route = drawn[ref_id], self.vehicle(ref_id).route
        enter = self._zone(ref_route, route).on(ref_route)[0]
        return max(enter - ref.s, 0.0) / max(ref.speed, ETA_SPEED_FLOOR_MPS)

    def _zone(self, route_a: str, route_b: str):
        zone = shared_zone(self.network, route_a, route_b)
        if zone is None:
            raise ScenarioError(f"{self.path}: routes {route_a!r} and {route_b!r} share no conflict zone")
        return zone


def shared_zone(network: RoadNetwork, route_a: str, route_b: str):
    """The first conflict zone two routes share, or None."""
    return next((z for z in network.conflicts if {z.route_a, z.route_b} == {route_a, route_b}), None)


_SIM, _SENSOR, _LINK = SimSpec(), SensorConfig(), LinkSpec()
_DIST = "distribution"  # the schema of {uniform = [low, high]}

SCHEMA: dict[str, TableSpec] = {spec.path: spec for spec in (
    TableSpec("", "The top level of a scenario file.", (
        Field("name", ID, "the scenario's name, as `cpod scenarios` lists it and `--scenario` takes it",
              default_text="the file's name without .toml"),
        Field("description", STRING, "one line on what the scenario tests", default=""),
        Field("sim", TABLE, "the clock and the length of a trial", table="sim"),
        Field("sensor", TABLE, "every vehicle's on-board sensor", table="sensor"),
        Field("v2v", TABLE, "the V2V link the bridge emulates", table="v2v"),
        Field("driver", TABLE, "the driver model's constants (every vehicle on the driver model)", table="driver"),
        Field("planner", TABLE, "the ego's DESPOT planner and its CPoD model", table="planner"),
        Field("lanes", TABLES, "the lanes: centrelines with speed limits", required=True, table="lanes[]"),
        Field("routes", TABLES, "the routes: lanes in driving order", required=True, table="routes[]"),
        Field("buildings", TABLES, "static occluders, in the way of every sensor", table="buildings[]"),
        Field("traffic", TABLES, "unseen traffic the ego may assume, per lane (the prior of its occluded-traffic "
                                 "hypotheses, [planner] occlusion = \"hypotheses\")", table="traffic[]"),
        Field("vehicles", TABLES, "the vehicles, drawn in file order; exactly one has role \"ego\"", required=True,
              table="vehicles[]"),
    )),
    TableSpec("sim", "The simulation clock (paper §V-A: decisions at 2 Hz).", (
        Field("dt_s", NUMBER, "the physics tick", "s", _SIM.dt, lo=0.001, hi=1.0),
        Field("decision_period_s", NUMBER, "the ego's decision period; a whole number of ticks", "s",
              _SIM.decision_period, lo=0.001, hi=10.0),
        Field("max_time_s", NUMBER, "a trial ends after this much simulated time (end reason time_limit)", "s",
              _SIM.max_time, lo=0.1, hi=3600.0),
        Field("goal_margin_m", NUMBER, "the ego's goal lies this far before the end of its route (end reason goal)",
              "m", _SIM.goal_margin, lo=0.0, hi=1000.0),
        Field("resolve_standstill_s", NUMBER, "a trial ends as resolved once the ego has stood still behind a "
                                              "stopped IOV this long (end reason resolved)", "s", lo=0.0, hi=3600.0,
              lo_open=True, default_text="never"),
    )),
    TableSpec("sensor", "Every vehicle's on-board sensor (fused lidar and camera): range, field of view, noise. "
                        "Buildings and other vehicles occlude it.", (
        Field("range_m", NUMBER, "detection range, centre to centre", "m", _SENSOR.range_m, lo=0.0, hi=1000.0,
              lo_open=True),
        Field("fov_deg", NUMBER, "field of view, centred on the heading; 360 sees all around", "deg", 360.0, lo=0.0,
              hi=360.0, lo_open=True),
        Field("sigma_xy_m", NUMBER, "position noise, standard deviation per axis", "m", _SENSOR.sigma_xy, lo=0.0,
              hi=10.0),
        Field("sigma_heading_rad", NUMBER, "heading noise, standard deviation", "rad", _SENSOR.sigma_heading, lo=0.0,
              hi=1.0),
        Field("sigma_speed_mps", NUMBER, "speed noise, standard deviation", "m/s", _SENSOR.sigma_speed, lo=0.0,
              hi=10.0),
    )),
    TableSpec("v2v", "The V2V link model the bridge applies to every link (loss and delay zero, as in the paper).", (
        Field("range_m", NUMBER, "a map travels only between vehicles this close", "m", _LINK.range_m, lo=0.0,
              hi=1e5),
        Field("loss", NUMBER, "the probability that a map is lost", "", _LINK.loss, lo=0.0, hi=1.0),
        Field("delay_ms", NUMBER, "the delay of every delivered map", "ms", _LINK.delay_ms, lo=0.0, hi=60000.0),
        Field("bandwidth_kbps", NUMBER, "the link's bandwidth; a map waits for its bytes to pass", "kbit/s",
              _LINK.bandwidth_kbps, lo=0.0, hi=1e7, lo_open=True),
        Field("max_map_age_s", NUMBER, "a receiver drops a map older than this when it is due (stale)", "s",
              _LINK.max_map_age_s, lo=0.0, hi=3600.0),
        Field("map_period_s", NUMBER, "a connected vehicle sends its map on ticks this far apart while it is "
                                      "wanted; a whole number of ticks", "s", lo=0.0, hi=3600.0, lo_open=True,
              default_text="[sim] decision_period_s, the rate the ego reads maps"),
    )),
    TableSpec("driver", "The driver model of every vehicle that drives on it (the obstacle vehicles, the IOV, and "
                        "the ego in mode driver): its speed target by intention, IDM gap keeping, giving way.",
              tuple(Field(k, NUMBER, "", default=getattr(DriverParams(), k), lo=0.0, hi=1e4)
                    for k in DriverParams.__dataclass_fields__), owner=DriverParams),
    TableSpec("planner", "The ego's planner (modes cpod, cpwo, cpw, rule, periodic): DESPOT's budget, the CPoD model "
                         "([planner.model]) and the belief tracker ([planner.belief]). The planner validates these "
                         "keys itself.", owner=None),
    TableSpec("lanes[]", "A lane: a centreline given as points or as an arc, with its speed limit.", (
        Field("id", ID, "the lane's id, for routes", required=True),
        Field("points", POINTS, "the centreline, in driving order (give points or arc)", "m"),
        Field("arc", TABLE, "the centreline as a circular arc (give points or arc)", table="lanes[].arc"),
        Field("speed_limit_mps", NUMBER, "the speed limit; the road context's v_ref and every speed target follow "
                                         "it", "m/s", required=True, lo=0.0, hi=70.0, lo_open=True),
        Field("priority", INTEGER, "right of way at conflict zones: the lower priority gives way", "", 0, lo=0, hi=100),
        Field("width_m", NUMBER, "the lane's width (drawn; and what counts as on the lane)", "m", 3.5, lo=0.5,
              hi=10.0),
    )),
    TableSpec("lanes[].arc", "A circular arc from start_deg to end_deg: counter-clockwise when end_deg is the "
                             "larger, clockwise when it is the smaller.", (
        Field("center", PAIR, "the arc's centre [x, y]", "m", required=True),
        Field("radius_m", NUMBER, "its radius", "m", required=True, lo=0.1, hi=1e4),
        Field("start_deg", NUMBER, "the angle it starts at, from the x axis", "deg", required=True),
        Field("end_deg", NUMBER, "the angle it ends at", "deg", required=True),
    )),
    TableSpec("traffic[]", "The vehicles the ego may assume on a lane it cannot see (docs/occlusion.md): a "
                           "Poisson stream, thinned where the ego, or the IOV through its map, has looked.", (
        Field("lane", STRING, "the id of the lane (one entry per lane)", required=True),
        Field("density_per_km", NUMBER, "how many vehicles per km of lane, on average", "1/km", required=True,
              lo=0.0, hi=1000.0),
        Field("intention", TABLE, "each assumed vehicle's intention prior (default: NORMAL); its keys are those of "
                                  "a vehicle's", table="vehicles[].intention"),
        Field("kind", CHOICE, "what road users they are (a pedestrian changes its mind at [planner.model] "
                              "pedestrian_switch)", default="car", choices=KINDS),
    )),
    TableSpec("routes[]", "A route: lanes in driving order; two routes that cross or merge share a conflict zone.", (
        Field("id", ID, "the route's id, for vehicles", required=True),
        Field("lanes", IDS, "lane ids in driving order", required=True),
    )),
    TableSpec("buildings[]", "A building: a polygon that hides what is behind it from every sensor.", (
        Field("id", ID, "the building's id", required=True),
        Field("polygon", POINTS, "its outline, at least three [x, y] corners", "m", required=True, min_len=3),
        Field("setback_m", NUMBER, "every wall stands this much further back, inside the outline (negative: further "
                                   "out), corners mitred: how far the building stands from the streets it hides",
              "m", 0.0, lo=-100.0, hi=100.0),
    )),
    TableSpec("vehicles[]", "A vehicle. Its start, speed and intention are drawn per trial from the seed, in file "
                            "order.", (
        Field("id", ID, "the vehicle's id (its process is `cpod-iov --vehicle ID`, the ego's is cpod-ego)",
              required=True),
        Field("role", CHOICE, "ego (plans), iov (the leader whose map the ego may buy) or obstacle", required=True,
              choices=ROLES),
        Field("route", STRING, "the id of the route it drives", required=True),
        Field("kind", CHOICE, "what road user it is: a car, or a pedestrian (an obstacle only), who walks its route "
                              "(a lane across the road, a crosswalk, with the walking speed as its speed limit) on "
                              "the same driver model", default="car", choices=KINDS),
        Field("hazard", BOOL, "it is the road user the trial's question is about: the situation audit and the hazard "
                              "metrics follow it; only an obstacle can be one (scenery, such as a parked van that "
                              "hides a pedestrian, is an obstacle with hazard = false)",
              default_text="true for role obstacle, false otherwise"),
        Field("connected", BOOL, "it has V2V: it signs and sends its sensing map when someone listens", default=False),
        Field("length_m", NUMBER, "its length (its footprint: what it hides, what it collides with)", "m", lo=0.5,
              hi=30.0, default_text=f"`{FOOTPRINT_M['car'][0]:g}` for a car, `{FOOTPRINT_M['pedestrian'][0]:g}` "
                                    f"for a pedestrian"),
        Field("width_m", NUMBER, "its width", "m", lo=0.5, hi=5.0,
              default_text=f"`{FOOTPRINT_M['car'][1]:g}` for a car, `{FOOTPRINT_M['pedestrian'][1]:g}` for a "
                           f"pedestrian"),
        Field("start", TABLE, "where it starts: one of s_m, ahead_of (with gap_m) or arrive_with (with eta_offset_s)",
              required=True, table="vehicles[].start"),
        Field("speed_mps", DIST, "its starting speed, drawn once per trial. From then on its driver sets the speed: "
                                 "the target of its intention (NORMAL: the lane's speed limit; HESITATING: half of it; "
                                 "AGGRESSIVE: 1.5 times it; STOPPING: 0) within the driver's acceleration limits, "
                                 "slower behind a vehicle (IDM) or before giving way; the ego under a planner mode "
                                 "moves by the planner's ACCELERATE/DECELERATE/CONSTANT under the same speed limits",
              "m/s", required=True, lo=0.0, hi=70.0, table=_DIST),
        Field("intention", TABLE, "the prior of its intention at draw time (default: always NORMAL)",
              table="vehicles[].intention"),
        Field("switch", TABLE, "an intention change mid-run (the single lane's front vehicle stops), for good or "
                               "for a while", table="vehicles[].switch"),
    )),
    TableSpec("vehicles[].start", "Where a vehicle starts along its route: give exactly one of s_m, ahead_of or "
                                  "arrive_with.", (
        Field("s_m", DIST, "its arc length along its route", "m", lo=0.0, hi=1e5, table=_DIST),
        Field("ahead_of", STRING, "start this gap ahead of a vehicle listed earlier", ""),
        Field("gap_m", DIST, "with ahead_of: the gap, bumper to bumper", "m", lo=0.0, hi=1e4, table=_DIST),
        Field("arrive_with", STRING, "reach the conflict zone shared with a vehicle listed earlier when it does", ""),
        Field("eta_offset_s", DIST, "with arrive_with: arrive this much later (earlier when negative)", "s", lo=-60,
              hi=60, table=_DIST),
    )),
    TableSpec("vehicles[].intention", "Relative weights of the four intentions (paper Table I); they are normalised.",
              tuple(Field(i.name, NUMBER, f"the weight of {i.name}", "", 0.0, lo=0.0, hi=1e9) for i in Intention)),
    TableSpec("vehicles[].switch", "The intention changes once, mid-run: for good, or for duration_s and then back "
                                   "to the drawn one. duration_s takes its draw only when given, after all the "
                                   "vehicle's other draws, so that adding it changes no other draw; after takes none.", (
        Field("at_s", DIST, "when: from the start, or with after from that vehicle's arrival", "s", required=True,
              lo=0.0, hi=3600.0, table=_DIST),
        Field("to", CHOICE, "the new intention", required=True, choices=tuple(i.name for i in Intention)),
        Field("after", STRING, "at_s counts from when this vehicle (listed earlier), at its drawn start and speed, "
                               "reaches the conflict zone it shares with this one's route (its ETA as arrive_with "
                               "reckons it)", default_text="from the start"),
        Field("duration_s", DIST, "how long the new intention lasts; then the drawn intention again", "s", lo=0.0,
              hi=3600.0, table=_DIST, default_text="for good"),
    )),
    TableSpec(_DIST, "A number is a fixed value; a table `{uniform = [low, high]}` draws uniformly per trial. "
                     "Either takes one draw of the trial's stream, so fixing a value changes no other draw.", (
        Field("uniform", PAIR, "[low, high], each within the key's range", required=True),
    )),
)}


def available() -> dict[str, Path]:
    """Scenario name → file, from the project's ``scenarios/`` and ``$CPOD_SCENARIO_PATH`` (colon-separated)."""
    dirs = [SCENARIO_DIR] + [Path(p) for p in os.environ.get("CPOD_SCENARIO_PATH", "").split(os.pathsep) if p]
    found = {}
    for d in dirs:
        for f in sorted(d.glob("*.toml")) if d.is_dir() else ():
            found.setdefault(f.stem, f)
    return found


def resolve(name_or_path: str | os.PathLike) -> Path:
    """A scenario name (see :func:`available`) or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or os.sep in str(name_or_path):
        if not p.is_file():
            raise ScenarioError(f"{p}: no such scenario file")
        return p
    names = available()
    if str(name_or_path) not in names:
        raise ScenarioError(f"unknown scenario {str(name_or_path)!r}; available: {', '.join(sorted(names)) or 'none'}")
    return names[str(name_or_path)]


def load(name_or_path: str | os.PathLike) -> Scenario:
    """Load and validate a scenario; raises :class:`ScenarioError` naming the file and the field at fault."""
    path = resolve(name_or_path)
    return from_data(read_toml(path), path)


def read_toml(path: Path) -> dict:
    """A scenario file's TOML as it is, unchecked; ScenarioError when it is no TOML or cannot be read."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{path}: cannot read: {e}") from None


def from_data(raw: dict, path: Path) -> Scenario:
    """The scenario of a file's TOML ``raw`` (read from ``path``, or changed since: a sweep's grid point),
    checked key by key as :func:`load` checks a file; ``path`` names it in the errors."""
    path = Path(path)
    file = str(path)
    top = _Table(file, "", raw, SCHEMA[""])
    name = top.str_("name", default=path.stem)
    description = top.str_("description")

    sim = SimSpec()
    if (t := top.table("sim")) is not None:
        sim = SimSpec(
            dt=t.num("dt_s"),
            decision_period=t.num("decision_period_s"),
            max_time=t.num("max_time_s"),
            goal_margin=t.num("goal_margin_m"),
            resolve_standstill=t.num("resolve_standstill_s"),
        )
        t.done()
        _whole_ticks(t, "decision_period_s", sim.decision_period, sim.dt)

    sensor = SensorConfig()
    if (t := top.table("sensor")) is not None:
        sensor = SensorConfig(
            range_m=t.num("range_m"),
            fov_rad=math.radians(t.num("fov_deg")),
            sigma_xy=t.num("sigma_xy_m"),
            sigma_heading=t.num("sigma_heading_rad"),
            sigma_speed=t.num("sigma_speed_mps"),
        )
        t.done()

    link = LinkSpec()
    if (t := top.table("v2v")) is not None:
        link = LinkSpec(
            range_m=t.num("range_m"),
            loss=t.num("loss"),
            delay_ms=t.num("delay_ms"),
            bandwidth_kbps=t.num("bandwidth_kbps"),
            max_map_age_s=t.num("max_map_age_s"),
            map_period_s=t.num("map_period_s"),
        )
        t.done()
        if link.map_period_s is not None:
            _whole_ticks(t, "map_period_s", link.map_period_s, sim.dt)
    if link.map_period_s is None:
        link = dataclasses.replace(link, map_period_s=sim.decision_period)

    driver = DriverParams()
    if (t := top.table("driver")) is not None:
        kw = t.keys_of(DriverParams.__dataclass_fields__)
        t.done()
        driver = DriverParams(**kw)

    planner = {}
    if (t := top.table("planner")) is not None:
        # data here: the planner's config owns those keys and checks them (cpod_common.planning.planner_config)
        planner = dict(t.data)
        t.seen |= set(t.data)

    lanes = []
    for t in top.tables("lanes"):
        lid = t.str_("id")
        pts = t.points("points")
        if (arc := t.table("arc")) is not None:
            center = arc.pair("center")
            apts = arc_points(center, arc.num("radius_m"), arc.num("start_deg"), arc.num("end_deg"))
            arc.done()
            if pts is not None:
                t.fail("give either points or arc, not both")
            pts = apts
        if pts is None:
            t.fail("missing required key 'points' (or 'arc')")
        lanes.append(Lane(lid, Polyline(pts), t.num("speed_limit_mps"), t.int_("priority"), t.num("width_m")))
        t.done()
    lane_ids = [lane.id for lane in lanes]
    _unique(top, "lanes", lane_ids)

    traffic = []
    for t in top.tables("traffic"):
        lane = t.str_("lane")
        if lane not in lane_ids:
            t.fail(f"unknown lane {lane!r}", "lane")
        density = t.num("density_per_km")
        traffic.append(TrafficSpec(lane, density, _intentions(t), t.str_("kind")))
        t.done()
    _unique(top, "traffic", [x.lane for x in traffic])

    routes: dict[str, list[str]] = {}
    for t in top.tables("routes"):
        rid = t.str_("id")
        seq = t.ids("lanes")
        for x in seq:
            if x not in lane_ids:
                t.fail(f"unknown lane {x!r}", "lanes")
        if rid in routes:
            t.fail(f"duplicate route id {rid!r}", "id")
        routes[rid] = seq
        t.done()

    buildings = []
    for t in top.tables("buildings"):
        bid = t.str_("id")
        polygon, setback = t.points("polygon"), t.num("setback_m")
        if setback != 0.0:  # at the default the polygon stays exactly as written
            try:
                polygon = inset_polygon(polygon, setback)
            except ValueError as e:
                t.fail(str(e), "setback_m")
        buildings.append(Building(bid, polygon))
        t.done()

    try:
        network = RoadNetwork.build(lanes, routes, buildings)
    except ValueError as e:
        raise ScenarioError(f"{file}: routes: {e}") from None

    vehicles = []
    for t in top.tables("vehicles"):
        vid = t.str_("id")
        role = t.str_("role")
        route = t.str_("route")
        if route not in routes:
            t.fail(f"unknown route {route!r}", "route")
        kind = t.str_("kind")
        if kind != "car" and role != "obstacle":
            t.fail(f"a {kind} can only be an obstacle, not role {role!r}", "kind")
        hazard = t.bool_("hazard")
        if hazard is None:
            hazard = role == "obstacle"
        elif hazard and role != "obstacle":
            t.fail(f"only an obstacle can be the hazard, not role {role!r}", "hazard")
        earlier = {v.id: v.route for v in vehicles}
        start = _start(t.table("start"), list(earlier))
        if start.arrive_with is not None and shared_zone(network, earlier[start.arrive_with], route) is None:
            t.fail(f"{start.arrive_with!r} drives a route that shares no conflict zone with route {route!r}",
                   "start.arrive_with")
        intentions = _intentions(t)
        switch = _switch(t.table("switch"), route, earlier, network)
        length, width = FOOTPRINT_M[kind]
        vehicles.append(VehicleSpec(
            vid, role, route, t.bool_("connected"), t.num("length_m", length), t.num("width_m", width),
            start, t.dist("speed_mps"), intentions, *switch, kind=kind, hazard=hazard))
        t.done()
    _unique(top, "vehicles", [v.id for v in vehicles])
    if [v.role for v in vehicles].count("ego") != 1:
        top.fail("exactly one vehicle must have role = \"ego\"", "vehicles")
    top.done()
    return Scenario(name, path, description, sim, sensor, link, network, tuple(vehicles), driver, planner,
                    tuple(traffic))


def _intentions(t: _Table) -> tuple[float, float, float, float]:
    """An optional ``intention = { NAME = weight, ... }`` table, normalised; NORMAL when absent."""
    if (it := t.table("intention")) is None:
        return (0.0, 0.0, 1.0, 0.0)
    w = [it.num(i.name) for i in Intention]
    it.done()
    if sum(w) <= 0:
        it.fail("the intention weights sum to zero")
    return tuple(x / sum(w) for x in w)


def _start(t: _Table, earlier: list[str]) -> StartSpec:
    s = t.dist("s_m")
    ahead_of = t.str_("ahead_of")
    arrive_with = t.str_("arrive_with")
    for key, ref in (("ahead_of", ahead_of), ("arrive_with", arrive_with)):
        if ref is not None and ref not in earlier:
            t.fail(f"{ref!r} is not a vehicle listed earlier in the file", key)
    spec = StartSpec(s, ahead_of, t.dist("gap_m"), arrive_with, t.dist("eta_offset_s"))
    t.done()
    given = [x is not None for x in (s, ahead_of, arrive_with)]
    if sum(given) != 1:
        t.fail("give exactly one of s_m, ahead_of (with gap_m) or arrive_with (with eta_offset_s)")
    if ahead_of is not None and spec.gap is None:
        t.fail("missing required key 'gap_m' for ahead_of")
    if arrive_with is not None and spec.eta_offset is None:
        t.fail("missing required key 'eta_offset_s' for arrive_with")
    return spec


def _switch(sw: _Table | None, route: str, earlier: dict[str, str], network: RoadNetwork) -> tuple:
    """A vehicle's optional ``switch`` table: (switch_time, switch_to, switch_after, switch_duration) of
    :class:`VehicleSpec`; ``earlier`` maps each vehicle listed before it to its route."""
    if sw is None:
        return None, None, None, None
    at, to, after, duration = sw.dist("at_s"), Intention[sw.str_("to")], sw.str_("after"), sw.dist("duration_s")
    sw.done()
    if after is not None:
        if after not in earlier:
            sw.fail(f"{after!r} is not a vehicle listed earlier in the file", "after")
        if shared_zone(network, earlier[after], route) is None:
            sw.fail(f"{after!r} drives a route that shares no conflict zone with route {route!r}", "after")
    return at, to, after, duration


def _whole_ticks(t: _Table, key: str, period: float, dt: float) -> None:
    ratio = period / dt
    if abs(ratio - round(ratio)) > 1e-6:
        t.fail(f"{key} ({period}) is not a whole number of ticks of [sim] dt_s ({dt})")


def _unique(top: _Table, key: str, ids: list[str]):
    seen = set()
    for i in ids:
        if i in seen:
            top.fail(f"duplicate id {i!r}", key)
        seen.add(i)
