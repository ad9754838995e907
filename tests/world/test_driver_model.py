"""The driver model in the in-process world: giving way at the T-junction, stopping behind a stopped car, stopping
for a while and driving on, and a pedestrian walking a crosswalk."""

import dataclasses

import numpy as np
import pytest

from cpod_common.world import scenarios
from cpod_common.world.intention import Intention
from cpod_common.world.scenarios import Trial
from cpod_common.world.truth import World
from cpod_common.runner.simulation import Simulation
from cpod_common.runner.vehicle_agent import DriverAgent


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
    """The front vehicle stands for a while: the IOV and the ego come (nearly) to a stand behind it, keep their
    gaps, and follow it again to the ego's goal when it drives on."""
    sim, result, _ = run_with(single_lane, 0)
    assert result.collisions == [] and result.end_reason == "goal"
    slowest = {vid: min(tick[vid][2] for tick in result.trajectory) for vid in ("front", "iov", "ego")}
    assert slowest["front"] < 0.05 and slowest["iov"] < 0.3 and slowest["ego"] < 0.3
    assert result.metrics["moc_m"] > 0.5


def drive(scenario, seconds: float, on_tick=None):
    """Every vehicle of ``scenario`` (its seed-0 trial) a DriverAgent in the World, for ``seconds``."""
    trial = scenario.draw(0)
    world = World(scenario, trial)
    agents = {vid: DriverAgent(vid, scenario, trial.vehicles[vid]) for vid in world.ids}
    for _ in range(round(seconds / scenario.sim.dt)):
        frames = world.sensor_frames()
        world.step({vid: a.act(frames[vid]) for vid, a in agents.items()})
        if on_tick is not None:
            on_tick(world)
    return world


def test_a_pedestrian_walks_its_crosswalk_at_the_lane_speed(crosswalk):
    sc = crosswalk()  # the pedestrian stands at the crosswalk's southern end, NORMAL: it walks at 1.4 m/s
    track = []  # (t, s, lateral offset, speed) of the pedestrian per tick
    walk = sc.network.routes["walk"]

    def record(world):
        st = world.states["ped"]
        track.append((world.t, world.s["ped"], walk.project((st.x, st.y))[1], st.speed))

    world = drive(sc, 11.0, record)
    t, s, lateral, speed = map(np.array, zip(*track))
    cruising = t >= 6.0
    assert abs(speed[cruising].mean() - 1.4) < 0.02 and np.abs(speed[cruising] - 1.4).max() < 0.06
    ds_dt = (s[-1] - s[cruising][0]) / (t[-1] - t[cruising][0])
    assert abs(ds_dt - 1.4) < 0.02  # along its lane, at its lane's speed
    assert np.abs(lateral).max() < 0.05  # pure pursuit keeps it on the crosswalk at a walking pace
    assert 11.5 < s[-1] < 14.0 and world.collisions == []
    assert world.states["ego"].speed == 0.0 and world.s["van"] == 15.0  # the others stood still


def test_a_vehicle_that_stops_for_a_while_drives_on(single_lane, tmp_path):
    # STOPPING for 10 s from 2 s: the front vehicle brakes from about 10 m/s (to below 0.1 m/s by 7 s after the
    # switch, the driver's speed tracking), stands, and from 12 s drives on at its drawn NORMAL
    raw = scenarios.read_toml(scenarios.resolve("single_lane"))
    raw["vehicles"][2]["switch"] = {"at_s": 2.0, "to": "STOPPING", "duration_s": 10.0}
    sc = scenarios.from_data(raw, tmp_path / "stop_and_go.toml")
    speed, told = {}, {}

    def record(world):
        speed[round(world.t, 1)] = world.states["front"].speed
        told[round(world.t, 1)] = next(v.intention for v in world.truth().vehicles if v.id == "front")

    world = drive(sc, 18.0, record)
    assert told[1.9] == "NORMAL" and told[2.0] == told[11.9] == "STOPPING" and told[12.0] == "NORMAL"
    assert max(speed[t] for t in speed if 10.0 <= t <= 12.0) < 0.05  # it stood
    assert speed[18.0] > 6.0 and speed[18.0] > speed[15.0] > speed[13.0] > 0.5  # and drives on
    assert world.collisions == []
