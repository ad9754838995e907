"""Scenarios as TOML files: road geometry, vehicles, and the per-trial distributions that a seed draws from.

A scenario file is plain TOML (see ``scenarios/t_junction.toml`` for a commented example). The loader is
strict: an unknown key, a wrong type or an out-of-range value raises :class:`ScenarioError`, whose message
names the file, the field and the problem. ``Scenario.draw(seed)`` gives one :class:`Trial`: the intentions,
initial positions and speeds of every vehicle, drawn in file order from ``numpy.random.default_rng(seed)``.
"""

from __future__ import annotations

import dataclasses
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
from .roads import Building, Lane, Polyline, RoadNetwork, arc_points

# the scenarios shipped with cpod: inside an installed package (package data, pyproject.toml), else the source
# tree's scenarios/ folder
_PACKAGED = Path(__file__).resolve().parent / "scenario_files"
SCENARIO_DIR = _PACKAGED if _PACKAGED.is_dir() else Path(__file__).resolve().parent.parent / "scenarios"
ROLES = ("ego", "iov", "obstacle")
ID_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.")


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message names the file, the field and the problem."""


class _Table:
    """A TOML table being read: every getter checks type and range; ``done`` rejects keys nobody asked for."""

    def __init__(self, file: str, path: str, data: Any):
        self.file, self.path = file, path
        if not isinstance(data, dict):
            self.fail(f"expected a table, got {type(data).__name__}")
        self.data, self.seen = data, set()

    def fail(self, problem: str, key: str | None = None):
        where = f"{self.path}.{key}" if key and self.path else (key or self.path or "<top>")
        raise ScenarioError(f"{self.file}: {where}: {problem}")

    def _get(self, key, default, required):
        self.seen.add(key)
        if key not in self.data:
            if required:
                self.fail("missing required key", key)
            return default
        return self.data[key]

    def num(self, key, default=None, lo=-math.inf, hi=math.inf, required=False, lo_open=False) -> float:
        v = self._get(key, default, required)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"expected a number, got {type(v).__name__} {v!r}", key)
        v = float(v)
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
            lo_s = f"({lo}" if lo_open else f"[{lo}"
            self.fail(f"{v} is out of range {lo_s}, {hi}]", key)
        return v

    def int_(self, key, default=None, lo=-(2**62), hi=2**62, required=False) -> int:
        v = self._get(key, default, required)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(f"expected an integer, got {type(v).__name__} {v!r}", key)
        if v < lo or v > hi:
            self.fail(f"{v} is out of range [{lo}, {hi}]", key)
        return v

    def bool_(self, key, default=None, required=False) -> bool:
        v = self._get(key, default, required)
        if v is not None and not isinstance(v, bool):
            self.fail(f"expected true or false, got {type(v).__name__} {v!r}", key)
        return v

    def str_(self, key, default=None, required=False, choices=None, ident=False) -> str:
        v = self._get(key, default, required)
        if v is None:
            return v
        if not isinstance(v, str):
            self.fail(f"expected a string, got {type(v).__name__} {v!r}", key)
        if choices is not None and v not in choices:
            self.fail(f"{v!r} is not one of {', '.join(choices)}", key)
        if ident and (not v or len(v) > 64 or not set(v) <= ID_CHARS):
            self.fail(f"{v!r} is not an id (1-64 characters of letters, digits, '_', '-', '.')", key)
        return v

    def points(self, key, required=False, min_len=2) -> np.ndarray | None:
        v = self._get(key, None, required)
        if v is None:
            return None
        if not isinstance(v, list) or len(v) < min_len:
            self.fail(f"expected a list of at least {min_len} [x, y] points", key)
        for i, p in enumerate(v):
            if (not isinstance(p, list) or len(p) != 2
                    or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in p)):
                self.fail(f"point {i} is not a pair of finite numbers: {p!r}", key)
        return np.array(v, dtype=float)

    def table(self, key, required=False) -> "_Table | None":
        v = self._get(key, None, required)
        return None if v is None else _Table(self.file, f"{self.path}.{key}" if self.path else key, v)

    def tables(self, key, required=False) -> list["_Table"]:
        v = self._get(key, [], required)
        if not isinstance(v, list):
            self.fail("expected an array of tables ([[...]])", key)
        return [_Table(self.file, f"{self.path + '.' if self.path else ''}{key}[{i}]", t) for i, t in enumerate(v)]

    def dist(self, key, default=None, lo=-math.inf, hi=math.inf, required=False) -> "Distribution | None":
        """A number (fixed) or a table ``{uniform = [a, b]}``."""
        v = self._get(key, default, required)
        if v is None or isinstance(v, Distribution):
            return v
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return Distribution(self.num(key, lo=lo, hi=hi), self.num(key, lo=lo, hi=hi))
        t = self.table(key)
        a, b = _pair(t, "uniform")
        t.done()
        for val in (a, b):
            if val < lo or val > hi:
                t.fail(f"{val} is out of range [{lo}, {hi}]", "uniform")
        if b < a:
            t.fail(f"the upper bound {b} is below the lower bound {a}", "uniform")
        return Distribution(a, b)

    def done(self):
        unknown = sorted(set(self.data) - self.seen)
        if unknown:
            self.fail(f"unknown key {unknown[0]!r}" + (f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""))


def _pair(t: _Table, key: str) -> tuple[float, float]:
    v = t._get(key, None, True)
    if (not isinstance(v, list) or len(v) != 2
            or any(isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) for c in v)):
        t.fail(f"expected [low, high], got {v!r}", key)
    return float(v[0]), float(v[1])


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
    switch_time: Distribution | None = None  # when the intention changes mid-run [s]
    switch_to: Intention | None = None


@dataclass(frozen=True)
class TrafficSpec:
    """A ``[[traffic]]`` entry: the unseen vehicles the ego may assume on ``lane`` (the prior of its occluded-
    traffic hypotheses, ``[planner] occlusion = "hypotheses"``; :mod:`cpod_common.occluded_traffic`)."""

    lane: str
    density_per_km: float  # a Poisson stream of this many vehicles per km of lane [1/km]
    intentions: tuple[float, float, float, float]  # each one's intention, weights over Intention (normalised)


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

    def intention_at(self, t: float) -> Intention:
        """The intention in force at simulated time ``t`` [s]."""
        if self.switch_time is not None and t >= self.switch_time:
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
                ref = out[st.arrive_with]
                ref_spec = self.vehicle(st.arrive_with)
                zone = self._zone(ref_spec.route, spec.route)
                ref_enter, _, _, my_enter, _ = zone.on(ref_spec.route)
                eta = max(ref_enter - ref.s, 0.0) / max(ref.speed, 0.5) + st.eta_offset.draw(rng)
                s = my_enter - speed * max(eta, 0.0)
            else:
                s = st.s.draw(rng)
            switch = spec.switch_time.draw(rng) if spec.switch_time is not None else None
            out[spec.id] = VehicleInit(spec.id, float(np.clip(s, 0.0, route.length)), speed, intention,
                                       switch, spec.switch_to if switch is not None else None)
        return Trial(seed, out)

    def _zone(self, route_a: str, route_b: str):
        for z in self.network.conflicts:
            if {z.route_a, z.route_b} == {route_a, route_b}:
                return z
        raise ScenarioError(f"{self.path}: routes {route_a!r} and {route_b!r} share no conflict zone")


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
    file = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{file}: not valid TOML: {e}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{file}: cannot read: {e}") from None
    top = _Table(file, "", raw)
    name = top.str_("name", default=path.stem, ident=True)
    description = top.str_("description", default="")

    sim = SimSpec()
    if (t := top.table("sim")) is not None:
        sim = SimSpec(
            dt=t.num("dt_s", sim.dt, lo=0.001, hi=1.0),
            decision_period=t.num("decision_period_s", sim.decision_period, lo=0.001, hi=10.0),
            max_time=t.num("max_time_s", sim.max_time, lo=0.1, hi=3600.0),
            goal_margin=t.num("goal_margin_m", sim.goal_margin, lo=0.0, hi=1000.0),
            resolve_standstill=t.num("resolve_standstill_s", None, lo=0.0, hi=3600.0, lo_open=True),
        )
        t.done()
        _whole_ticks(t, "decision_period_s", sim.decision_period, sim.dt)

    sensor = SensorConfig()
    if (t := top.table("sensor")) is not None:
        sensor = SensorConfig(
            range_m=t.num("range_m", sensor.range_m, lo=0.0, hi=1000.0, lo_open=True),
            fov_rad=math.radians(t.num("fov_deg", 360.0, lo=0.0, hi=360.0, lo_open=True)),
            sigma_xy=t.num("sigma_xy_m", sensor.sigma_xy, lo=0.0, hi=10.0),
            sigma_heading=t.num("sigma_heading_rad", sensor.sigma_heading, lo=0.0, hi=1.0),
            sigma_speed=t.num("sigma_speed_mps", sensor.sigma_speed, lo=0.0, hi=10.0),
        )
        t.done()

    link = LinkSpec()
    if (t := top.table("v2v")) is not None:
        link = LinkSpec(
            range_m=t.num("range_m", link.range_m, lo=0.0, hi=1e5),
            loss=t.num("loss", link.loss, lo=0.0, hi=1.0),
            delay_ms=t.num("delay_ms", link.delay_ms, lo=0.0, hi=60000.0),
            bandwidth_kbps=t.num("bandwidth_kbps", link.bandwidth_kbps, lo=0.0, hi=1e7, lo_open=True),
            max_map_age_s=t.num("max_map_age_s", link.max_map_age_s, lo=0.0, hi=3600.0),
            map_period_s=t.num("map_period_s", None, lo=0.0, hi=3600.0, lo_open=True),
        )
        t.done()
        if link.map_period_s is not None:
            _whole_ticks(t, "map_period_s", link.map_period_s, sim.dt)
    if link.map_period_s is None:
        link = dataclasses.replace(link, map_period_s=sim.decision_period)

    driver = DriverParams()
    if (t := top.table("driver")) is not None:
        kw = {k: t.num(k, lo=0.0, hi=1e4) for k in list(t.data) if k in DriverParams.__dataclass_fields__}
        t.done()
        driver = DriverParams(**kw)

    planner = {}
    if (t := top.table("planner")) is not None:
        planner = dict(t.data)  # validated by the planner's config, which owns those keys
        t.seen |= set(t.data)
        from .ego_agent import PlannerConfig  # late: the planner imports this module

        try:
            PlannerConfig.from_table(planner)
        except (ValueError, TypeError) as e:
            raise ScenarioError(f"{file}: {e}") from None

    lanes = []
    for t in top.tables("lanes", required=True):
        lid = t.str_("id", required=True, ident=True)
        pts = t.points("points")
        if (arc := t.table("arc")) is not None:
            center = _pair(arc, "center")
            apts = arc_points(center, arc.num("radius_m", required=True, lo=0.1, hi=1e4),
                              arc.num("start_deg", required=True), arc.num("end_deg", required=True))
            arc.done()
            if pts is not None:
                t.fail("give either points or arc, not both")
            pts = apts
        if pts is None:
            t.fail("missing required key 'points' (or 'arc')")
        lanes.append(Lane(lid, Polyline(pts), t.num("speed_limit_mps", required=True, lo=0.0, hi=70.0, lo_open=True),
                          t.int_("priority", 0, lo=0, hi=100), t.num("width_m", 3.5, lo=0.5, hi=10.0)))
        t.done()
    lane_ids = [lane.id for lane in lanes]
    _unique(top, "lanes", lane_ids)

    traffic = []
    for t in top.tables("traffic"):
        lane = t.str_("lane", required=True)
        if lane not in lane_ids:
            t.fail(f"unknown lane {lane!r}", "lane")
        density = t.num("density_per_km", required=True, lo=0.0, hi=1000.0)
        traffic.append(TrafficSpec(lane, density, _intentions(t)))
        t.done()
    _unique(top, "traffic", [x.lane for x in traffic])

    routes: dict[str, list[str]] = {}
    for t in top.tables("routes", required=True):
        rid = t.str_("id", required=True, ident=True)
        seq = t._get("lanes", None, True)
        if not isinstance(seq, list) or not seq or not all(isinstance(x, str) for x in seq):
            t.fail("expected a non-empty list of lane ids", "lanes")
        for x in seq:
            if x not in lane_ids:
                t.fail(f"unknown lane {x!r}", "lanes")
        if rid in routes:
            t.fail(f"duplicate route id {rid!r}", "id")
        routes[rid] = seq
        t.done()

    buildings = []
    for t in top.tables("buildings"):
        bid = t.str_("id", required=True, ident=True)
        buildings.append(Building(bid, t.points("polygon", required=True, min_len=3)))
        t.done()

    try:
        network = RoadNetwork.build(lanes, routes, buildings)
    except ValueError as e:
        raise ScenarioError(f"{file}: routes: {e}") from None

    vehicles = []
    for t in top.tables("vehicles", required=True):
        vid = t.str_("id", required=True, ident=True)
        role = t.str_("role", required=True, choices=ROLES)
        route = t.str_("route", required=True)
        if route not in routes:
            t.fail(f"unknown route {route!r}", "route")
        start = _start(t.table("start", required=True), [v.id for v in vehicles])
        intentions = _intentions(t)
        switch_time, switch_to = None, None
        if (sw := t.table("switch")) is not None:
            switch_time = sw.dist("at_s", required=True, lo=0.0, hi=3600.0)
            switch_to = Intention[sw.str_("to", required=True, choices=[i.name for i in Intention])]
            sw.done()
        vehicles.append(VehicleSpec(
            vid, role, route, t.bool_("connected", False),
            t.num("length_m", 4.5, lo=0.5, hi=30.0), t.num("width_m", 1.8, lo=0.5, hi=5.0),
            start, t.dist("speed_mps", required=True, lo=0.0, hi=70.0), intentions, switch_time, switch_to))
        t.done()
    _unique(top, "vehicles", [v.id for v in vehicles])
    if [v.role for v in vehicles].count("ego") != 1:
        top.fail("exactly one vehicle must have role = \"ego\"", "vehicles")
    top.done()
    scenario = Scenario(name, path, description, sim, sensor, link, network, tuple(vehicles), driver, planner,
                        tuple(traffic))
    for v in vehicles:  # zones needed by timed starts must exist
        if v.start.arrive_with is not None:
            scenario._zone(scenario.vehicle(v.start.arrive_with).route, v.route)
    return scenario


def _intentions(t: _Table) -> tuple[float, float, float, float]:
    """An optional ``intention = { NAME = weight, ... }`` table, normalised; NORMAL when absent."""
    if (it := t.table("intention")) is None:
        return (0.0, 0.0, 1.0, 0.0)
    w = [it.num(i.name, 0.0, lo=0.0, hi=1e9) for i in Intention]
    it.done()
    if sum(w) <= 0:
        it.fail("the intention weights sum to zero")
    return tuple(x / sum(w) for x in w)


def _start(t: _Table, earlier: list[str]) -> StartSpec:
    s = t.dist("s_m", lo=0.0, hi=1e5)
    ahead_of = t.str_("ahead_of")
    arrive_with = t.str_("arrive_with")
    for key, ref in (("ahead_of", ahead_of), ("arrive_with", arrive_with)):
        if ref is not None and ref not in earlier:
            t.fail(f"{ref!r} is not a vehicle listed earlier in the file", key)
    spec = StartSpec(s, ahead_of, t.dist("gap_m", lo=0.0, hi=1e4), arrive_with, t.dist("eta_offset_s", lo=-60, hi=60))
    t.done()
    given = [x is not None for x in (s, ahead_of, arrive_with)]
    if sum(given) != 1:
        t.fail("give exactly one of s_m, ahead_of (with gap_m) or arrive_with (with eta_offset_s)")
    if ahead_of is not None and spec.gap is None:
        t.fail("missing required key 'gap_m' for ahead_of")
    if arrive_with is not None and spec.eta_offset is None:
        t.fail("missing required key 'eta_offset_s' for arrive_with")
    return spec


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
