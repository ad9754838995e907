"""Roads: lanes as polylines with arc length and speed limits, routes, conflict zones, right of way, buildings.

A *lane* is a directed polyline with a speed limit and a priority rank (the main road outranks the minor road).
A *route* chains lanes end to end and is what a vehicle follows; positions along it are arc lengths ``s`` [m].
A *conflict zone* is a stretch where two routes cross or merge while on different lanes; the route whose lane
ranks higher there has the right of way. *Buildings* are static occluder polygons.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LANE_WIDTH = 3.5  # default lane width [m]
CONFLICT_SAMPLE = 0.5  # spacing of the samples used to find conflict zones [m]


class Polyline:
    """A directed polyline with cumulative arc length; queries are vectorised over ``s``."""

    def __init__(self, points):
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError("a polyline needs at least two (x, y) points")
        seg = np.diff(pts, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        keep = np.concatenate([[True], seg_len > 1e-9])  # drop repeated points
        pts = pts[keep]
        seg = np.diff(pts, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self.points = pts
        self.s = np.concatenate([[0.0], np.cumsum(seg_len)])  # arc length at each vertex [m]
        self.length = float(self.s[-1])
        self._seg = seg
        self._seg_len = seg_len
        self._seg_heading = np.arctan2(seg[:, 1], seg[:, 0])
        self._u_max = np.ones(len(seg))
        self._u_max[-1] = np.inf  # projections may run past the end along the last segment

    def _segment(self, s):
        return np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, len(self._seg) - 1)

    def point_at(self, s):
        """``(x, y, heading)`` at arc length ``s``: arrays of the shape of ``s``.

        ``s`` is clamped at 0; past the end the last segment is extended straight, so a vehicle that drives
        off its route's end keeps a well-defined, growing ``s``.
        """
        s = np.maximum(np.asarray(s, dtype=float), 0.0)
        i = self._segment(s)
        u = (s - self.s[i]) / self._seg_len[i]
        xy = self.points[i] + u[..., None] * self._seg[i]
        return xy[..., 0], xy[..., 1], self._seg_heading[i]

    def heading_at(self, s):
        return self._seg_heading[self._segment(np.maximum(np.asarray(s, float), 0.0))]

    def project(self, xy, s_hint: float | None = None, window: float = 15.0):
        """Arc length and signed lateral offset (left positive) [m] of the closest point to ``xy``.

        With ``s_hint`` the search keeps to ``s_hint ± window``, so a route that passes near itself cannot jump.
        """
        p = np.asarray(xy, dtype=float)
        a = self.points[:-1]
        d = p - a
        u = np.clip(np.einsum("ij,ij->i", d, self._seg) / self._seg_len**2, 0.0, self._u_max)
        foot = a + u[:, None] * self._seg
        dist2 = np.sum((p - foot) ** 2, axis=1)
        if s_hint is not None:
            s_foot = self.s[:-1] + u * self._seg_len
            dist2 = np.where(np.abs(s_foot - s_hint) <= window, dist2, np.inf)
            if not np.isfinite(dist2).any():
                return self.project(xy)
        i = int(np.argmin(dist2))
        s = float(self.s[i] + u[i] * self._seg_len[i])
        cross = self._seg[i, 0] * d[i, 1] - self._seg[i, 1] * d[i, 0]
        # a point in line with a segment but beyond its clamped end has cross == 0: it is still off the line
        return s, float((1.0 if cross >= 0 else -1.0) * np.sqrt(dist2[i]))


@dataclass(frozen=True, eq=False)
class Lane:
    """A directed lane: centreline polyline, speed limit [m/s] and priority rank (higher has right of way)."""

    id: str
    line: Polyline
    speed_limit: float  # [m/s]
    priority: int = 0
    width: float = LANE_WIDTH  # [m]

    @property
    def length(self) -> float:
        return self.line.length


class Route:
    """Lanes chained end to end, followed by one vehicle; ``s`` is the arc length from the route's start [m]."""

    def __init__(self, route_id: str, lanes: list[Lane]):
        if not lanes:
            raise ValueError(f"route {route_id!r} has no lanes")
        self.id = route_id
        self.lanes = tuple(lanes)
        pts = [lanes[0].line.points]
        for lane in lanes[1:]:
            gap = np.hypot(*(lane.line.points[0] - pts[-1][-1]))
            if gap > 1.0:
                raise ValueError(f"route {route_id!r}: lane {lane.id!r} starts {gap:.1f} m from the previous lane's end")
            pts.append(lane.line.points[1:] if gap < 1e-6 else lane.line.points)
        self.line = Polyline(np.concatenate(pts))
        # arc length where each lane begins along the route
        self.lane_start = np.concatenate([[0.0], np.cumsum([lane.length for lane in lanes])])[:-1]
        self.length = self.line.length
        self._limits = np.array([lane.speed_limit for lane in lanes])
        self._priority = np.array([lane.priority for lane in lanes])

    def lane_index(self, s):
        return np.clip(np.searchsorted(self.lane_start, s, side="right") - 1, 0, len(self.lanes) - 1)

    def lane_at(self, s: float) -> Lane:
        return self.lanes[int(self.lane_index(s))]

    def speed_limit(self, s):
        """The speed limit [m/s] at arc length ``s`` (vectorised)."""
        return self._limits[self.lane_index(s)]

    def priority_at(self, s):
        return self._priority[self.lane_index(s)]

    def next_limit_change(self, s: float) -> tuple[float, float] | None:
        """``(distance ahead [m], new limit [m/s])`` of the next lower speed limit, or None."""
        i = int(self.lane_index(s))
        here = self._limits[i]
        for j in range(i + 1, len(self.lanes)):
            if self._limits[j] < here:
                return float(self.lane_start[j] - s), float(self._limits[j])
        return None

    def point_at(self, s):
        return self.line.point_at(s)

    def project(self, xy, s_hint=None, window: float = 15.0):
        return self.line.project(xy, s_hint, window)


@dataclass(frozen=True)
class ConflictZone:
    """A stretch where two routes cross or merge on different lanes.

    ``enter_*``/``exit_*`` are the arc lengths [m] of the zone along each route; ``priority`` is the id of the
    route that has the right of way there (or None when neither outranks the other).
    """

    route_a: str
    route_b: str
    enter_a: float
    exit_a: float
    enter_b: float
    exit_b: float
    priority: str | None

    def on(self, route_id: str) -> tuple[float, float, str, float, float]:
        """The zone seen from ``route_id``: ``(enter, exit, other route, other enter, other exit)``."""
        if route_id == self.route_a:
            return self.enter_a, self.exit_a, self.route_b, self.enter_b, self.exit_b
        if route_id == self.route_b:
            return self.enter_b, self.exit_b, self.route_a, self.enter_a, self.exit_a
        raise KeyError(route_id)

    def must_yield(self, route_id: str) -> bool:
        """Whether a vehicle on ``route_id`` must give way at this zone."""
        return self.priority is not None and self.priority != route_id


@dataclass(frozen=True, eq=False)
class Building:
    """A static occluder: a simple polygon (counter-clockwise or not) [m]."""

    id: str
    polygon: np.ndarray


def find_conflicts(a: Route, b: Route, clearance: float = LANE_WIDTH, exit_margin: float = 5.0) -> list[ConflictZone]:
    """Conflict zones between two routes: runs where their centrelines come within ``clearance`` [m] while
    they are on different lanes. A merge's zone extends ``exit_margin`` [m] past the point where they join."""
    sa = np.arange(0.0, a.length, CONFLICT_SAMPLE)
    sb = np.arange(0.0, b.length, CONFLICT_SAMPLE)
    xa, ya, _ = a.point_at(sa)
    xb, yb, _ = b.point_at(sb)
    dist = np.hypot(xa[:, None] - xb[None, :], ya[:, None] - yb[None, :])
    ida = np.array([id(a.lanes[i]) for i in a.lane_index(sa)])
    idb = np.array([id(b.lanes[i]) for i in b.lane_index(sb)])
    close = (dist < clearance) & (ida[:, None] != idb[None, :])
    rows = np.flatnonzero(close.any(axis=1))
    zones = []
    if rows.size == 0:
        return zones
    # split the close samples of route a into contiguous runs, one zone each
    breaks = np.flatnonzero(np.diff(rows) > 1)
    for run in np.split(rows, breaks + 1):
        cols = np.flatnonzero(close[run].any(axis=0))
        enter_a, exit_a = sa[run[0]], sa[run[-1]] + CONFLICT_SAMPLE
        enter_b, exit_b = sb[cols[0]], sb[cols[-1]] + CONFLICT_SAMPLE
        merges = any(lane in b.lanes for lane in a.lanes[int(a.lane_index(exit_a + 1e-6)):])
        if merges:
            exit_a, exit_b = min(exit_a + exit_margin, a.length), min(exit_b + exit_margin, b.length)
        # rank at the zone's entry decides: the lane each vehicle arrives on
        pa, pb = int(a.priority_at(enter_a)), int(b.priority_at(enter_b))
        priority = a.id if pa > pb else b.id if pb > pa else None
        zones.append(ConflictZone(a.id, b.id, float(enter_a), float(exit_a), float(enter_b), float(exit_b), priority))
    return zones


@dataclass
class RoadNetwork:
    """Lanes, routes, buildings and the conflict zones between every pair of routes."""

    lanes: dict[str, Lane]
    routes: dict[str, Route]
    buildings: list[Building] = field(default_factory=list)
    conflicts: list[ConflictZone] = field(default_factory=list)

    @classmethod
    def build(cls, lanes: list[Lane], routes: dict[str, list[str]], buildings: list[Building]) -> "RoadNetwork":
        lane_map = {lane.id: lane for lane in lanes}
        route_map = {rid: Route(rid, [lane_map[l] for l in lane_ids]) for rid, lane_ids in routes.items()}
        ids = sorted(route_map)
        conflicts = [
            z for i, ra in enumerate(ids) for rb in ids[i + 1:] for z in find_conflicts(route_map[ra], route_map[rb])
        ]
        return cls(lane_map, route_map, list(buildings), conflicts)

    def conflicts_on(self, route_id: str) -> list[ConflictZone]:
        """Conflict zones on ``route_id``, ordered by where they begin along it."""
        zones = [z for z in self.conflicts if route_id in (z.route_a, z.route_b)]
        return sorted(zones, key=lambda z: z.on(route_id)[0])


def arc_points(center, radius: float, start_deg: float, end_deg: float, step: float = 0.5) -> np.ndarray:
    """Points of a circular arc [m], from ``start_deg`` to ``end_deg`` (either direction), every ``step`` m."""
    a0, a1 = np.deg2rad(start_deg), np.deg2rad(end_deg)
    n = max(2, int(np.ceil(abs(a1 - a0) * radius / step)) + 1)
    ang = np.linspace(a0, a1, n)
    return np.stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang)], axis=1)
