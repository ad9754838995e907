"""The world's sensing at the T-junction, and cooperative perception's map merging on it; a pedestrian in the world:
sensed, hidden by a parked van, and colliding by its own footprint."""

import numpy as np
import pytest

from cpod_common.wire.messages import Control
from cpod_common.world.geometry import Pose2, otimes
from cpod_common.world.kinematics import CarState
from cpod_common.world.perception import merge_maps
from cpod_common.runner.simulation import Simulation
from cpod_common.world.truth import World

SEEDS = range(40)


def start_frames(scenario, seed):
    world = World(scenario, scenario.draw(seed))
    return world, world.sensor_frames()


def test_at_the_start_nobody_sees_the_hidden_vehicle(t_junction):
    for seed in SEEDS:
        _, frames = start_frames(t_junction, seed)
        ego_ids = {o.id for o in frames["ego"].map.objects}
        iov_ids = {o.id for o in frames["iov"].map.objects}
        assert "iov" in ego_ids  # the leader itself is in view
        assert "hidden" not in ego_ids and "hidden" not in iov_ids, seed  # the corner building hides the main road


def first_iov_sight(scenario, seed):
    """The world and frames of the first tick at which the IOV sees the hidden vehicle (every agent a driver)."""
    sim = Simulation(scenario, seed)
    while not sim.done():
        frames = sim.world.sensor_frames()
        if "hidden" in {o.id for o in frames["iov"].map.objects}:
            return sim.world, frames
        sim.step()
    raise AssertionError(f"seed {seed}: the IOV never saw the hidden vehicle")


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_merged_map_places_the_hidden_vehicle_at_its_true_position(t_junction, seed):
    world, frames = first_iov_sight(t_junction, seed)
    ego_map, iov_map = frames["ego"].map, frames["iov"].map
    assert "hidden" not in {o.id for o in ego_map.objects}  # the IOV sees it first
    merged = merge_maps(ego_map, [iov_map])
    obj = next(o for o in merged.objects if o.id == "hidden")
    x, y, _ = otimes([[obj.x, obj.y, obj.heading]], Pose2(*ego_map.ref_pose))[0]
    truth = world.states["hidden"]
    # sensor noise (0.2 m) plus both vehicles' localisation noise, through a 40-60 m lever arm of heading error
    assert np.hypot(x - truth.x, y - truth.y) < 2.5
    assert abs(obj.speed - truth.speed) < 1.0


def test_same_seed_same_trajectories_and_different_seeds_differ(t_junction):
    a = Simulation(t_junction, 11).run().trajectory
    b = Simulation(t_junction, 11).run().trajectory
    c = Simulation(t_junction, 12).run().trajectory
    assert a == b
    assert a != c


def test_runs_end_at_the_goal_without_collision(t_junction, single_lane):
    r = Simulation(t_junction, 0).run()
    assert r.collisions == [] and np.isfinite(r.metrics["time_to_goal_s"])
    r = Simulation(single_lane, 0).run()
    assert r.collisions == [] and r.metrics["moc_m"] > 0.5


def test_the_world_senses_a_pedestrian_unless_a_parked_van_stands_in_the_way(crosswalk):
    # the van, parked at x = 15 on the parking lane, stands on the ego's line of sight to the pedestrian at
    # (30, -8): every one of the pedestrian's sample points (its centre and its two silhouette corners) is behind it
    frames = World(crosswalk(), crosswalk().draw(0)).sensor_frames()
    assert {o.id for o in frames["ego"].map.objects} == {"van"}
    assert "ped" in {o.id for o in frames["van"].map.objects}  # in range, and the van itself has a clear view
    for moved in ({"start = { s_m = 15.0 }": "start = { s_m = 60.0 }"},  # the van parked elsewhere
                  {'route = "walk"\nstart = { s_m = 0.0 }': 'route = "walk"\nstart = { s_m = 6.0 }'}):  # it walked on
        sc = crosswalk(moved)
        seen = {o.id: o for o in World(sc, sc.draw(0)).sensor_frames()["ego"].map.objects}
        assert "ped" in seen, moved
        assert (seen["ped"].length, seen["ped"].width) == (0.5, 0.5)  # its own footprint, as sensed


def test_a_pedestrian_collides_by_its_own_footprint(crosswalk):
    sc = crosswalk()
    world = World(sc, sc.draw(0))
    i = world.ids.index("ped")
    assert (world.fleet().length[i], world.fleet().width[i]) == (0.5, 0.5)
    ped = world.states["ped"]  # standing at (30, -8)
    for offset_m in (1.2, 1.0):  # touching below a car's half width 0.9 m plus the pedestrian's 0.25 m: 1.15 m
        world.states["van"] = CarState(ped.x, ped.y + offset_m, 0.0, 0.0)  # the van broadside to it, standing
        world.step({vid: Control(vid, world.tick, 0.0, 0.0) for vid in world.ids})
    assert world.collisions == [(2, "van", "ped")]  # at 1.0 m, not at 1.2 m (a car's 1.8 m width would touch)
