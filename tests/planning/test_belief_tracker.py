"""Intention belief tracking, paper Eq. (7), on the T-junction's road context."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from cpod_common.planning.belief_tracker import (BeliefConfig, BeliefTracker, SpeedObservation, intention_log_likelihood,
                                        transition_matrix)
from cpod_common.world.intention import Intention
from cpod_common.planning.road_context import RoadContext
from cpod_common.world.truth import World

DT = 0.5  # the ego's decision period [s]
SENSOR_SIGMA = 0.2  # the scenario's speed noise [m/s]


@pytest.fixture(scope="session")
def road_context(t_junction, tmp_path_factory):
    return RoadContext.build(t_junction, cache_dir=tmp_path_factory.getbasetemp() / "cpod_cache")


def drive(tracker, ctx, route, s, speed_of, n, rng, vid="car"):
    """Feed ``n`` noisy observations of a vehicle on ``route`` from ``s`` [m]; ``speed_of(k, v_ref)`` its speed."""
    for k in range(n):
        v = max(speed_of(k, float(ctx.v_ref_route(route.id, s))), 0.0)
        x, y, h = route.point_at(s)
        tracker.update([(vid, float(x), float(y), float(h), v + rng.normal(0.0, SENSOR_SIGMA))])
        s += v * DT
    return s


@pytest.mark.parametrize("factor, intention", [(1.0, Intention.NORMAL), (0.0, Intention.STOPPING),
                                               (1.5, Intention.AGGRESSIVE), (0.5, Intention.HESITATING)])
def test_converges_to_the_intention_that_matches_the_speed(t_junction, road_context, factor, intention):
    route = t_junction.network.routes["minor_to_east"]
    for seed in range(5):
        tracker = BeliefTracker(road_context, "ego")
        drive(tracker, road_context, route, 20.0, lambda k, v_ref: factor * v_ref, 10, np.random.default_rng(seed))
        b = tracker.belief("car")
        assert b[intention] > 0.9, (seed, b)


def test_normal_on_the_main_road_across_the_merge(t_junction, road_context):
    route = t_junction.network.routes["main_east"]
    tracker = BeliefTracker(road_context, "ego")
    drive(tracker, road_context, route, 120.0, lambda k, v_ref: v_ref, 12, np.random.default_rng(0))  # to s≈180
    assert tracker.belief("car")[Intention.NORMAL] > 0.9
    assert tracker.route_belief("car") == {"main_east": 1.0}  # remembered from main_east_in
    assert tracker.last_fix("car").lane_id == "main_east_out"


def test_a_never_seen_vehicle_has_the_prior_and_an_unseen_one_relaxes_to_it(t_junction, road_context):
    tracker = BeliefTracker(road_context, "ego")
    assert np.array_equal(tracker.belief("hidden"), tracker.prior)
    assert np.allclose(tracker.prior, 0.25)
    route = t_junction.network.routes["minor_to_east"]
    drive(tracker, road_context, route, 20.0, lambda k, v_ref: v_ref, 10, np.random.default_rng(1))
    assert tracker.belief("car")[Intention.NORMAL] > 0.9
    for _ in range(40):
        tracker.update([])
    assert np.all(np.abs(tracker.belief("car") - 0.25) < 0.05)
    assert np.array_equal(tracker.belief("hidden"), tracker.prior)
    assert tracker.unseen_updates("car") == 40


def test_an_unseen_vehicle_keeps_its_belief_while_another_is_seen(t_junction, road_context):
    tracker = BeliefTracker(road_context, "ego", BeliefConfig(relax_rate=0.0, switch_prob=0.0))
    route = t_junction.network.routes["minor_to_east"]
    rng = np.random.default_rng(2)
    drive(tracker, road_context, route, 20.0, lambda k, v_ref: v_ref, 8, rng, vid="a")
    before = tracker.belief("a")
    drive(tracker, road_context, route, 40.0, lambda k, v_ref: 0.0, 5, rng, vid="b")
    assert np.allclose(tracker.belief("a"), before)


def test_a_normal_vehicle_that_stops_is_recognised_as_stopping(t_junction, road_context):
    route = t_junction.network.routes["minor_to_east"]
    for seed in range(5):
        tracker = BeliefTracker(road_context, "ego")
        rng = np.random.default_rng(seed)
        s = drive(tracker, road_context, route, 10.0, lambda k, v_ref: v_ref, 10, rng)
        assert tracker.belief("car")[Intention.NORMAL] > 0.9
        v0 = float(road_context.v_ref_route(route.id, s))
        # brakes at the driver model's comfortable 2.5 m/s² (stopped after ~6 updates), then stays stopped
        recognised = None
        for k in range(12):
            v = max(v0 - 2.5 * DT * (k + 1), 0.0)
            x, y, h = route.point_at(s)
            tracker.update([("car", float(x), float(y), float(h), v + rng.normal(0.0, SENSOR_SIGMA))])
            s += v * DT
            if recognised is None and tracker.belief("car")[Intention.STOPPING] > 0.8:
                recognised = k + 1
        assert recognised is not None and recognised <= 8, (seed, recognised)
        assert tracker.belief("car")[Intention.STOPPING] > 0.95


def test_the_ego_is_excluded_and_off_road_objects_are_not_observed(road_context):
    tracker = BeliefTracker(road_context, "ego")
    tracker.update([("ego", 1.75, -100.0, np.pi / 2, 8.0), ("ghost", 40.0, 40.0, 0.0, 3.0)])
    assert tracker.beliefs() == {}


def test_updates_from_the_ego_sensing_map(t_junction, road_context):
    world = World(t_junction, t_junction.draw(0))
    smap = world.sensor_frames()["ego"].map
    tracker = BeliefTracker(road_context, "ego")
    tracker.update(smap)
    beliefs = tracker.beliefs()
    assert "iov" in beliefs and "ego" not in beliefs
    assert abs(sum(beliefs["iov"]) - 1.0) < 1e-12
    assert tracker.route_belief("iov") == {"minor_to_east": 1.0}
    # the IOV drives at about v_ref there: NORMAL already leads after one update
    assert int(np.argmax(beliefs["iov"])) == Intention.NORMAL


def test_forget_and_observation_types(t_junction, road_context):
    tracker = BeliefTracker(road_context, "ego")
    tracker.update([SpeedObservation("a", 1.75, -100.0, np.pi / 2, 0.0, 0.04)])
    assert tracker.ids == ("a",)
    tracker.forget("a")
    assert tracker.ids == () and np.array_equal(tracker.belief("a"), tracker.prior)


def test_likelihood_and_transition_follow_the_paper():
    ll = intention_log_likelihood(8.0, 8.0, 2.0)
    assert int(np.argmax(ll)) == Intention.NORMAL
    assert ll[Intention.HESITATING] == pytest.approx(ll[Intention.AGGRESSIVE])  # both v_ref/2 away
    assert int(np.argmax(intention_log_likelihood(0.0, 8.0, 2.0))) == Intention.STOPPING
    assert intention_log_likelihood(np.zeros((3, 2)), np.ones((3, 2)), 0.5).shape == (3, 2, 4)
    t = transition_matrix(0.02)
    assert np.allclose(t.sum(axis=1), 1.0) and t[0, 0] == pytest.approx(0.98) and t[0, 1] == pytest.approx(0.02 / 3)
    assert np.array_equal(transition_matrix(0.0), np.eye(4))


finite = st.floats(-1e6, 1e6, allow_nan=False)
obs = st.tuples(st.sampled_from(["a", "b", "ego"]),
                st.one_of(st.just(1.75), finite), st.one_of(st.floats(-120.0, 0.0), finite),
                st.one_of(st.just(np.pi / 2), st.floats(-10.0, 10.0)),
                st.one_of(st.floats(-1.0, 30.0), st.just(float("nan")), st.just(1e300)))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.lists(obs, max_size=3), max_size=12))
def test_beliefs_are_always_a_distribution(road_context, updates):
    tracker = BeliefTracker(road_context, "ego")
    for batch in updates:
        tracker.update(batch)
        for b in tracker.beliefs().values():
            b = np.array(b)
            assert np.all(np.isfinite(b)) and np.all(b > 0) and abs(b.sum() - 1.0) < 1e-9
        assert "ego" not in tracker.beliefs()
