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
