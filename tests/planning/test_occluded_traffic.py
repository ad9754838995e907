"""The ego's hypotheses of unseen traffic: a Poisson stream thinned where someone has looked (negative
information), moved on with its vehicles, and sampled as the first unseen vehicle the ego will meet."""

import dataclasses

import numpy as np
import pytest

from cpod_common.planning.occluded_traffic import OccludedTraffic, View
from cpod_common.planning.road_context import RoadContext
from cpod_common.world.route_visibility import RouteVisibility
from cpod_common.world.scenarios import TrafficSpec

MAIN_IN = "main_east_in"  # x from -150 to 11.75 along y = -1.75; lane position x_lane = x + 150


@pytest.fixture(scope="module")
def setting(t_junction, tmp_path_factory):
    sc = dataclasses.replace(t_junction, traffic=(TrafficSpec(MAIN_IN, 10.0, (0.0, 0.0, 1.0, 0.0)),))
    ctx = RoadContext.build(sc, cache_dir=tmp_path_factory.mktemp("ctx"))
    sight = RouteVisibility.build(sc.network, sc.sensor)
    return sc, ctx, sight


def belief(setting):
    sc, ctx, sight = setting
    return OccludedTraffic(sc, ctx, sight, "minor_to_east"), sight.route_ids.index("minor_to_east")


def minor_s(b):
    """Arc length on the minor road's route of a point ``b`` m south of the main road's centre line."""
    return 118.25 - b


def test_a_place_that_comes_into_sight_and_is_empty_holds_no_hypothesis(setting):
    traffic, minor = belief(setting)
    lane = traffic.lanes[0]
    near = (lane.x > 150.0 - 30.0) & (lane.x < 150.0)  # the 30 m west of the junction
    assert (lane.f[:, near] == 1.0).all()  # nothing looked there yet: the prior
    traffic.update(0.0, [View(minor, minor_s(40.0))])  # from 40 m back the corner building hides it
    assert (lane.f[:, near] == 1.0).mean() > 0.7
    traffic.update(0.0, [View(minor, minor_s(8.0))])  # past the corner: all 30 m in sight, and empty
    assert (lane.f[:, near] == 0.0).all()
    far = lane.x < 150.0 - 60.0  # beyond the sensor's range: still unknown
    assert (lane.f[:, far] == 1.0).all()


def test_the_cleared_stretch_drives_on_and_new_unseen_traffic_follows_it_in(setting):
    traffic, minor = belief(setting)
    lane = traffic.lanes[0]
    traffic.update(0.0, [View(minor, minor_s(8.0))])
    cleared = np.flatnonzero(lane.f[2] == 0.0)
    traffic.update(1.0, [])  # one second later, nobody looking: NORMAL traffic moved on ~10 m
    moved = np.flatnonzero(lane.f[2] == 0.0)
    assert abs((moved.min() - cleared.min()) - 10.0) <= 1.5 and moved.max() == len(lane.x) - 1
    assert (lane.f[2, : cleared.min()] == 1.0).all()  # what comes in behind it is unseen again


def test_a_vehicle_hides_the_road_behind_it_from_its_observer(setting):
    traffic, minor = belief(setting)
    lane = traffic.lanes[0]
    main = traffic.route_index("main_east")
    # an observer on the main road itself at x = -60 (lane 90 m), looking east along it, with a car at x = -40
    traffic.update(0.0, [View(main, 90.0, blockers=(110.0,))])
    assert (lane.f[:, (lane.x > 92.0) & (lane.x < 109.0)] == 0.0).all()  # in front of the car: seen
    assert (lane.f[:, (lane.x > 111.0) & (lane.x < 135.0)] == 1.0).all()  # behind it: not


def test_the_first_unseen_vehicle_is_drawn_where_the_stream_is_left(setting):
    traffic, minor = belief(setting)
    rng = np.random.default_rng(1)
    ego_xy = (1.75, -40.0)
    h = traffic.sample(rng, 4000, minor_s(38.0), ego_xy, 100.0)[0]
    existence = h.exists.mean()
    assert abs(existence - h.existence) < 0.03
    # 10 per km: the nearest to the junction within 100 m of the ego exists with about 1 - exp(-density * reach)
    assert 0.4 < existence < 0.75
    seen_so_far = h.s[h.exists]
    traffic.update(0.0, [View(minor, minor_s(8.0))])  # the 47 m west of the junction are now known empty
    h2 = traffic.sample(rng, 4000, minor_s(38.0), ego_xy, 100.0)[0]
    assert h2.existence < h.existence
    lane_x = h2.s[h2.exists]  # main_east's s is the lane position
    assert (lane_x < 150.0 - 40.0).all() and (seen_so_far > 150.0 - 40.0).any()
    assert (h2.intention[h2.exists] == 2).all() and np.allclose(h2.v[h2.exists], 10.0, atol=0.6)  # NORMAL, v_ref
