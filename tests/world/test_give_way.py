"""The give-way rule, once for the world's drivers and the planner's model (cpod_common.world.give_way)."""

import math

import numpy as np
import pytest

from cpod_common.planning import cpod_kernels as kernels
from cpod_common.world.give_way import INF, clear_time, must_wait_for, stop_point

LENGTH = 4.5


def test_a_vehicle_stops_before_the_zone_until_it_has_committed_to_it():
    # zone entered at 50 m, stop 1 m before it by the front: 50 - 1 - 2.25
    assert stop_point(10.0, 5.0, LENGTH, 50.0, 1.0, 6.0) == pytest.approx(46.75)
    assert stop_point(47.3, 0.0, LENGTH, 50.0, 1.0, 6.0) == INF  # past the stop point by more than 0.5 m
    # at 20 m/s it needs 33.3 m to stop at 6 m/s²; 30 m are left: too late, it goes on
    assert stop_point(46.75 - 30.0, 20.0, LENGTH, 50.0, 1.0, 6.0) == INF
    assert stop_point(46.75 - 30.0, 20.0, LENGTH, 50.0, 1.0, INF) == pytest.approx(46.75)  # the model's: always


def test_the_time_to_clear_the_zone_is_the_kinematics_of_accelerating_to_the_cap():
    # from rest, 1.5 m/s², rear past the exit at 60 m from 10 m: 52.25 m
    d = 60.0 - 10.0 + 0.5 * LENGTH
    assert clear_time(10.0, 0.0, LENGTH, 60.0, 1.5, INF) == pytest.approx(math.sqrt(2.0 * d / 1.5))
    # capped at 5 m/s: 3.33 s to reach it over 8.33 m, the rest at 5 m/s
    assert clear_time(10.0, 0.0, LENGTH, 60.0, 1.5, 5.0) == pytest.approx(5.0 / 1.5 + (d - 25.0 / 3.0) / 5.0)
    assert clear_time(70.0, 3.0, LENGTH, 60.0, 1.5, 5.0) == 0.0  # already clear


@pytest.mark.parametrize("s_other, v_other, waits", [
    (30.0, 10.0, True),    # its front reaches the zone (entry 50 m) in 1.78 s: under 3 s to clear + 2 s
    (0.0, 10.0, True),     # in 4.78 s: still under 5 s
    (0.0, 8.0, False),     # in 5.97 s: the yielding vehicle is through by then
    (-40.0, 20.0, False),  # 90 m from the entry: farther than the approach distance (80 m)
    (63.0, 1.0, True),     # its centre past the exit (62 m), its rear (60.75 m) not yet
    (65.0, 1.0, False),    # its rear past the exit
    (55.0, 0.0, True),     # standing in the zone
])
def test_who_makes_a_yielding_vehicle_wait(s_other, v_other, waits):
    assert must_wait_for(s_other, v_other, 0.5 * LENGTH, 50.0, 62.0, 3.0, 0.0, 80.0, 2.0) == waits


def test_the_planner_compiles_the_same_rule_and_gets_the_same_bits():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        s, v, enter, ex, o_s, o_v = rng.uniform([-20, 0, 0, 0, -100, 0], [80, 25, 60, 20, 120, 25])
        ex += enter
        for max_decel, v_max in ((6.0, 10.0), (INF, INF)):
            assert kernels._stop_point(s, v, LENGTH, enter, 1.0, max_decel) == stop_point(s, v, LENGTH, enter, 1.0,
                                                                                          max_decel)
            t = clear_time(s, v, LENGTH, ex, 1.5, v_max)
            assert kernels._clear_time(s, v, LENGTH, ex, 1.5, v_max) == t
            for half, margin in ((0.0, 2.5), (0.5 * LENGTH, 0.0)):
                assert kernels._must_wait_for(o_s, o_v, half, enter, ex, t, margin, 80.0, 2.0) == must_wait_for(
                    o_s, o_v, half, enter, ex, t, margin, 80.0, 2.0)
