"""The driver model of obstacle vehicles: intention-driven speed tracking, car following and giving way.

Each driver acts on what it perceives (its own noisy state and local sensing map), never on the ground truth.
Its speed target follows its intention (paper Table I/II): 0, v_ref/2, v_ref or 1.5·v_ref, where v_ref is the
lane's speed limit. It keeps a safe gap to the vehicle ahead with the interaction term of the Intelligent
Driver Model (Treiber et al. 2000), and, unless AGGRESSIVE, gives way at a conflict zone to a vehicle on a
route with priority that would reach the zone before it has cleared it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import wrap_angle
from .give_way import INF, clear_time, must_wait_for, stop_point
from .intention import SPEED_FACTOR, Intention
from .roads import RoadNetwork, Route


@dataclass(frozen=True)
class DriverParams:
    """Driver constants; a scenario may override any of them."""

    max_accel: float = 1.5  # [m/s²]
    comfort_decel: float = 2.5  # [m/s²]
    max_decel: float = 6.0  # [m/s²]
    speed_gain: float = 0.8  # P gain of speed tracking [1/s]
    time_headway: float = 1.5  # desired time gap to the vehicle ahead [s]
    min_gap: float = 2.5  # bumper-to-bumper standstill gap [m]
    yield_margin: float = 2.0  # time the zone must stay free after we clear it [s]
    stop_margin: float = 1.0  # stop this far before a zone we give way at [m]
    lane_half_width: float = 2.25  # lateral offset under which an object is on a route [m]
    max_heading_error: float = 1.0  # heading difference under which an object drives along a route [rad]
    look_ahead: float = 80.0  # how far ahead along routes objects matter [m]
    anticipation_decel: float = 0.8  # braking for a lower limit ahead starts when it needs this much [m/s²]


@dataclass(frozen=True, slots=True)
class Perceived:
    """An object a driver perceives, in the world frame."""

    id: str
    x: float
    y: float
    heading: float
    speed: float
    length: float
    width: float = 1.8  # [m]


def along(route: Route, obj: Perceived, params: DriverParams, s_hint: float | None = None) -> float | None:
    """Arc length of ``obj`` on ``route`` if it is in the route's lane and drives along it, else None."""
    s, lat = route.project((obj.x, obj.y), s_hint, params.look_ahead)
    if abs(lat) > params.lane_half_width:
        return None
    if abs(float(wrap_angle(obj.heading - route.line.heading_at(s)))) > params.max_heading_error:
        return None
    return s


class DriverModel:
    """The longitudinal policy of one obstacle vehicle on its route."""

    def __init__(self, network: RoadNetwork, route: Route, intention: Intention, length: float,
                 params: DriverParams | None = None):
        self.network = network
        self.route = route
        self.intention = Intention(intention)
        self.length = length
        self.params = params or DriverParams()
        self.zones = network.conflicts_on(route.id)
        self.yielding = False  # whether the last decision was to give way (for event logs)

    def speed_target(self, s: float) -> float:
        return float(SPEED_FACTOR[self.intention] * self.route.speed_limit(s))

    def acceleration(self, s: float, v: float, others: list[Perceived]) -> float:
        """The acceleration command [m/s²] at arc length ``s`` [m] and speed ``v`` [m/s]."""
        p = self.params
        factor = SPEED_FACTOR[self.intention]
        v_des = self.speed_target(s)
        acc = float(np.clip(p.speed_gain * (v_des - v), -p.comfort_decel, p.max_accel))
        change = self.route.next_limit_change(s)
        if change is not None and factor > 0:  # slow down ahead of a lower limit, once it takes real braking
            dist, limit = change
            v_next = factor * limit
            needed = (v**2 - v_next**2) / (2.0 * max(dist, 0.5)) if v > v_next else 0.0
            if needed > p.anticipation_decel:
                acc = min(acc, -needed)
        gap, v_lead = self._leader(s, others)
        if gap is not None:
            acc = min(acc, self._follow(v, gap, v_lead))
        self.yielding = False
        if self.intention != Intention.AGGRESSIVE:
            stop = self._yield_point(s, v, others)
            if stop is not None:
                self.yielding = True
                acc = min(acc, self._follow(v, stop - s, 0.0))
        return float(np.clip(acc, -p.max_decel, p.max_accel))

    def _follow(self, v: float, gap: float, v_lead: float) -> float:
        """IDM interaction: brake so that the gap stays above ``min_gap + v·T`` (Treiber et al. 2000)."""
        p = self.params
        dv = v - v_lead
        desired = p.min_gap + max(0.0, v * p.time_headway + v * dv / (2.0 * np.sqrt(p.max_accel * p.comfort_decel)))
        gap = max(gap, 0.1)
        return p.max_accel * (1.0 - (desired / gap) ** 2)

    def _leader(self, s: float, others: list[Perceived]):
        best, v_lead = None, 0.0
        for obj in others:
            so = along(self.route, obj, self.params, s_hint=s + self.params.look_ahead / 2)
            if so is None or so <= s:
                continue
            gap = so - s - 0.5 * (self.length + obj.length)
            if best is None or gap < best:
                best, v_lead = gap, obj.speed
        return best, v_lead

    def _yield_point(self, s: float, v: float, others: list[Perceived]) -> float | None:
        """Where to stop to give way at the next zone, or None when the way is clear (or it is too late): the
        rule of :mod:`cpod_common.world.give_way`, with the driver's constants and the objects it perceives."""
        p = self.params
        for zone in self.zones:
            enter, exit_, other_id, o_enter, o_exit = zone.on(self.route.id)
            if s > exit_ or not zone.must_yield(self.route.id):
                continue
            stop = stop_point(s, v, self.length, enter, p.stop_margin, p.max_decel)
            if stop == INF:  # committed to the zone
                return None
            other = self.network.routes[other_id]
            t_clear = clear_time(s, v, self.length, exit_, p.max_accel,
                                 self.speed_target(enter) or self.route.speed_limit(enter))
            for obj in others:
                so = along(other, obj, p, s_hint=o_enter)
                if so is not None and must_wait_for(so, obj.speed, 0.5 * obj.length, o_enter, o_exit, t_clear, 0.0,
                                                    p.look_ahead, p.yield_margin):
                    return stop
            return None
        return None
