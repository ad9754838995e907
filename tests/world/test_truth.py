"""The world's sensing at the T-junction, and cooperative perception's map merging on it."""

import numpy as np
import pytest

from cpod_common.world.geometry import Pose2, otimes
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
