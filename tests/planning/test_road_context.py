"""The road context at a T-junction with several speed limits (tests/data/junction_with_limits.toml): learned
reference speeds, the cache, route and branch choice, lanes."""

import dataclasses
import logging
import shutil

import numpy as np
import pytest

from pathlib import Path

from cpod_common.world import scenarios
from cpod_common.planning.road_context import RoadContext, RoadContextConfig, _cache_key, _demonstrations, demonstrate, fit_gp

JUNCTION = Path(__file__).parents[1] / "data" / "junction_with_limits.toml"


@pytest.fixture(scope="session")
def junction():
    return scenarios.load(JUNCTION)


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.getbasetemp() / "cpod_cache"  # shared by the test modules: built once


@pytest.fixture(scope="session")
def road_context(junction, cache_dir):
    return RoadContext.build(junction, cache_dir=cache_dir)


def tables(ctx):
    return {k: (t.s, t.mean, t.std) for k, t in sorted(ctx.segments.items())}


def test_minor_road_straight_runs_at_its_limit_and_slows_for_the_approach(road_context):
    v = road_context.v_ref("minor_in", np.linspace(10.0, 50.0, 21))
    assert np.all(np.abs(v - 8.0) < 0.3), v
    # NORMAL drivers brake for the approach's 5 m/s over the lane's last stretch: v_ref falls to it
    end = road_context.v_ref("minor_in", np.linspace(60.0, 92.25, 20))
    assert np.all(np.diff(end) < 0.02)
    assert abs(end[-1] - 5.0) < 0.5


def test_slower_near_and_through_the_turn(road_context):
    approach = road_context.v_ref("minor_approach", np.linspace(0.0, 20.0, 21))
    turn = road_context.v_ref("minor_turn", np.linspace(0.0, 9.4, 10))
    assert np.all((approach > 3.7) & (approach < 5.4)), approach
    assert np.all(np.abs(turn - 4.0) < 0.3), turn
    assert turn.max() < road_context.v_ref("minor_in", 5.0) - 3.0


def test_main_road_at_its_limit(road_context):
    assert np.all(np.abs(road_context.v_ref("main_east_in", np.linspace(10.0, 150.0, 30)) - 10.0) < 0.3)
    assert np.all(np.abs(road_context.v_ref_route("main_east", np.linspace(10.0, 290.0, 60)) - 10.0) < 0.3)
    # after the merge the merging route accelerates out of the turn, then drives at the main road's limit
    assert abs(road_context.v_ref("main_east_out", 1.0, route_id="minor_to_east") - 4.0) < 0.7
    assert np.all(np.abs(road_context.v_ref("main_east_out", np.linspace(40.0, 140.0, 20), "minor_to_east") - 10.0) < 0.3)
    # without a route, the shared lane is the mixture of both, with their spread in its std
    pooled = road_context.v_ref("main_east_out", 1.0)
    assert 5.0 < pooled < 9.0
    assert road_context.v_ref_std("main_east_out", 1.0) > 2.0


def test_v_ref_reproduces_a_fresh_normal_driver(junction, road_context):
    cfg = road_context.config
    for rid, route in junction.network.routes.items():
        s, v = demonstrate(junction, route, 3.0, float(route.speed_limit(3.0)), cfg)
        err = np.abs(road_context.v_ref_route(rid, s) - v)
        assert err.max() < 0.6, (rid, err.max())


def test_v_ref_route_is_vectorised_across_lanes(junction, road_context):
    route = junction.network.routes["minor_to_east"]
    s = np.linspace(-5.0, route.length + 20.0, 400).reshape(20, 20)
    out = road_context.v_ref_route("minor_to_east", s)
    assert out.shape == s.shape and np.all(np.isfinite(out))
    flat = s.ravel()
    inside = (flat > 0.1) & (flat < route.length - 0.1)
    for si, vi in zip(flat[inside], out.ravel()[inside]):
        i = int(route.lane_index(si))
        lane = route.lanes[i]
        # both are grid interpolations (0.5 m): they agree to the profile's slope times half a cell
        assert abs(road_context.v_ref(lane.id, si - route.lane_start[i], "minor_to_east") - vi) < 0.15
    assert out.ravel()[0] == road_context.v_ref_route("minor_to_east", 0.0)  # clamped before the start
    std = road_context.v_ref_std_route("minor_to_east", flat)
    assert np.all(np.isfinite(std)) and np.all(std >= 0)


def test_second_build_loads_the_cache_with_identical_numbers(junction, road_context, cache_dir):
    again = RoadContext.build(junction, cache_dir=cache_dir)
    assert again.from_cache and again.cache_path == road_context.cache_path
    assert again.build_seconds < road_context.build_seconds or road_context.from_cache
    a, b = tables(road_context), tables(again)
    assert a.keys() == b.keys()
    for k in a:
        for x, y in zip(a[k], b[k]):
            assert np.array_equal(x, y)
    s = np.linspace(0, 250, 501)
    assert np.array_equal(road_context.v_ref_route("minor_to_east", s), again.v_ref_route("minor_to_east", s))


def test_a_corrupt_cache_file_is_rebuilt(junction, road_context, tmp_path, caplog):
    path = tmp_path / road_context.cache_path.name
    shutil.copy(road_context.cache_path, path)
    path.write_bytes(b"not an npz file")
    with caplog.at_level(logging.WARNING, logger="cpod_common.planning.road_context"):
        rebuilt = RoadContext.build(junction, cache_dir=tmp_path)
    assert not rebuilt.from_cache
    assert any("rebuilding" in r.message for r in caplog.records)
    for k, (s, m, sd) in tables(road_context).items():  # learning is deterministic
        assert np.array_equal(rebuilt.segments[k].mean, m) and np.array_equal(rebuilt.segments[k].std, sd)
    assert RoadContext.build(junction, cache_dir=tmp_path).from_cache  # the rebuilt file is good


def key_for(scenario, cfg):
    return _cache_key(scenario, cfg, _demonstrations(scenario, cfg))


def test_the_cache_key_follows_the_demonstrations_and_their_settings(junction, road_context):
    assert key_for(junction, RoadContextConfig()) == road_context.key
    assert key_for(junction, RoadContextConfig(demo_seed=1)) != road_context.key
    assert key_for(junction, RoadContextConfig(max_points=100)) != road_context.key
    # σ is applied at query time, not learned
    assert key_for(junction, RoadContextConfig(sigma=2.0)) == road_context.key
    # a change in the driver model changes the demonstrations, and with them the key
    slower = dataclasses.replace(junction, driver=dataclasses.replace(junction.driver, speed_gain=0.3))
    assert key_for(slower, RoadContextConfig()) != road_context.key


def test_route_and_branch_probabilities(junction, road_context):
    for lid in junction.network.lanes:
        probs = road_context.route_probabilities(lid)
        assert probs and abs(sum(probs.values()) - 1.0) < 1e-12
        branch = road_context.branch_probabilities(lid)
        assert not branch or abs(sum(branch.values()) - 1.0) < 1e-12
    assert road_context.route_probabilities("main_east_out") == {"main_east": 0.5, "minor_to_east": 0.5}
    assert road_context.route_probabilities("minor_in") == {"minor_to_east": 1.0}
    assert road_context.branch_probabilities("minor_turn") == {"main_east_out": 1.0}
    assert road_context.branch_probabilities("main_east_out") == {}  # the road ends


def test_locate(road_context):
    fix = road_context.locate(1.75 + 0.4, -100.0, np.pi / 2)
    assert fix.lane_id == "minor_in" and abs(fix.s - 20.0) < 1e-9 and abs(fix.lateral + 0.4) < 1e-9
    assert fix.routes == {"minor_to_east": 1.0} and abs(fix.route_s["minor_to_east"] - 20.0) < 1e-9
    assert road_context.locate(1.75, -100.0, -np.pi / 2) is None  # driving against the lane
    assert road_context.locate(30.0, 30.0, 0.0) is None  # off the road
    assert road_context.locate(1.75, -122.0, np.pi / 2) is None  # before the road begins
    fix = road_context.locate(-20.0, -1.75, 0.0)
    assert fix.lane_id == "main_east_in" and fix.routes == {"main_east": 1.0}
    fix = road_context.locate(30.0, -1.75, 0.0)  # after the merge: either route
    assert fix.lane_id == "main_east_out" and set(fix.routes) == {"main_east", "minor_to_east"}
    assert abs(sum(fix.routes.values()) - 1.0) < 1e-12
    fix = road_context.locate(1.75, -27.5, np.pi / 2)  # just past a lane join: the next lane
    assert fix.lane_id == "minor_approach"


def test_speed_sigma_is_v_ref_over_sigma_with_a_floor(road_context):
    sigma = road_context.config.sigma
    assert road_context.speed_sigma(8.0) == pytest.approx(8.0 / sigma)
    assert road_context.speed_sigma(0.0) == pytest.approx(road_context.config.v_ref_floor / sigma)
    assert np.all(road_context.speed_sigma(np.array([0.0, 4.0])) > 0)


def test_gp_recovers_a_smooth_function():
    rng = np.random.default_rng(3)
    x = np.sort(rng.uniform(0.0, 60.0, 100))
    y = 5.0 + np.sin(x / 8.0) + 0.1 * rng.normal(size=x.size)
    grid = np.linspace(0.0, 60.0, 121)
    mean, std, (ell, sf, sn) = fit_gp(x, y, grid, RoadContextConfig())
    assert np.max(np.abs(mean - (5.0 + np.sin(grid / 8.0)))) < 0.15
    assert 0.05 < sn < 0.2 and 3.0 < ell < 20.0
    assert np.all(std >= 0) and np.all(std < 0.2)
