"""Which places of the road network see which: sight lines past the buildings, within sensor range and field of
view, tabulated along every route.

The planner's occluded-traffic model (``[planner] occlusion = "hypotheses"``) must know, inside the search, what
the ego would see from where a particle puts it, and what the IOV would see (and so what its map would show)
from where the particle puts the IOV. Both are sight lines between points of routes, fixed by the scenario's
geometry, so they are computed once here: ``table[o, i, t, j]`` is True when a vehicle at arc length
``i · STEP_M`` on route ``o`` sees a vehicle at ``j · STEP_M`` on route ``t``, by the world's rule
(:mod:`cpod_common.world.sensing`): centre within range and field of view, and a clear line to the centre or to one
of two points a half-width to either side of it (the world samples the footprint's silhouette corners). Other
vehicles are not in the table; the model adds that a vehicle hides what is right behind it on a shared path.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from .geometry import TWO_PI, wrap_angle
from .sensing import Occluders, SensorConfig, rays_cross

STEP_M = 1.0  # spacing of the tabulated points along a route [m]
HALF_WIDTH_M = 0.9  # the side points of a target, a vehicle's half-width [m]
_BUILT: dict[str, "RouteVisibility"] = {}  # this process's tables, by a hash of what they depend on


@dataclass(frozen=True)
class RouteVisibility:
    route_ids: tuple[str, ...]
    table: np.ndarray  # (R, N, R, N) uint8: 1 where observer (o, i) sees target (t, j)
    step: float = STEP_M

    @property
    def points(self) -> int:
        return self.table.shape[1]

    def sees(self, o: int, s_o: float, t: int, s_t: float) -> bool:
        """Does a vehicle at ``s_o`` on route ``o`` see one at ``s_t`` on route ``t`` (indices into route_ids)?"""
        i, j = int(s_o / self.step), int(s_t / self.step)
        n = self.points
        return bool(0 <= i < n and 0 <= j < n and self.table[o, i, t, j])

    @classmethod
    def build(cls, network, sensor: SensorConfig) -> "RouteVisibility":
        """The table for every pair of the network's routes (sorted by id), cached per process."""
        key = _key(network, sensor)
        if key not in _BUILT:
            _BUILT[key] = cls._compute(network, sensor)
        return _BUILT[key]

    @classmethod
    def _compute(cls, network, sensor: SensorConfig) -> "RouteVisibility":
        ids = tuple(sorted(network.routes))
        n = int(np.ceil(max(network.routes[r].length for r in ids) / STEP_M)) + 1
        occluders = Occluders.from_polygons([b.polygon for b in network.buildings])
        table = np.zeros((len(ids), n, len(ids), n), dtype=np.uint8)
        pts = {}
        for r in ids:
            route = network.routes[r]
            s = np.arange(int(np.ceil(route.length / STEP_M)) + 1) * STEP_M
            x, y, h = route.point_at(np.minimum(s, route.length))
            pts[r] = (np.asarray(x, float), np.asarray(y, float), np.asarray(h, float))
        for a, ro in enumerate(ids):
            ox, oy, oh = pts[ro]
            for b, rt in enumerate(ids):
                tx, ty, th = pts[rt]
                table[a, :len(ox), b, :len(tx)] = _sight(ox, oy, oh, tx, ty, th, occluders, sensor)
        return cls(ids, table)


def _sight(ox, oy, oh, tx, ty, th, occluders: Occluders, sensor: SensorConfig) -> np.ndarray:
    """``(No, Nt)`` uint8: every observer point against every target point (see the module docstring)."""
    dx = tx[None, :] - ox[:, None]
    dy = ty[None, :] - oy[:, None]
    dist = np.hypot(dx, dy)
    ok = (dist <= sensor.range_m) & (dist > 1e-6)
    if sensor.fov_rad < TWO_PI:
        ok &= np.abs(wrap_angle(np.arctan2(dy, dx) - oh[:, None])) <= 0.5 * sensor.fov_rad
    if len(occluders) == 0:
        return ok.astype(np.uint8)
    clear = np.zeros_like(ok)
    nx, ny = -np.sin(th), np.cos(th)  # the target's left, for its side points
    e = occluders.edges
    for side in (0.0, HALF_WIDTH_M, -HALF_WIDTH_M):
        qx = (dx + side * nx[None, :])[ok]
        qy = (dy + side * ny[None, :])[ok]
        obs = np.broadcast_to(np.arange(len(ox))[:, None], ok.shape)[ok]
        blocked = np.zeros(len(qx), dtype=bool)
        for k in range(len(e)):
            ax, ay = e[k, 0, 0] - ox[obs], e[k, 0, 1] - oy[obs]
            bx, by = e[k, 1, 0] - ox[obs], e[k, 1, 1] - oy[obs]
            blocked |= rays_cross(qx, qy, ax, ay, bx, by)
        side_clear = np.zeros_like(ok)
        side_clear[ok] = ~blocked
        clear |= side_clear
    return (ok & clear).astype(np.uint8)


def _key(network, sensor: SensorConfig) -> str:
    data = {"routes": {r: [[p.tolist() for p in (lane.line.points,)] for lane in network.routes[r].lanes]
                       for r in sorted(network.routes)},
            "buildings": [b.polygon.tolist() for b in network.buildings],
            "sensor": [sensor.range_m, sensor.fov_rad], "step": STEP_M, "half_width": HALF_WIDTH_M}
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
