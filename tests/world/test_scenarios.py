import copy
import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest

from cpod_common.planning.planner_config import load_scenario
from cpod_common.world import scenarios
from cpod_common.world.scenarios import ScenarioError
from cpod_common.world.sensing import Fleet, Occluders, visibility

ROOT = Path(__file__).resolve().parents[2]
GOOD = scenarios.resolve("t_junction").read_text()
IOV = 'role = "iov"'  # a line of the IOV's entry in GOOD, after which a test adds a key of that vehicle
HIDDEN = 'role = "obstacle"'  # likewise for the main-road vehicle, an obstacle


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
        # road users other than cars, the hazard flag, and the switch's timing
        (HIDDEN, HIDDEN + '\nkind = "bicycle"', "vehicles[2].kind", "'bicycle' is not one of car, pedestrian"),
        (IOV, IOV + '\nkind = "pedestrian"', "vehicles[1].kind", "a pedestrian can only be an obstacle, not role 'iov'"),
        (IOV, IOV + "\nhazard = true", "vehicles[1].hazard", "only an obstacle can be the hazard, not role 'iov'"),
        (HIDDEN, HIDDEN + '\nhazard = "yes"', "vehicles[2].hazard", "expected true or false"),
        (HIDDEN, HIDDEN + '\nswitch = { at_s = 1.0, to = "STOPPING", after = "nobody" }', "vehicles[2].switch.after",
         "'nobody' is not a vehicle listed earlier"),
        (IOV, IOV + '\nswitch = { at_s = 1.0, to = "STOPPING", after = "hidden" }', "vehicles[1].switch.after",
         "'hidden' is not a vehicle listed earlier"),
        (IOV, IOV + '\nswitch = { at_s = 1.0, to = "STOPPING", after = "ego" }', "vehicles[1].switch.after",
         "'ego' drives a route that shares no conflict zone with route 'minor_to_east'"),
        (HIDDEN, HIDDEN + '\nswitch = { at_s = 1.0, to = "STOPPING", duration_s = -2.0 }', "vehicles[2].switch.duration_s",
         "-2.0 is out of range [0.0, 3600.0]"),
        (HIDDEN, HIDDEN + '\nswitch = { at_s = 1.0, to = "STOPPING", duration_s = { uniform = [-1.0, 2.0] } }',
         "vehicles[2].switch.duration_s.uniform", "-1.0 is out of range"),
        (HIDDEN, HIDDEN + '\nswitch = { at_s = 1.0, to = "STOPPING", duraton_s = 2.0 }', "vehicles[2].switch",
         "unknown key 'duraton_s'; did you mean 'duration_s'?"),
        ('start = { ahead_of = "ego", gap_m = { uniform = [8.0, 15.0] } }', 'start = { arrive_with = "ego", eta_offset_s = 1.0 }',
         "vehicles[1].start.arrive_with", "'ego' drives a route that shares no conflict zone with route 'minor_to_east'"),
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


def test_a_run_ends_when_resolved_only_if_its_file_says_so(tmp_path):
    """Every shipped scenario has a goal (issue 25: time to goal shows what caution costs); a user's may end once
    the ego stands behind a stopped IOV."""
    assert all(scenarios.load(name).sim.resolve_standstill is None for name in scenarios.available())
    resolved = load_text(tmp_path, GOOD.replace("dt_s = 0.1", "dt_s = 0.1\nresolve_standstill_s = 3.0"))
    assert resolved.sim.resolve_standstill == 3.0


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


# What every scenario shipped (and every test scenario) drew for seeds 0-20 before kind, hazard and the switch's
# after and duration_s existed, captured at 6d35a40 with python -m tests.world.test_scenarios: keys that a file
# does not give take no draw, so those files draw exactly what they drew before.
DRAW_DIGESTS = {
    "single_lane": "79800a468b529d4149d47fb05345500740db544d36fa7d005762be0ff5037707",
    "t_junction": "ead34d3a172a8fe2ad79c7d6b45d3612b15ee8cebb97cf4838c94e413998ac52",
    "t_junction_lossy": "ead34d3a172a8fe2ad79c7d6b45d3612b15ee8cebb97cf4838c94e413998ac52",
    "tests/data/blind_crossing.toml": "3d479e608b80cd8e1b64ac89050659f8e191ed3009bdcba894eed1fb1cbb8830",
    "tests/data/junction_with_limits.toml": "b163076ff649864aca95a1fb88f568af849c85332eda31ce30fce26064ea8d6a",
    # written with issue 25, captured then: the hazards the IOV cannot signal
    "blind_junction": "9373661601de0c6077b06e0d0a5c32dab0b4ccdaac557480d27ca953dca27ce1",
    "cut_out": "310c88ee6e99bfa04df3273e78cbe5c1ac5fd78dc216cf76bace937f860509ef",
    "give_way_violator": "24ea59df6ffa0eac97a2b24fe01691b9fa61a6624c9cbb57ac959602dff03443",
}
DRAW_SEEDS = range(21)


def draws_digest(scenario) -> str:
    """A sha256 of every vehicle's drawn start, speed, intention and switch (exact reprs) for DRAW_SEEDS."""
    h = hashlib.sha256()
    for seed in DRAW_SEEDS:
        for v in scenario.draw(seed).vehicles.values():
            h.update(repr((seed, v.id, v.s, v.speed, v.intention.name, v.switch_time,
                           None if v.switch_to is None else v.switch_to.name)).encode())
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(DRAW_DIGESTS))
def test_the_shipped_scenarios_draw_what_they_drew_before(name):
    sc = scenarios.load(ROOT / name if name.endswith(".toml") else name)
    assert draws_digest(sc) == DRAW_DIGESTS[name]
    assert all(v.kind == "car" and v.hazard == (v.role == "obstacle") for v in sc.vehicles)
    if not any(v.switch_duration is not None for v in sc.vehicles):
        assert all(v.switch_until is None for seed in DRAW_SEEDS for v in sc.draw(seed).vehicles.values())


# Scenarios written with road users other than cars, scenery, or a switch after another's arrival and for a
# while: their draws are locked from when they were written (python -m tests.world.test_scenarios prints them).
NEW_KEYS_DRAW_DIGESTS = {
    "pedestrian": "8848efeb7d3b4e9bfa0f8820aaf6e2407e5b4a3d54dd3bd36435868e5060aa91",
}


@pytest.mark.parametrize("name", sorted(NEW_KEYS_DRAW_DIGESTS))
def test_the_scenarios_with_the_new_keys_draw_what_they_drew_when_written(name):
    assert draws_digest(scenarios.load(name)) == NEW_KEYS_DRAW_DIGESTS[name]


def test_every_shipped_scenario_has_its_draws_locked():
    assert set(scenarios.available()) <= set(DRAW_DIGESTS) | set(NEW_KEYS_DRAW_DIGESTS)


def test_the_pedestrian_steps_out_from_behind_the_parked_van_after_the_iov_on_a_street_with_priority():
    sc = scenarios.load("pedestrian")
    ped, van = sc.vehicle("pedestrian"), sc.vehicle("van")
    assert (ped.kind, ped.length, ped.width, ped.hazard) == ("pedestrian", 0.5, 0.5, True)
    assert (van.kind, van.length, van.width, van.hazard) == ("car", 6.0, 2.2, False)  # scenery
    # the street has the right of way over the crossing, and the parking lane is no conflict of the street's
    (zone,) = [z for z in sc.network.conflicts_on("street") if "crossing" in (z.route_a, z.route_b)]
    assert zone.priority == "street" and not any("parking" in (z.route_a, z.route_b) for z in
                                                 sc.network.conflicts_on("street"))
    for seed in DRAW_SEEDS:
        drawn = sc.draw(seed)
        p, eta = drawn.vehicles["pedestrian"], sc.eta_at_zone("iov", "crossing", drawn.vehicles)
        assert 0.6 <= p.switch_time - eta <= 0.9 and p.switch_until == pytest.approx(p.switch_time + 6.0)
        assert [p.intention_at(t).name for t in (0.0, p.switch_time, p.switch_until)] == [
            "STOPPING", "AGGRESSIVE", "STOPPING"]
    # standing, it is in the van's shadow from the street until a vehicle's centre is past x = 96.4
    x, y, h = sc.network.routes["crossing"].point_at(sc.draw(0).vehicles["pedestrian"].s)
    vx, vy, vh = sc.network.routes["parking"].point_at(100.0)

    def sees(observer_x):
        fleet = Fleet(ids=("car", "van", "pedestrian"), x=[observer_x, float(vx), float(x)], y=[0.0, float(vy), float(y)],
                      heading=[0.0, float(vh), float(h)], speed=[8.0, 0.0, 0.0], length=[4.5, 6.0, 0.5],
                      width=[1.8, 2.2, 0.5])
        return bool(visibility(fleet, Occluders.none(), observers=[0])[0, 2])

    assert not any(sees(ox) for ox in np.arange(60.0, 96.3, 0.5)) and sees(96.5) and sees(100.0)


def test_a_pedestrian_has_its_own_footprint_and_explicit_sizes_win(crosswalk):
    sc = crosswalk()
    ped, van, ego = sc.vehicle("ped"), sc.vehicle("van"), sc.vehicle("ego")
    assert (ped.kind, ped.length, ped.width) == ("pedestrian", 0.5, 0.5)
    assert (van.kind, van.length, van.width) == ("car", 4.5, 1.8)
    bigger = crosswalk({'kind = "pedestrian"': 'kind = "pedestrian"\nlength_m = 0.8\nwidth_m = 0.6'})
    assert (bigger.vehicle("ped").length, bigger.vehicle("ped").width) == (0.8, 0.6)


def test_the_hazard_is_an_obstacle_unless_the_file_says_it_is_scenery(crosswalk):
    sc = crosswalk()
    assert {v.id: v.hazard for v in sc.vehicles} == {"ego": False, "van": False, "ped": True}
    both = crosswalk({"hazard = false\n": ""})
    assert both.vehicle("van").hazard and both.vehicle("ped").hazard
    assert not crosswalk({'role = "ego"': 'role = "ego"\nhazard = false'}).vehicle("ego").hazard


def _with_switch(raw: dict, vid: str, switch: dict, tmp_path):
    raw = copy.deepcopy(raw)
    next(v for v in raw["vehicles"] if v["id"] == vid)["switch"] = switch
    return scenarios.from_data(raw, tmp_path / "switched.toml")


def test_a_switch_after_a_vehicle_counts_from_its_eta_as_arrive_with_does(t_junction, tmp_path):
    raw = scenarios.read_toml(scenarios.resolve("t_junction"))
    timed = _with_switch(raw, "hidden", {"at_s": 0.5, "to": "STOPPING", "after": "iov"}, tmp_path)
    assert timed.vehicle("hidden").switch_after == "iov"
    (zone,) = [z for z in t_junction.network.conflicts if {z.route_a, z.route_b} == {"minor_to_east", "main_east"}]
    iov_enter, hidden_enter = zone.on("minor_to_east")[0], zone.on("main_east")[0]
    offsets = []
    for seed in DRAW_SEEDS:
        before, after = t_junction.draw(seed).vehicles, timed.draw(seed).vehicles
        iov, hidden = after["iov"], after["hidden"]
        eta = max(iov_enter - iov.s, 0.0) / max(iov.speed, 0.5)
        assert hidden.switch_time == eta + 0.5 and hidden.switch_to.name == "STOPPING" and hidden.switch_until is None
        assert {k: dataclasses.replace(v, switch_time=None, switch_to=None) for k, v in after.items()} == before
        # the hidden vehicle's start is timed to arrive 2-3.5 s after the same ETA
        offsets.append((hidden_enter - hidden.s) / hidden.speed - eta)
    assert 2.0 - 1e-9 <= min(offsets) and max(offsets) <= 3.5 + 1e-9 and np.std(offsets) > 0.2


def test_a_switch_for_a_while_returns_to_the_drawn_intention_with_one_more_draw_at_the_end(single_lane, tmp_path):
    raw = scenarios.read_toml(scenarios.resolve("single_lane"))
    front_switch = raw["vehicles"][2]["switch"]
    assert "duration_s" in front_switch  # the shipped front vehicle stands for a while
    for_good = _with_switch(raw, "front", {k: v for k, v in front_switch.items() if k != "duration_s"}, tmp_path)
    durations = []
    for seed in DRAW_SEEDS:
        before, after = for_good.draw(seed).vehicles, single_lane.draw(seed).vehicles
        front = after["front"]
        assert dataclasses.replace(front, switch_until=None) == before["front"]  # the same draws, one more after
        assert {k: v for k, v in after.items() if k != "front"} == {k: v for k, v in before.items() if k != "front"}
        durations.append(front.switch_until - front.switch_time)
        assert front.intention_at(front.switch_time - 0.01).name == "NORMAL"
        assert front.intention_at(front.switch_time).name == "STOPPING"
        assert front.intention_at(front.switch_until - 0.01).name == "STOPPING"
        assert front.intention_at(front.switch_until).name == "NORMAL"
        assert before["front"].intention_at(front.switch_until + 100.0).name == "STOPPING"  # without it: for good
    assert 9.0 <= min(durations) and max(durations) <= 11.0 and np.std(durations) > 0.3


def test_a_switch_after_and_for_a_while_times_a_pedestrian_stepping_out(crosswalk):
    # the pedestrian waits at the kerb and steps out 0.3-1.0 s after the ego reaches the crossing, for 3 s
    sc = crosswalk({'kind = "pedestrian"': 'kind = "pedestrian"\nintention = { STOPPING = 1.0 }\n'
                                           'switch = { at_s = { uniform = [0.3, 1.0] }, to = "NORMAL", after = "ego", '
                                           'duration_s = 3.0 }',
                    "speed_mps = 0.0\nintention = { STOPPING = 1.0 }\n\n[[vehicles]]\nid = \"van\"":
                        "speed_mps = 8.0\n\n[[vehicles]]\nid = \"van\""})
    enter = sc.network.conflicts_on("road")[0].on("road")[0]
    for seed in range(5):
        ped = sc.draw(seed).vehicles["ped"]
        eta = enter / 8.0  # the ego starts at s = 0 at 8 m/s
        assert 0.3 <= ped.switch_time - eta <= 1.0 and ped.switch_until == ped.switch_time + 3.0
        assert [ped.intention_at(t).name for t in (eta, ped.switch_time, ped.switch_until)] == [
            "STOPPING", "NORMAL", "STOPPING"]


if __name__ == "__main__":  # print DRAW_DIGESTS and NEW_KEYS_DRAW_DIGESTS, to capture them again (only on purpose)
    for n in sorted(DRAW_DIGESTS) + sorted(NEW_KEYS_DRAW_DIGESTS):
        print(f'    "{n}": "{draws_digest(scenarios.load(ROOT / n if n.endswith(".toml") else n))}",')
