"""The vehicles the ego does not see now, as the planner models them (``[planner] occlusion = "hypotheses"``).

Two kinds join the extended map's vehicles in the planning context, each as a
:class:`~cpod_common.planning.cpod_model.ModelVehicle` whose particles pick from draws (``samples``):

- **tracked, now unseen**: a vehicle the BeliefTracker has seen (through the IOV's map, say) that is in no map
  this decision. It has driven on since: each draw takes an intention from its belief and a route from its
  route belief, and moves it from where it was last seen, its speed relaxing toward that intention's speed.
  Draws that would put it where the ego sees now (and nothing is there) are dropped: negative information
  again. After ``track_memory_s`` unseen it is forgotten.
- **hypotheses of unseen traffic**: per ``[[traffic]]`` lane, the first unseen vehicle the ego will meet, or
  none, from :class:`~cpod_common.planning.occluded_traffic.OccludedTraffic`.

:class:`UnseenVehicles` also keeps that belief up to date: every decision it moves the unseen traffic on and
clears what the ego sees, and what the IOV sees when its map has arrived (from the pose the map carries).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .cpod_model import ABSENT_S, GRID, ModelVehicle
from ..world.geometry import segments_cross_box
from ..world.intention import SPEED_FACTOR
from .occluded_traffic import OccludedTraffic, View
from ..world.route_visibility import RouteVisibility

STANDING_MPS = 0.5  # a vehicle slower than this counts as standing: it hides what is behind it [m/s]
UNSEEN_PREFIX = "unseen:"  # the id of a lane's hypothesis in the planning context: "unseen:<lane>"
GAIN_PER_S = 0.8  # how fast an unseen vehicle's speed relaxes toward its intention's (the model's speed_gain) [1/s]


def standing_boxes(objects) -> tuple[tuple[float, float, float, float, float], ...]:
    """The footprints ``(x, y, heading, half length, half width)`` of the world-frame objects slower than
    :data:`STANDING_MPS` (``Perceived``: a parked vehicle, a queue's tail)."""
    return tuple((float(o.x), float(o.y), float(o.heading), 0.5 * float(o.length), 0.5 * float(getattr(o, "width", 1.8)))
                 for o in objects if abs(o.speed) < STANDING_MPS)


class UnseenVehicles:
    """The occluded part of the ego's belief, and its vehicles for the planner."""

    def __init__(self, scenario, context, tables, ego_route: str, track_memory_s: float):
        self.context = context
        self.tables = tables
        self.sight = RouteVisibility.build(scenario.network, scenario.sensor)
        if tuple(self.sight.route_ids) != tuple(tables.route_ids):
            raise ValueError("the sight table and the route tables list different routes")
        self.ego_route = ego_route
        self.ego_index = tables.route_ids.index(ego_route)
        self.traffic = OccludedTraffic(scenario, context, self.sight, ego_route) if scenario.traffic else None
        self.track_memory_s = track_memory_s

    # ------------------------------------------------------------------ the belief
    def view_of(self, route: str, s: float, objects) -> View:
        """What an observer on ``route`` at ``s`` sees past: the vehicles of its map ahead on its own path, and those
        standing still anywhere (:func:`standing_boxes`)."""
        ahead = []
        for o in objects:
            fix = self.context.locate(o.x, o.y, o.heading)
            if fix is not None and route in fix.route_s and fix.route_s[route] > s:
                ahead.append(fix.route_s[route])
        return View(self.tables.route_ids.index(route), s, tuple(sorted(ahead)), standing_boxes(objects))

    def iov_view(self, iov_map, objects, route_belief: dict[str, float]) -> View | None:
        """The IOV's view from the pose its map carries (its most likely route there), or None off the road."""
        x, y, heading = iov_map.ref_pose
        fix = self.context.locate(x, y, heading)
        if fix is None or not fix.route_s:
            return None
        route = max(fix.route_s, key=lambda r: (route_belief.get(r, 0.0), fix.routes.get(r, 0.0), r))
        return self.view_of(route, fix.route_s[route], objects)

    def update(self, dt: float, views: list[View]) -> None:
        if self.traffic is not None:
            self.traffic.update(dt, views)

    # ------------------------------------------------------------------ the planner's vehicles
    def vehicles(self, rng: np.random.Generator, k: int, tracker, seen: set[str], ego_s: float,
                 ego_xy: tuple[float, float], ego_view: View, period_s: float, reach_m: float,
                 pedestrians: set[str] = frozenset()) -> list[ModelVehicle]:
        """The unseen vehicles for this decision: tracked ones (``pedestrians``: those seen to be pedestrians), then
        one hypothesis per traffic lane (a pedestrian where the lane's ``kind`` says so)."""
        out = []
        for vid in tracker.ids:
            if vid in seen or vid == tracker.ego_id:
                continue
            unseen = tracker.unseen_updates(vid) or 0
            if unseen < 1 or unseen * period_s > self.track_memory_s + 1e-9:
                continue
            veh = self._tracked(rng, k, vid, tracker, unseen * period_s, ego_view, ego_xy, reach_m)
            if veh is not None:
                out.append(dataclasses.replace(veh, pedestrian=vid in pedestrians))
        if self.traffic is not None:
            for h in self.traffic.sample(rng, k, ego_s, ego_xy, reach_m):
                r = self.tables.route_ids.index(h.route)
                s = np.where(h.exists, h.s, ABSENT_S)
                v = np.where(h.exists, h.v, 0.0)
                out.append(ModelVehicle(UNSEEN_PREFIX + h.lane, (r,), (1.0,), (float(np.median(h.s)),), 0.0,
                                        (0.25, 0.25, 0.25, 0.25), False,
                                        (np.full(k, r, dtype=np.int64), s, v, h.intention.astype(np.int64)),
                                        pedestrian=h.kind == "pedestrian"))
        return out

    def _tracked(self, rng, k, vid, tracker, dt, ego_view: View, ego_xy, reach_m) -> ModelVehicle | None:
        fix, speed = tracker.last_fix(vid), tracker.last_speed(vid)
        if fix is None or speed is None:
            return None
        routes = {r: p for r, p in tracker.route_belief(vid).items() if r in fix.route_s and r in self.tables.route_ids}
        if not routes:
            return None
        n = 2 * k  # draws, before those the ego would see now are dropped
        names = sorted(routes)
        probs = np.array([routes[r] for r in names])
        route = rng.choice(len(names), size=n, p=probs / probs.sum())
        belief = np.maximum(tracker.belief(vid), 0.0)
        intention = rng.choice(4, size=n, p=belief / belief.sum())
        s0 = np.array([fix.route_s[names[i]] for i in route])
        r_idx = np.array([self.tables.route_ids.index(names[i]) for i in route], dtype=np.int64)
        target = SPEED_FACTOR[intention] * self.tables.lookup(r_idx, s0)
        v = target + (speed - target) * math.exp(-GAIN_PER_S * dt)
        s = s0 + 0.5 * (speed + v) * dt
        keep = ~self._seen_by(ego_view, r_idx, s)
        x, y, _ = zip(*(self._point(names[i], si) for i, si in zip(route, s)))
        keep &= np.hypot(np.array(x) - ego_xy[0], np.array(y) - ego_xy[1]) <= reach_m
        if not keep.any():
            return None  # wherever it could be, the ego would see it (or it is out of reach): forget it here
        pick = rng.choice(np.flatnonzero(keep), size=k)
        on = tuple(sorted(set(r_idx[pick].tolist())))
        return ModelVehicle(vid, on, tuple(1.0 / len(on) for _ in on), tuple(float(np.median(s[pick])) for _ in on),
                            float(speed), tuple(float(b) for b in belief), False,
                            (r_idx[pick], s[pick], v[pick], intention[pick].astype(np.int64)))

    def _point(self, route: str, s: float):
        x, y, h = self.context.network.routes[route].point_at(s)
        return float(x), float(y), float(h)

    def _seen_by(self, view: View, routes: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Would the observer of ``view`` see a vehicle at ``s`` on ``routes`` (the sight table, and the
        vehicles it sees ahead on its path hiding what is behind them)?"""
        i = int(view.s / self.sight.step)
        n = self.sight.points
        j = (s / self.sight.step).astype(np.int64)
        ok = (0 <= i < n) & (j >= 0) & (j < n)
        out = np.zeros(len(s), dtype=bool)
        out[ok] = self.sight.table[view.route, i, routes[ok], j[ok]].astype(bool)
        t = self.tables
        for b in view.blockers:  # on the observer's path and beyond a vehicle it sees ahead: hidden
            on = s + t.offset[view.route, routes]
            shared = (s >= t.shared_q[view.route, routes]) & (s < t.shared_end_q[view.route, routes])
            out &= ~(shared & (on > b))
        if view.occluders:  # behind a vehicle standing on the line of sight: hidden
            g = t.xy.shape[1] - 1
            ox, oy = t.xy[view.route, min(int(view.s / GRID), g)]
            where = np.minimum((np.maximum(s, 0.0) / GRID).astype(np.int64), g)
            for box in view.occluders:
                out &= ~segments_cross_box(ox, oy, t.xy[routes, where, 0], t.xy[routes, where, 1], box)
        return out
