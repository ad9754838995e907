import numpy as np
import pytest

from cpod_common.world.kinematics import CarState, PurePursuit, step_car


def test_straight_and_braking_to_a_stop():
    s = CarState(0.0, 0.0, 0.0, 10.0)
    s1 = step_car(s, 0.0, 0.0, 0.1)
    assert s1.x == pytest.approx(1.0) and s1.y == pytest.approx(0.0)
    # braking at 6 m/s² from 1 m/s stops within the step after 1/6 s: it covers v²/2a, not more
    s2 = step_car(CarState(0.0, 0.0, 0.0, 1.0), -6.0, 0.0, 0.5)
    assert s2.speed == 0.0 and s2.x == pytest.approx(1.0 / 12.0)


def test_constant_steer_drives_a_circle_of_the_bicycle_radius():
    steer, wb = 0.2, 2.7
    radius = wb / np.tan(steer)
    s = CarState(0.0, 0.0, 0.0, 5.0)
    for _ in range(200):
        s = step_car(s, 0.0, steer, 0.05)
    # centre of the circle is (0, R)
    assert np.hypot(s.x, s.y - radius) == pytest.approx(radius, rel=1e-3)


def test_pure_pursuit_follows_the_t_junction_turn(t_junction):
    route = t_junction.network.routes["minor_to_east"]
    pp = PurePursuit()
    x, y, h = (float(v) for v in route.point_at(100.0))
    state, s = CarState(x, y, h, 4.0), 100.0
    worst = 0.0
    turn_start, turn_end = 112.25, 112.25 + 6.0 * np.pi / 2
    while s < turn_end + 20.0:
        steer, s = pp.steer(route, state.x, state.y, state.heading, state.speed, s)
        state = step_car(state, 0.0, steer, 0.1)
        _, lateral = route.project((state.x, state.y), s)
        if turn_start - 5.0 < s < turn_end + 20.0:
            worst = max(worst, abs(lateral))
    assert worst < 0.3, f"cross-track error {worst:.3f} m"
