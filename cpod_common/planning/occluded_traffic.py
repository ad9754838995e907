"""Occluded traffic in the ego's belief: hypotheses of vehicles in its sensing shadows (``[planner] occlusion =
"hypotheses"``, beyond the paper).

The paper's planner models only the vehicles of the extended map ("the vehicle dependencies can only [be]
considered for the obstacle vehicles that are not blind to the ego", §IV-B-2), so it cannot know what the IOV's
map would tell it. Here the ego also believes in vehicles it has not seen. A scenario's ``[[traffic]]`` table
gives, per lane, a prior: a Poisson stream of ``density_per_km`` vehicles, each with an intention drawn from
its ``intention`` weights, driving at that intention's speed on the road context's ``v_ref``. The belief is
that stream *thinned* where someone has looked:

- for each lane and each intention, a survival field ``f(x)`` on points ``x`` along the lane: the probability
  that a vehicle of the stream now at ``x`` has never been in sight. It starts at 1;
- every update moves the fields with their vehicles (``x`` advances by ``factor · v_ref · dt``; unseen vehicles
  keep coming in at the lane's start, where ``f = 1``), then sets ``f = 0`` wherever the ego sees now, and
  wherever the IOV sees when its map has arrived (negative information: a place in sight where nothing was
  observed holds no unseen vehicle; a vehicle that was seen there is tracked by the BeliefTracker instead);
- the unseen vehicles now form a Poisson process of intensity ``density · w_ι · f_ι(x)``. The planner needs
  the one the ego will meet first (:meth:`OccludedTraffic.sample`): on a lane of the ego's own route, the
  nearest ahead of the ego; on any other lane, the one nearest the lane's end (where it meets the ego's path).
  A particle draws it by inverting the cumulative intensity in that order, or none with probability
  ``exp(-Λ)``, and its intention in proportion to the intentions' intensities where it is.

Sight comes from :class:`~cpod_common.world.route_visibility.RouteVisibility` (buildings, range, field of view), and
a vehicle hides what lies behind it on its observer's path (the IOV hides the road ahead of it from the ego).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..world.geometry import segments_cross_box
from ..world.intention import SPEED_FACTOR
from ..world.route_visibility import RouteVisibility
from ..world.scenarios import TrafficSpec

STEP_M = 1.0  # spacing of the field's points along a lane [m]
MIN_EXISTENCE = 0.01  # a lane whose first unseen vehicle exists with less than this gets no hypothesis [-]


@dataclass(frozen=True)
class View:
    """Where someone looked from: an observer on route ``route`` (a RouteVisibility index) at arc length ``s``,
    the arc lengths on that route of the vehicles it saw ahead on its own path (they hide what is behind), and the
    vehicles it saw standing still anywhere, as boxes ``(x, y, heading, half length, half width)`` [m, rad] (a
    parked van hides what stands in front of it)."""

    route: int
    s: float
    blockers: tuple[float, ...] = ()
    occluders: tuple[tuple[float, float, float, float, float], ...] = ()


@dataclass(frozen=True)
class Hypotheses:
    """K draws of the first unseen vehicle of one lane, for the planner's particles."""

    lane: str
    route: str  # the route the draws are on (the lane's route for the planner)
    exists: np.ndarray  # (K,) bool
    s: np.ndarray  # (K,) arc length on ``route`` [m]
    v: np.ndarray  # (K,) [m/s]
    intention: np.ndarray  # (K,) int (Intention)
    existence: float  # the probability that any unseen vehicle is in the window, 1 - exp(-Λ)
    kind: str = "car"  # the lane's road users (its [[traffic]] kind)


class _LaneField:
    """The survival fields of one traffic lane, on the lane's (first) route."""

    def __init__(self, spec: TrafficSpec, network, context, visibility: RouteVisibility):
        self.spec = spec
        routes = sorted(r for r, route in network.routes.items() if spec.lane in [ln.id for ln in route.lanes])
        if not routes:
            raise ValueError(f"traffic lane {spec.lane!r} is on no route")
        self.route_id = routes[0]
        route = network.routes[self.route_id]
        lane_index = [ln.id for ln in route.lanes].index(spec.lane)
        self.start = float(route.lane_start[lane_index])  # the lane's start on the route [m]
        self.length = float(route.lanes[lane_index].length)
        self.x = np.arange(0.0, self.length + 1e-9, STEP_M)  # points along the lane [m]
        self.route_s = self.start + self.x
        self.rv = visibility.route_ids.index(self.route_id)
        self.vis = visibility
        self.v_ref = np.asarray(context.v_ref_route(self.route_id, self.route_s), dtype=float)
        self.weights = np.asarray(spec.intentions, dtype=float) / sum(spec.intentions)
        self.f = np.ones((4, len(self.x)))  # per intention, P(a stream vehicle now at x has never been seen)
        self.points = route.point_at(self.route_s)

    def advance(self, dt: float) -> None:
        """Every unseen vehicle drives on for ``dt`` at its intention's speed; unseen ones enter at the start."""
        for i, factor in enumerate(SPEED_FACTOR):
            if factor == 0.0:
                continue  # a stopped vehicle stays where it is
            back = self.x - factor * self.v_ref * dt  # where a vehicle now at x was dt ago
            self.f[i] = np.where(back < 0.0, 1.0, np.interp(back, self.x, self.f[i]))

    def clear(self, view: View, on_observer_route, observer_xy=None) -> None:
        """Nothing unseen is left where ``view`` sees (its sight lines, and not behind one of its blockers)."""
        i = int(view.s / self.vis.step)
        if not 0 <= i < self.vis.points:
            return
        j = np.minimum((self.route_s / self.vis.step).astype(np.int64), self.vis.points - 1)
        seen = self.vis.table[view.route, i, self.rv, j].astype(bool)
        if view.occluders:
            ox, oy, _ = observer_xy
            for box in view.occluders:
                seen &= ~segments_cross_box(ox, oy, self.points[0], self.points[1], box)
        if view.blockers and on_observer_route is not None:  # the lane is on the observer's path: s there
            s_obs = on_observer_route(self.route_s)
            for b in view.blockers:
                if b > view.s:
                    seen &= ~(s_obs > b)
        self.f[:, seen] = 0.0

    def intensity(self) -> np.ndarray:
        """(4, n) expected unseen vehicles per point, per intention."""
        return self.spec.density_per_km / 1000.0 * STEP_M * self.weights[:, None] * self.f


class OccludedTraffic:
    """The ego's hypotheses of unseen vehicles on every ``[[traffic]]`` lane of the scenario."""

    def __init__(self, scenario, context, visibility: RouteVisibility, ego_route: str):
        self.network = scenario.network
        self.visibility = visibility
        self.ego_route = ego_route
        self.lanes = [_LaneField(spec, scenario.network, context, visibility) for spec in scenario.traffic]
        self._route = {rid: k for k, rid in enumerate(visibility.route_ids)}

    def route_index(self, route_id: str) -> int:
        return self._route[route_id]

    def update(self, dt: float, views: list[View]) -> None:
        """One belief step: move the unseen traffic on by ``dt`` [s], then remove it where the views see."""
        where = [tuple(float(c) for c in self.network.routes[self.visibility.route_ids[v.route]].point_at(v.s))
                 for v in views]  # each observer's position, once per view (not per lane)
        for lane in self.lanes:
            lane.advance(dt)
            for view, xy in zip(views, where):
                lane.clear(view, self._on_route(lane, view.route), xy)

    def _on_route(self, lane: _LaneField, route_index: int):
        """Arc length on the observer's route of the lane's points, when the lane is part of that route."""
        route = self.network.routes[self.visibility.route_ids[route_index]]
        ids = [ln.id for ln in route.lanes]
        if lane.spec.lane not in ids:
            return None
        start = float(route.lane_start[ids.index(lane.spec.lane)])
        return lambda route_s: start + (route_s - lane.start)

    def sample(self, rng: np.random.Generator, k: int, ego_s: float, ego_xy: tuple[float, float],
               reach_m: float) -> list[Hypotheses]:
        """K draws per lane of the first unseen vehicle the ego will meet (see the module docstring), within
        ``reach_m`` of the ego (and ahead of it on its own route). Lanes whose draw exists with less than
        :data:`MIN_EXISTENCE` are left out."""
        out = []
        for lane in self.lanes:
            own = lane.spec.lane in [ln.id for ln in self.network.routes[self.ego_route].lanes]
            x, y = lane.points[0], lane.points[1]
            near = np.hypot(x - ego_xy[0], y - ego_xy[1]) <= reach_m
            if own:
                start = self._on_route(lane, self._route[self.ego_route])
                near &= start(lane.route_s) > ego_s
            order = np.flatnonzero(near) if own else np.flatnonzero(near)[::-1]
            intensity = lane.intensity()
            lam = intensity[:, order]  # (4, n) in meeting order
            cum = np.cumsum(lam.sum(axis=0))
            total = float(cum[-1]) if len(cum) else 0.0
            existence = 1.0 - np.exp(-total)
            if existence < MIN_EXISTENCE:
                continue
            e = rng.exponential(size=k)
            where = np.searchsorted(cum, e) if len(cum) else np.zeros(k, dtype=np.int64)
            exists = e < total
            idx = order[np.minimum(where, len(order) - 1)] if len(order) else np.zeros(k, dtype=np.int64)
            probs = intensity[:, idx]  # (4, K)
            probs = probs / np.maximum(probs.sum(axis=0), 1e-300)
            u = rng.random(k)
            intention = np.minimum((u[None, :] > np.cumsum(probs, axis=0)).sum(axis=0), 3)
            v = SPEED_FACTOR[intention] * lane.v_ref[idx]
            out.append(Hypotheses(lane.spec.lane, lane.route_id, exists, lane.route_s[idx], v, intention,
                                  float(existence), lane.spec.kind))
        return out
