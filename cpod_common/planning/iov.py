"""Identification of the Influential Obstacle Vehicle (IOV), paper §III.

The paper defines the IOV as "the obstacle vehicle that imposes the most significant impact on the ego
vehicle's driving decisions, such as the leading vehicle on the single-lane road, or the vehicles to be
negotiated at the intersection", and names "improving the identification of IOV" as future work. The rule
here (DESIGN §5) is deliberately simple and lives in :func:`identify_iov` alone, ready to be replaced:

1. the nearest **connected** vehicle ahead on the ego's route (its sensing map is the one worth requesting);
2. else the vehicle to be negotiated at the ego's next conflict zone: among the vehicles on the other route
   approaching that zone, the one that reaches it first (least time, then least distance). Zones are taken in
   order along the ego's route up to ``max_zone_distance``; the first with a candidate decides;
3. else None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..world.geometry import wrap_angle
from ..world.roads import RoadNetwork, Route


@dataclass(frozen=True)
class IovConfig:
    max_ahead: float = 100.0  # a vehicle ahead counts up to this far along the ego's route [m]
    lateral_gate: float = 0.5  # on a route within this fraction of the lane width [-]
    max_heading_error: float = 1.0  # and driving along it within this [rad]
    max_zone_distance: float = 150.0  # conflict zones beginning up to this far ahead of the ego count [m]
    zone_look_ahead: float = 80.0  # vehicles up to this far before a zone on the other route count [m]
    min_speed: float = 0.5  # speed floor in the time to reach a zone [m/s]


def _fields(o):
    """``(id, x, y, heading, speed)`` of a world-frame object: attributes (Perceived, ...) or a tuple."""
    if hasattr(o, "id"):
        return str(o.id), float(o.x), float(o.y), float(o.heading), float(o.speed)
    return str(o[0]), float(o[1]), float(o[2]), float(o[3]), float(o[4])


def along_route(route: Route, x: float, y: float, heading: float, s_hint: float, window: float,
                cfg: IovConfig) -> float | None:
    """Arc length [m] of an object on ``route`` near ``s_hint ± window``, if it is in the lane and drives along."""
    s, _ = route.project((x, y), s_hint, window)
    # the distance to the foot point, not the returned lateral offset: a point in line with a segment but
    # beyond its clamped end (outside the window) comes back with a lateral offset of 0
    fx, fy, h = route.point_at(s)
    if np.hypot(x - float(fx), y - float(fy)) > cfg.lateral_gate * route.lane_at(s).width:
        return None
    if abs(float(wrap_angle(heading - float(h)))) > cfg.max_heading_error:
        return None
    return s


def identify_iov(ego_route: Route | str, ego_s: float, objects: Iterable, road,
                 connected: set[str] | Callable[[str], bool], ego_id: str | None = None,
                 config: IovConfig | None = None) -> str | None:
    """The IOV's id, or None: the nearest connected vehicle ahead, else the next conflict zone's vehicle.

    ``objects`` are world-frame objects (``perceived_objects(smap)``, or tuples ``(id, x, y, heading, speed)``);
    ``road`` is a :class:`RoadNetwork` or anything with a ``.network`` (a RoadContext); ``connected`` a set of
    ids or a predicate. ``ego_s`` is the ego's arc length along its route [m].
    """
    cfg = config or IovConfig()
    network: RoadNetwork = getattr(road, "network", road)
    route = network.routes[ego_route] if isinstance(ego_route, str) else ego_route
    is_connected = connected if callable(connected) else (lambda vid, _c=frozenset(connected): vid in _c)
    objs = [f for f in map(_fields, objects) if f[0] != ego_id]

    # 1. the nearest connected vehicle ahead on the ego's route
    ahead = []
    for vid, x, y, h, _ in objs:
        if not is_connected(vid):
            continue
        s = along_route(route, x, y, h, ego_s + 0.5 * cfg.max_ahead, 0.5 * cfg.max_ahead + 1.0, cfg)
        if s is not None and ego_s < s <= ego_s + cfg.max_ahead:
            ahead.append((s - ego_s, vid))
    if ahead:
        return min(ahead)[1]
    return conflict_zone_vehicle(route, ego_s, objs, network, cfg)


def conflict_zone_vehicle(route: Route, ego_s: float, objs: list[tuple], network: RoadNetwork,
                          cfg: IovConfig) -> str | None:
    """The vehicle to negotiate with at the ego's next conflict zone that has one, or None."""
    for zone in network.conflicts_on(route.id):
        enter, exit_, other_id, o_enter, o_exit = zone.on(route.id)
        if exit_ < ego_s:
            continue  # already cleared
        if enter - ego_s > cfg.max_zone_distance:
            break  # zones are ordered by where they begin
        other = network.routes[other_id]
        best = None
        for vid, x, y, h, v in objs:
            so = along_route(other, x, y, h, o_enter - 0.5 * cfg.zone_look_ahead,
                             0.5 * cfg.zone_look_ahead + (o_exit - o_enter) + 1.0, cfg)
            if so is None or so > o_exit or o_enter - so > cfg.zone_look_ahead:
                continue  # not on the other route, already past the zone, or too far before it
            dist = max(o_enter - so, 0.0)
            key = (dist / max(v, cfg.min_speed), dist, vid)
            if best is None or key < best:
                best = key
        if best is not None:
            return best[2]
    return None
