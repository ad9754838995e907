"""The grid of ``cpod sweep``: dotted keys resolved through the loader's schema, every point loaded as a file is,
and every bad ``--vary`` refused in one line that names it."""

import pytest

from cpod_common.world import scenarios
from cpod_common.runner.sweep_grid import SweepError, build_grid, parse_vary

PATH = scenarios.resolve("t_junction")


def grid(*varies):
    return build_grid(str(PATH), scenarios.read_toml(PATH), list(varies))


def test_a_point_is_the_file_with_its_keys_set():
    g = grid("vehicles.hidden.speed_mps=8:12:3", "buildings.corner_sw.setback_m=0:4:2", "planner.max_trials=10:20:2")
    points = g.points()
    assert len(points) == 12 and [p.index for p in points] == list(range(12))
    p = points[7]  # the last axis runs fastest
    assert dict(p.settings) == {"vehicles.hidden.speed_mps": 10.0, "buildings.corner_sw.setback_m": 4.0,
                                "planner.max_trials": 20}
    sc = g.scenario_at(p.settings)
    hidden = sc.vehicle("hidden")
    assert (hidden.speed.low, hidden.speed.high) == (10.0, 10.0)  # a fixed value where the file draws one
    assert sc.network.buildings[0].polygon[0].tolist() == [-7.5, -16.0]
    assert sc.planner["max_trials"] == 20
    base = scenarios.load(PATH)
    assert sc.draw(4).vehicles["ego"] == base.draw(4).vehicles["ego"]  # the same draws: paired across points


def test_tied_keys_take_one_value_and_an_integer_range_stays_integer():
    keys, values = parse_vary("lanes.main_east_in.speed_limit_mps,vehicles.hidden.speed_mps=6:14:5")
    assert keys == ("lanes.main_east_in.speed_limit_mps", "vehicles.hidden.speed_mps")
    assert values == (6, 8, 10, 12, 14)
    g = grid("lanes.main_east_in.speed_limit_mps,vehicles.hidden.speed_mps=6:14:5")
    assert [dict(p.settings)["vehicles.hidden.speed_mps"] for p in g.points()] == [6.0, 8.0, 10.0, 12.0, 14.0]
    assert all(len(set(dict(p.settings).values())) == 1 for p in g.points())
    assert parse_vary("v2v.bandwidth_kbps=100:200.5:2")[1] == (100.0, 200.5)


@pytest.mark.parametrize("vary, says", [
    ("vehicles.hidden.sped_mps=1:2:2", "--vary vehicles.hidden.sped_mps: unknown key 'sped_mps' in vehicles[]; did "
                                       "you mean 'speed_mps'?"),
    ("vehicles.hiden.speed_mps=1:2:2", "has no vehicles entry 'hiden' (its vehicles: ego, iov, hidden)"),
    ("vehicles.hidden.route=1:2:2", "--vary vehicles.hidden.route: a range of numbers cannot set it: it is a string"),
    ("sim=1:2:2", "--vary sim: 'sim' is a table; name one of its keys"),
    ("sim.max_time_s=ten:20:2", "--vary sim.max_time_s=ten:20:2: LO must be a number, got 'ten'"),
    ("sim.max_time_s=10:20:0", "--vary sim.max_time_s=10:20:0: N = 0: give at least one value"),
    ("sim.max_time_s=10:20:2.5", "N must be a whole number of values, got '2.5'"),
    ("sim.max_time_s=10:20:1", "N = 1 is one value: LO and HI must be equal"),
    ("lanes.main_east_in.priority=0:1:3", "lanes.main_east_in.priority is an integer, but the range gives"),
    ("vehicles.hidden.speed_mps=10:80:2", "at 80: " + str(PATH) + ": vehicles[2].speed_mps: 80.0 is out of range"),
    ("buildings.corner_sw.setback_m=0:60:2", "buildings[0].setback_m: an inset of 60 m turns an edge around"),
    ("planner.max_trial=1:3:2", "planner: unknown key 'max_trial'"),
    ("v2v.loss=0:0.2:2", "--vary v2v.loss=0:0.2:2: at 0.2: its V2V link has loss 0.2, which only the services' "
                         "bridge emulates"),
    ("v2v.bandwidth_kbps=100:6000:3", "--vary v2v.bandwidth_kbps=100:6000:3: a sweep runs its trials in-process, "
                                      "which does not model the link's bandwidth"),
])
def test_a_bad_vary_is_refused_naming_it(vary, says):
    with pytest.raises(SweepError) as e:
        grid(vary)
    assert says in str(e.value) and "\n" not in str(e.value)


def test_a_key_varied_twice_is_refused():
    with pytest.raises(SweepError, match="sim.max_time_s is varied twice"):
        grid("sim.max_time_s=10:20:2", "sim.max_time_s=30:40:2")
