"""The unseen vehicles of the planning context: a tracked vehicle that is out of sight drives on in the model
from where it was last seen, and is dropped where the ego would see it; a lane's hypothesis joins with draws."""

import dataclasses

import numpy as np
import pytest

from cpod_common.planning.belief_tracker import BeliefTracker, SpeedObservation
from cpod_common.planning.cpod_model import ABSENT_S, RouteTables
from cpod_common.planning.occluded_vehicles import UNSEEN_PREFIX, UnseenVehicles
from cpod_common.planning.road_context import RoadContext
from cpod_common.world.scenarios import TrafficSpec


@pytest.fixture(scope="module")
def world(t_junction, tmp_path_factory):
    sc = dataclasses.replace(t_junction, traffic=(TrafficSpec("main_east_in", 10.0, (0.0, 0.0, 1.0, 0.0)),))
    ctx = RoadContext.build(sc, cache_dir=tmp_path_factory.mktemp("ctx"))
    return sc, ctx, RouteTables.build(sc.network, ctx.v_ref_route)


def tracker_that_saw(ctx, x, speed):
    tracker = BeliefTracker(ctx, "ego")
    tracker.update([SpeedObservation("hidden", x, -1.75, 0.0, speed)])
    tracker.update([])  # the next decision: out of sight
    return tracker


def test_a_tracked_vehicle_out_of_sight_drives_on_from_where_it_was_seen(world):
    sc, ctx, tables = world
    unseen = UnseenVehicles(sc, ctx, tables, "minor_to_east", track_memory_s=6.0)
    tracker = tracker_that_saw(ctx, -60.0, 9.5)  # 62 m west of the junction, at 9.5 m/s
    ego_view = unseen.view_of("minor_to_east", 60.0, [])  # the ego far back: it sees none of the main road there
    vehicles = unseen.vehicles(np.random.default_rng(0), 100, tracker, set(), 60.0, (1.75, -60.0), ego_view, 0.5,
                               100.0)
    hidden = next(v for v in vehicles if v.id == "hidden")
    route, s, v, intention = hidden.samples
    assert (route == tables.route_ids.index("main_east")).all()
    # 0.5 s on from lane s = 90 m: NORMAL draws about 4.7 m further, STOPPING ones less far and slower
    normal, stopping = intention == 2, intention == 0
    assert normal.any() and stopping.any()  # the tracker's belief after one look is still spread
    assert np.allclose(s[normal], 90.0 + 0.5 * 9.5, atol=0.3)
    assert (s[stopping] < s[normal].min()).all() and (v[stopping] < v[normal].min()).all()
    assert any(v.id.startswith(UNSEEN_PREFIX) for v in vehicles)  # and the main road's hypothesis


def test_a_tracked_vehicle_where_the_ego_now_sees_nothing_is_dropped(world):
    sc, ctx, tables = world
    unseen = UnseenVehicles(sc, ctx, tables, "minor_to_east", track_memory_s=6.0)
    tracker = tracker_that_saw(ctx, -20.0, 9.5)
    ego_view = unseen.view_of("minor_to_east", 118.25 - 8.0, [])  # past the corner: the 47 m west are in sight
    vehicles = unseen.vehicles(np.random.default_rng(0), 100, tracker, set(), 110.25, (1.75, -9.75), ego_view, 0.5,
                               100.0)
    assert "hidden" not in {v.id for v in vehicles}
    # nor is it kept once unseen for longer than the memory
    old = tracker_that_saw(ctx, -60.0, 9.5)
    for _ in range(12):
        old.update([])
    far_view = unseen.view_of("minor_to_east", 60.0, [])
    assert "hidden" not in {v.id for v in unseen.vehicles(np.random.default_rng(0), 100, old, set(), 60.0,
                                                          (1.75, -60.0), far_view, 0.5, 100.0)}


def test_a_lane_hypothesis_is_absent_in_the_draws_that_hold_no_vehicle(world):
    sc, ctx, tables = world
    unseen = UnseenVehicles(sc, ctx, tables, "minor_to_east", track_memory_s=6.0)
    ego_view = unseen.view_of("minor_to_east", 60.0, [])
    unseen.update(0.5, [ego_view])
    (h,) = [v for v in unseen.vehicles(np.random.default_rng(3), 400, BeliefTracker(ctx, "ego"), set(), 60.0,
                                        (1.75, -60.0), ego_view, 0.5, 100.0) if v.id.startswith(UNSEEN_PREFIX)]
    route, s, v, intention = h.samples
    absent = s == ABSENT_S
    assert absent.any() and (~absent).any() and (v[absent] == 0).all() and (v[~absent] > 9.0).all()
