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


def placed(scenario, **poses):
    """A world of ``scenario`` with the named vehicles moved to ``(x, y, heading)`` (standing), the others far off."""
    from cpod_common.world.kinematics import CarState

    world = World(scenario, scenario.draw(0))
    for k, vid in enumerate(world.ids):
        world.states[vid] = CarState(*(poses.get(vid) or (500.0 + 50.0 * k, 500.0, 0.0)), 0.0)
    return world


def test_two_cars_side_by_side_at_a_crossing_are_a_near_miss_not_a_collision(t_junction):
    ego, hidden = t_junction.vehicle("ego"), t_junction.vehicle("hidden")
    assert ego.route != hidden.route
    gap = 0.3  # [m] between their sides
    world = placed(t_junction, ego=(0.0, 0.0, 0.0), hidden=(0.0, (ego.width + hidden.width) / 2 + gap, 0.0))
    assert world.clearance("ego", "hidden") == pytest.approx(gap)
    centres = (ego.width + hidden.width) / 2 + gap - (ego.length + hidden.length) / 2  # the old centre distance
    assert centres < -1.0  # read as deep overlap
    assert world.footprint_gaps("ego")["hidden"] == pytest.approx(gap)
    # crossing: the hidden car's nose 0.5 m from the ego's flank
    world = placed(t_junction, ego=(0.0, 0.0, np.pi / 2), hidden=(-ego.width / 2 - 0.5 - hidden.length / 2, 0.0, 0.0))
    assert world.clearance("ego", "hidden") == pytest.approx(0.5)
    assert world.clearance("hidden", "ego") == pytest.approx(0.5)


def test_footprint_gaps_name_every_other_road_user_and_go_negative_in_contact(t_junction):
    world = placed(t_junction, ego=(0.0, 0.0, 0.0), iov=(20.0, 0.0, 0.0), hidden=(1.0, 1.0, np.pi / 2))
    gaps = world.footprint_gaps("ego")
    assert set(gaps) == set(world.ids) - {"ego"}
    ego, iov = t_junction.vehicle("ego"), t_junction.vehicle("iov")
    assert gaps["iov"] == pytest.approx(20.0 - (ego.length + iov.length) / 2)
    assert gaps["hidden"] < 0.0  # overlapping
    world.step({})  # standing still, held controls: the contact is found
    assert world.contacts == (("ego", "hidden"),) and world.ego_collided()
    # along a shared route the clearance is still the route's bumper-to-bumper gap
    assert world.clearance("ego", "iov") == pytest.approx(world.s["iov"] - world.s["ego"] - (ego.length + iov.length) / 2)
