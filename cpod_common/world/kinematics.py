"""Kinematics: the kinematic car model (LaValle 2006, §13.1.2.1) and pure-pursuit steering along a route.

The reference point of a vehicle is its rear axle; its footprint is drawn centred on it, which is close enough
for clearance at urban speeds. States are integrated at the physics tick with a midpoint (RK2) step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import wrap_angle
from .roads import Route

WHEELBASE = 2.7  # [m]
MAX_STEER = 0.6  # [rad]
MAX_SPEED = 20.0  # [m/s]


@dataclass(frozen=True, slots=True)
class CarState:
    """The metric state of one vehicle in the world frame."""

    x: float  # [m]
    y: float  # [m]
    heading: float  # [rad]
    speed: float  # [m/s], never negative: vehicles do not reverse here


def step_car(state: CarState, acc: float, steer: float, dt: float, wheelbase: float = WHEELBASE,
             max_speed: float = MAX_SPEED) -> CarState:
    """Advance the kinematic car by ``dt`` [s] under acceleration ``acc`` [m/s²] and steering angle ``steer`` [rad].

    The speed is clamped to ``[0, max_speed]``; a braking car stops and stays stopped within the step.
    """
    steer = float(np.clip(steer, -MAX_STEER, MAX_STEER))
    v0 = state.speed
    v1 = float(np.clip(v0 + acc * dt, 0.0, max_speed))
    # time actually spent moving when the car stops inside the step
    t_move = dt if acc >= 0 or v1 > 0 else (v0 / -acc if acc < 0 else dt)
    v_mid = 0.5 * (v0 + v1)
    yaw_rate = v_mid * np.tan(steer) / wheelbase
    h_mid = state.heading + 0.5 * yaw_rate * t_move
    return CarState(
        state.x + v_mid * np.cos(h_mid) * t_move,
        state.y + v_mid * np.sin(h_mid) * t_move,
        float(wrap_angle(state.heading + yaw_rate * t_move)),
        v1,
    )


@dataclass(frozen=True, slots=True)
class PurePursuit:
    """Pure-pursuit path tracking (Coulter 1992): steer towards the route point one look-ahead distance ahead."""

    min_lookahead: float = 2.5  # [m]
    lookahead_gain: float = 0.3  # look-ahead per unit speed [s]
    wheelbase: float = WHEELBASE  # [m]

    def steer(self, route: Route, x: float, y: float, heading: float, speed: float, s_hint: float | None = None):
        """The steering angle [rad] and the projected arc length ``s`` [m] of the vehicle on ``route``."""
        s, _ = route.project((x, y), s_hint)
        lookahead = self.min_lookahead + self.lookahead_gain * speed
        tx, ty, _ = route.point_at(s + lookahead)  # past the end, the route extends straight
        alpha = np.arctan2(ty - y, tx - x) - heading
        steer = np.arctan2(2.0 * self.wheelbase * np.sin(alpha), lookahead)
        return float(np.clip(steer, -MAX_STEER, MAX_STEER)), s
