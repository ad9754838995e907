"""The driver model in the in-process world: giving way at the T-junction and stopping behind a stopped car."""

import dataclasses

import pytest

from cpod_common.world.intention import Intention
from cpod_common.world.scenarios import Trial
from cpod_common.runner.simulation import Simulation


def run_with(scenario, seed, **intentions):
    """Run a trial of ``scenario`` with some intentions forced, every vehicle on the driver model."""
    drawn = scenario.draw(seed)
    trial = Trial(seed, {vid: dataclasses.replace(v, intention=Intention[intentions[vid]]) if vid in intentions else v
                         for vid, v in drawn.vehicles.items()})
    sim = Simulation(scenario, seed, trial=trial)
    yielded = []
    result = sim.run(lambda s, c: yielded.append(s.agents["iov"].model.yielding))
    return sim, result, yielded


def entered_zone_tick(sim, result, vid, route_id):
    zone = sim.scenario.network.conflicts_on(route_id)[0]
    enter = zone.on(route_id)[0]
    return next(i for i, _ in enumerate(result.trajectory) if sim_s(sim, result, vid, i) >= enter)


def sim_s(sim, result, vid, i):
    route = sim.world.routes[vid]
    x, y, _ = result.trajectory[i][vid]
    return route.project((x, y))[0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_normal_iov_gives_way_to_the_main_road_vehicle(t_junction, seed):
    sim, result, yielded = run_with(t_junction, seed, iov="NORMAL", hidden="NORMAL")
    assert result.collisions == []
    assert any(yielded)
    # the hidden vehicle passes the merge zone before the IOV enters it
    zone = t_junction.network.conflicts[0]
    iov_in = entered_zone_tick(sim, result, "iov", "minor_to_east")
    hidden_out = next(i for i in range(len(result.trajectory))
                      if sim_s(sim, result, "hidden", i) > zone.on("main_east")[1])
    assert hidden_out < iov_in


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_aggressive_iov_does_not_give_way(t_junction, seed):
    sim, result, yielded = run_with(t_junction, seed, iov="AGGRESSIVE", hidden="NORMAL")
    assert not any(yielded)
    iov_in = entered_zone_tick(sim, result, "iov", "minor_to_east")
    hidden_in = entered_zone_tick(sim, result, "hidden", "main_east")
    assert iov_in < hidden_in or any("iov" in c for c in result.collisions)


def test_normal_follower_stops_behind_a_stopping_front_vehicle(single_lane):
    sim, result, _ = run_with(single_lane, 0)
    assert result.collisions == []
    last = result.trajectory[-1]
    assert last["front"][2] < 0.05 and last["iov"][2] < 0.05 and last["ego"][2] < 0.05  # all stopped
    assert sim.world.clearance("iov", "front") > 0.5
    assert sim.world.clearance("ego", "iov") > 0.5
