"""Map merging, paper Eq. (1): neighbour maps re-expressed in the receiver's frame, union by id, fusion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cpod_common.wire import messages
from cpod_common.world.geometry import Pose2, otimes, wrap_angle
from cpod_common.wire.messages import ObjectState, SensingMap, SensorSpec
from cpod_common.world.perception import (
    extended_map_world,
    fuse_states,
    map_arrays,
    merge_maps,
    to_world,
    transform_map,
)
from cpod_common.world.sensing import Fleet, Occluders, SensorConfig, sense, to_sensing_map

SENSOR = SensorConfig()
EXACT = SensorConfig(sigma_xy=0.0, sigma_heading=0.0, sigma_speed=0.0)


def street_scene(frame: Pose2 = Pose2()) -> Fleet:
    """Ego A behind truck B, which hides C ahead; D off to the side is seen by both. ``frame`` moves it all."""
    local = np.array([[0.0, 0.0, 0.0], [12.0, 0.0, 0.0], [30.0, 0.0, 0.1], [18.0, 9.0, -1.5]])
    world = otimes(local, frame)
    return Fleet(
        ids=("A", "B", "C", "D"),
        x=world[:, 0],
        y=world[:, 1],
        heading=world[:, 2],
        speed=[8.0, 8.0, 3.0, 5.0],
        length=[4.6, 10.0, 4.6, 4.6],
        width=[1.9, 3.0, 1.9, 1.9],
    )


def maps_of(fleet: Fleet, sensor: SensorConfig, seed: int, t=(1.0, 1.0)):
    batch = sense(fleet, Occluders.none(), sensor, np.random.default_rng(seed), observers=[0, 1])
    a, b = batch[0], batch[1]
    pose = fleet.poses
    map_a = to_sensing_map(a, "A", 10, t[0], pose[0], sensor)
    map_b = to_sensing_map(b, "B", 10, t[1], pose[1], sensor)
    return map_a, map_b


FRAMES = [Pose2(), Pose2(100.0, -40.0, 2.5), Pose2(-7.0, 3.0, -3.0)]


@pytest.mark.parametrize("frame", FRAMES)
def test_hidden_target_appears_at_its_true_world_position(frame):
    fleet = street_scene(frame)
    map_a, map_b = maps_of(fleet, SENSOR, seed=1)
    assert "C" not in [o.id for o in map_a.objects]  # hidden by the truck
    assert "C" in [o.id for o in map_b.objects]
    merged = merge_maps(map_a, [map_b])
    assert merged.sender == "A" and merged.ref_pose == map_a.ref_pose
    ids, world = to_world(merged)
    c = world[ids.index("C")]
    truth = np.array([fleet.x[2], fleet.y[2], fleet.heading[2]])
    assert np.hypot(*(c[:2] - truth[:2])) < 5 * SENSOR.sigma_xy * np.sqrt(2)
    assert abs(wrap_angle(c[2] - truth[2])) < 5 * SENSOR.sigma_heading * np.sqrt(2)


@pytest.mark.parametrize("frame", FRAMES)
def test_exact_maps_merge_exactly(frame):
    fleet = street_scene(frame)
    merged = extended_map_world(*(lambda a, b: (a, [b]))(*maps_of(fleet, EXACT, seed=0)))
    assert list(merged) == ["B", "C", "D"]  # sorted; the receiver A is not in its own map
    for k, vid in enumerate(fleet.ids):
        if vid in merged:
            np.testing.assert_allclose(merged[vid][:2], [fleet.x[k], fleet.y[k]], atol=1e-9)
            assert abs(wrap_angle(merged[vid][2] - fleet.heading[k])) < 1e-9


def test_duplicate_is_fused_with_smaller_covariance():
    fleet = street_scene(Pose2(5.0, 5.0, 0.9))
    map_a, map_b = maps_of(fleet, SENSOR, seed=2)
    merged = merge_maps(map_a, [map_b])
    cov = {o.id: np.array(o.cov).reshape(4, 4) for o in merged.objects}
    single = SENSOR.covariance()
    # D is reported by both: P = (P1⁻¹ + P2⁻¹)⁻¹ = P1 / 2 for equal isotropic covariances
    np.testing.assert_allclose(cov["D"], single / 2, atol=1e-9)  # up to COV_FLOOR
    assert np.all(np.linalg.eigvalsh(single - cov["D"]) > 0)
    np.testing.assert_allclose(cov["C"], single, atol=1e-12)  # one report, kept as is
    # the fused D lies between its two reports, in A's frame
    a_d = next(o for o in map_a.objects if o.id == "D")
    b_d = next(o for o in transform_map(map_b, map_a.ref_pose).objects if o.id == "D")
    d = next(o for o in merged.objects if o.id == "D")
    mean = [(a_d.x + b_d.x) / 2, (a_d.y + b_d.y) / 2, (a_d.speed + b_d.speed) / 2]
    np.testing.assert_allclose([d.x, d.y, d.speed], mean)


def test_covariance_weighting_and_rotation():
    spec = SensorSpec(50.0, 2 * np.pi)
    def obj(x, var):
        cov = np.diag([var, 4 * var, 0.01, 0.04])
        return ObjectState("T", x, 0.0, 0.0, 1.0, 4.6, 1.9, tuple(cov.ravel()), 0)

    own = SensingMap("R", 0, 0.0, (0.0, 0.0, 0.0), spec, (obj(10.0, 0.1),))
    # sender S at (10, -10) facing +y reports T at 10 m ahead (world (10, 0)), with a 9x larger variance
    other = SensingMap("S", 0, 0.0, (10.0, -10.0, np.pi / 2), spec, (obj(10.4, 0.9),))
    fused = merge_maps(own, [other]).objects[0]
    # S's report is at world (10, 0.4), heading pi/2; check against the information form by hand
    p1 = np.diag([0.1, 0.4, 0.01, 0.04])
    p2 = np.diag([3.6, 0.9, 0.01, 0.04])  # S's (x, y) variances swap under the 90° rotation
    x1, x2 = np.array([10.0, 0.0, 0.0, 1.0]), np.array([10.0, 0.4, np.pi / 2, 1.0])
    p = np.linalg.inv(np.linalg.inv(p1) + np.linalg.inv(p2))
    x = p @ (np.linalg.inv(p1) @ x1 + np.linalg.inv(p2) @ x2)
    np.testing.assert_allclose([fused.x, fused.y, fused.heading, fused.speed], x, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.array(fused.cov).reshape(4, 4), p, rtol=1e-6, atol=1e-12)


def test_heading_fusion_wraps_around_pi():
    cov = np.diag([0.1, 0.1, 0.01, 0.1])
    states = np.array([[0, 0, np.pi - 0.02, 1], [0, 0, -np.pi + 0.04, 1]], dtype=float)
    x, p = fuse_states(states, np.stack([cov, cov]))
    assert abs(wrap_angle(x[2] - (np.pi + 0.01))) < 1e-9
    assert -np.pi <= x[2] < np.pi


def test_singular_covariances_are_floored():
    states = np.array([[1.0, 2.0, 0.3, 4.0], [3.0, 2.0, 0.5, 6.0]])
    x, p = fuse_states(states, np.zeros((2, 4, 4)))
    np.testing.assert_allclose(x, [2.0, 2.0, 0.4, 5.0])
    assert np.all(np.isfinite(p))


def test_receiver_dropped_sender_kept_and_ids_sorted():
    fleet = street_scene()
    map_a, map_b = maps_of(fleet, SENSOR, seed=3)
    assert "A" in [o.id for o in map_b.objects]  # B sees A behind it
    merged = merge_maps(map_a, [map_b, map_a])  # the receiver's own map among the others is ignored
    ids = [o.id for o in merged.objects]
    assert ids == sorted(ids) == ["B", "C", "D"]
    # a lone neighbour map: the union only, so the sender B is absent if nobody reports it
    empty_own = SensingMap("A", 0, 1.0, map_a.ref_pose, map_a.sensor, ())
    assert [o.id for o in merge_maps(empty_own, [map_b]).objects] == ["C", "D"]
    assert merge_maps(empty_own, []).objects == ()


def test_neighbour_staleness_ages_its_objects():
    fleet = street_scene()
    map_a, map_b = maps_of(fleet, SENSOR, seed=4, t=(1.0, 0.8))
    merged = {o.id: o for o in merge_maps(map_a, [map_b]).objects}
    assert merged["C"].age_ms == 200  # only B saw it, 200 ms earlier
    assert merged["D"].age_ms == 0  # A's own fresh report


def test_merge_is_deterministic_and_wire_valid():
    fleet = street_scene(Pose2(1.0, 2.0, 0.3))
    m1 = merge_maps(*(lambda a, b: (a, [b]))(*maps_of(fleet, SENSOR, seed=5)))
    m2 = merge_maps(*(lambda a, b: (a, [b]))(*maps_of(fleet, SENSOR, seed=5)))
    assert m1 == m2
    assert messages.decode(messages.encode(m1)) == m1


# --------------------------------------------------------------------------------------------- property


finite = st.floats(-200.0, 200.0, allow_nan=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False, exclude_max=True)
pose = st.tuples(finite, finite, angle)


@st.composite
def sensing_maps(draw):
    n = draw(st.integers(0, 6))
    objects = []
    for k in range(n):
        x, y, h = draw(pose)
        a = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=16, max_size=16))).reshape(4, 4)
        cov = a @ a.T + 1e-3 * np.eye(4)  # symmetric positive definite
        objects.append(ObjectState(f"o{k}", x, y, h, draw(st.floats(0.0, 30.0)), 4.6, 1.9, tuple(cov.ravel()), 0))
    return SensingMap("S", 1, 0.5, draw(pose), SensorSpec(50.0, 2 * np.pi), tuple(objects))


@settings(max_examples=60, deadline=None)
@given(sensing_maps(), pose)
def test_transform_to_another_frame_and_back_is_identity(smap, other):
    there = transform_map(smap, other)
    assert there.ref_pose == tuple(float(v) for v in other)
    back = transform_map(there, smap.ref_pose)
    a, b = map_arrays(smap), map_arrays(back)
    assert a.ids == b.ids
    np.testing.assert_allclose(b.state[:, [0, 1, 3]], a.state[:, [0, 1, 3]], atol=1e-9)
    np.testing.assert_allclose(wrap_angle(b.state[:, 2] - a.state[:, 2]), 0.0, atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, atol=1e-9)
    # and the world positions never change with the frame they are expressed in
    np.testing.assert_allclose(to_world(there)[1][:, :2], to_world(smap)[1][:, :2], atol=1e-8)
