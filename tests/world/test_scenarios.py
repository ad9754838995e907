import numpy as np
import pytest

from cpod_common.planning.planner_config import load_scenario
from cpod_common.world import scenarios
from cpod_common.world.scenarios import ScenarioError

GOOD = scenarios.resolve("t_junction").read_text()


def load_text(tmp_path, text, name="broken.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_scenario(p)  # the world's loader, and the [planner] table checked by the planner's config


def test_both_shipped_scenarios_load_and_are_listed():
    names = scenarios.available()
    assert {"t_junction", "single_lane"} <= set(names)
    for n in ("t_junction", "single_lane"):
        sc = scenarios.load(n)
        assert sc.ego.id == "ego"
        assert any(v.role == "iov" for v in sc.vehicles)


@pytest.mark.parametrize(
    "old, new, field, problem",
    [
        ("speed_limit_mps = 10.0", "speed_limit_mps = -3.0", "lanes[0].speed_limit_mps", "out of range"),
        ("speed_limit_mps = 10.0", 'speed_limit_mps = "fast"', "lanes[0].speed_limit_mps", "expected a number"),
        ("range_m = 50.0", "range_m = 50.0\nrange_ft = 3", "sensor", "unknown key 'range_ft'"),
        ('route = "main_east"', 'route = "nowhere"', "vehicles[2].route", "unknown route"),
        ('lanes = ["main_east_in", "main_east_out"]', 'lanes = ["main_east_in", "bogus"]', "routes[1].lanes", "unknown lane"),
        ("connected = true", "connected = 1", "vehicles[0].connected", "expected true or false"),
        ("dt_s = 0.1 ", "dt_s = 0.3 ", "sim", "whole number of ticks"),
        ('ahead_of = "ego"', 'ahead_of = "hidden"', "vehicles[1].start.ahead_of", "not a vehicle listed earlier"),
        ("uniform = [8.0, 15.0]", "uniform = [15.0, 8.0]", "vehicles[1].start.gap_m", "below the lower bound"),
        ("bandwidth_kbps = 6000.0", "bandwidth_kbps = 6000.0\nmap_period_s = 0.25", "v2v", "map_period_s (0.25) is not a whole number"),
        ("goal_margin_m = 20.0 ", "goal_margin_m = 20.0\nresolve_standstill_s = -1 ", "sim.resolve_standstill_s", "out of range"),
        ('id = "ego"', 'id = "e/go"', "vehicles[0].id", "is not an id"),
        ("[v2v]", "[planner.belief]\ntau = 1.0\n\n[v2v]", "planner.belief", "unknown key 'tau'"),
        ("[v2v]", "[planner]\nmax_trials = \"many\"\n\n[v2v]", "planner.max_trials", "expected a number"),
    ],
)
def test_a_broken_file_names_the_file_the_field_and_the_problem(tmp_path, old, new, field, problem):
    assert old in GOOD, old
    with pytest.raises(ScenarioError) as err:
        load_text(tmp_path, GOOD.replace(old, new, 1))
    msg = str(err.value)
    assert "broken.toml" in msg and field in msg and problem in msg, msg


def test_invalid_toml_and_unknown_names(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_text(tmp_path, "name = [unterminated")
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'.*t_junction"):
        scenarios.load("nope")
    with pytest.raises(ScenarioError, match="no such scenario file"):
        scenarios.load(tmp_path / "missing.toml")


def test_a_seed_selects_one_trial(t_junction):
    a, b, c = t_junction.draw(7), t_junction.draw(7), t_junction.draw(8)
    assert a == b
    assert a != c
    gaps = [t_junction.draw(s).vehicles["iov"].s - t_junction.draw(s).vehicles["ego"].s - 4.5 for s in range(50)]
    assert 8.0 <= min(gaps) and max(gaps) <= 15.0 and np.std(gaps) > 0.5


def test_the_single_lane_front_vehicle_stops_mid_run(single_lane):
    front = single_lane.draw(3).vehicles["front"]
    assert front.intention_at(0.0).name == "NORMAL"
    assert 4.0 <= front.switch_time <= 7.0
    assert front.intention_at(front.switch_time + 0.1).name == "STOPPING"


def test_the_lossy_t_junction_is_the_t_junction_but_for_its_link(t_junction):
    lossy = scenarios.load("t_junction_lossy")
    assert (lossy.link.loss, lossy.link.delay_ms) == (0.3, 200.0)
    assert (lossy.sim, lossy.sensor, lossy.vehicles, lossy.driver, lossy.planner) == (
        t_junction.sim, t_junction.sensor, t_junction.vehicles, t_junction.driver, t_junction.planner)
    assert sorted(lossy.network.lanes) == sorted(t_junction.network.lanes)
    for lid, lane in t_junction.network.lanes.items():
        assert np.array_equal(lossy.network.lanes[lid].line.points, lane.line.points)
    assert [b.polygon.tolist() for b in lossy.network.buildings] == [b.polygon.tolist() for b in t_junction.network.buildings]


def test_maps_go_out_at_the_decision_rate_unless_the_file_says_otherwise(tmp_path, t_junction):
    assert t_junction.link.map_period_s == t_junction.sim.decision_period and t_junction.map_every == 5
    faster = load_text(tmp_path, GOOD.replace("bandwidth_kbps = 6000.0", "bandwidth_kbps = 6000.0\nmap_period_s = 0.1"))
    assert faster.map_every == 1


def test_only_the_single_lane_ends_when_resolved(t_junction, single_lane):
    assert single_lane.sim.resolve_standstill == 3.0 and t_junction.sim.resolve_standstill is None


def test_a_building_set_back_leaves_the_shipped_ones_exactly_as_drawn(t_junction, tmp_path):
    raw = scenarios.read_toml(scenarios.resolve("t_junction"))
    polygon = np.array(raw["buildings"][0]["polygon"], dtype=float)
    assert np.array_equal(t_junction.network.buildings[0].polygon, polygon)  # no setback_m: bit for bit
    raw["buildings"][0]["setback_m"] = 2.0
    moved = scenarios.from_data(raw, tmp_path / "t.toml").network.buildings[0].polygon
    assert moved[0].tolist() == [-5.5, -14.0]  # the corner at the minor road: 2 m further west and south
    raw["buildings"][0]["setback_m"] = 60.0  # the building is 108 m by 66.5 m
    with pytest.raises(ScenarioError, match=r"t\.toml: buildings\[0\]\.setback_m: an inset of 60 m turns an edge"):
        scenarios.from_data(raw, tmp_path / "t.toml")


def test_from_data_is_load_of_the_same_toml(t_junction):
    path = scenarios.resolve("t_junction")
    again = scenarios.from_data(scenarios.read_toml(path), path)
    assert again.draw(3) == t_junction.draw(3) and again.link == t_junction.link and again.name == t_junction.name
