"""Local sensing maps: visibility (occlusion by buildings and vehicles, range, field of view) and noise."""

from __future__ import annotations

import numpy as np
import pytest

from cpod_common.wire import messages
from cpod_common.world.geometry import Pose2, box_corners, to_frame, wrap_angle
from cpod_common.world.sensing import (
    Fleet,
    LocalisationConfig,
    Occluders,
    SensorConfig,
    own_state_noise,
    sense,
    to_sensing_map,
    visibility,
    visible_pairs,
)

CAR = (4.6, 1.9)  # length, width [m]
TRUCK = (10.0, 3.0)
EXACT = SensorConfig(sigma_xy=0.0, sigma_heading=0.0, sigma_speed=0.0)


def make_fleet(*vehicles) -> Fleet:
    """vehicles: (x, y, heading[, (length, width)[, speed]]); ids v0, v1, ..."""
    rows = [tuple(v) + (CAR, 10.0)[len(v) - 3 :] for v in vehicles]
    return Fleet(
        ids=tuple(f"v{k}" for k in range(len(rows))),
        x=[r[0] for r in rows],
        y=[r[1] for r in rows],
        heading=[r[2] for r in rows],
        speed=[r[4] for r in rows],
        length=[r[3][0] for r in rows],
        width=[r[3][1] for r in rows],
    )


def square(cx, cy, half, clockwise=False):
    p = np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])
    return p[::-1] if clockwise else p


def sees(fleet, occluders, i, j, sensor=EXACT) -> bool:
    return bool(visibility(fleet, occluders, sensor)[i, j])


# --------------------------------------------------------------------------------------------- synthetic scenes


def test_clear_line_of_sight_is_seen():
    fleet = make_fleet((0, 0, 0), (30, 0, np.pi))
    assert sees(fleet, Occluders.none(), 0, 1) and sees(fleet, Occluders.none(), 1, 0)


@pytest.mark.parametrize("clockwise", [False, True])
def test_building_between_hides_target(clockwise):
    fleet = make_fleet((0, 0, 0), (30, 0, 0), (0, 20, 0))
    occ = Occluders.from_polygons([square(15, 0, 5, clockwise)])
    assert not sees(fleet, occ, 0, 1) and not sees(fleet, occ, 1, 0)
    assert sees(fleet, occ, 0, 2)  # off to the side, clear


def test_free_wall_segments_also_block():
    fleet = make_fleet((0, 0, 0), (30, 0, 0))
    wall = Occluders.from_edges([[[15, -5], [15, 5]]])  # not a closed polygon: no back-face culling
    assert not sees(fleet, wall, 0, 1) and not sees(fleet, wall, 1, 0)


def test_vehicle_footprint_between_hides_target():
    # the paper's situation: a leading truck hides the vehicle ahead of it; the truck itself is seen
    fleet = make_fleet((0, 0, 0), (12, 0, 0, TRUCK), (28, 0, 0))
    assert not sees(fleet, Occluders.none(), 0, 2)
    assert sees(fleet, Occluders.none(), 0, 1)
    assert sees(fleet, Occluders.none(), 1, 2)


def test_a_silhouette_corner_in_view_is_enough():
    # centre hidden behind the truck, but the outer front-left corner peeks past it
    fleet = make_fleet((0, 0, 0), (10, 0, 0, TRUCK), (25, 6.5, 0))
    assert sees(fleet, Occluders.none(), 0, 2)


def test_out_of_range_is_not_seen():
    sensor = SensorConfig(range_m=50.0)
    fleet = make_fleet((0, 0, 0), (49.5, 0, 0), (0, 50.5, 0))
    vis = visibility(fleet, Occluders.none(), sensor)
    assert vis[0, 1] and not vis[0, 2]


def test_field_of_view_is_centred_on_heading():
    sensor = SensorConfig(fov_rad=np.pi / 2)
    h = 0.8  # observer heading [rad]
    rel = [(20, h + 0.0), (20, h + 0.75), (20, h - 0.75), (20, h + 0.82), (20, h + np.pi)]  # (distance, bearing)
    fleet = make_fleet((0, 0, h), *[(d * np.cos(b), d * np.sin(b), 0) for d, b in rel])
    vis = visibility(fleet, Occluders.none(), sensor)[0, 1:]
    assert vis.tolist() == [True, True, True, False, False]


def test_observer_never_sees_itself():
    fleet, occ = random_scene(np.random.default_rng(3), 12, 3)
    vis = visibility(fleet, occ, SensorConfig())
    assert not vis[np.arange(len(fleet)), np.arange(len(fleet))].any()


def test_observers_subset_matches_full_rows():
    fleet, occ = random_scene(np.random.default_rng(4), 15, 4)
    full = visibility(fleet, occ, SensorConfig())
    sub = visibility(fleet, occ, SensorConfig(), observers=[7, 2, 11])
    np.testing.assert_array_equal(sub, full[[7, 2, 11]])
    mask = np.zeros(len(fleet), bool)
    mask[[2, 7]] = True
    np.testing.assert_array_equal(visibility(fleet, occ, SensorConfig(), observers=mask), full[[2, 7]])


def test_degenerate_inputs():
    one = make_fleet((0, 0, 0))
    assert visibility(one, Occluders.none()).shape == (1, 1)
    assert not visibility(one, Occluders.none()).any()
    fleet = make_fleet((0, 0, 0), (10, 0, 0))
    assert visibility(fleet, Occluders.none(), observers=[]).shape == (0, 2)


# --------------------------------------------------------------------------------------------- vs. brute force


def random_scene(rng, n_vehicles, n_buildings):
    """Non-overlapping buildings (random orientation, either winding) and vehicles in a 120 m square."""
    buildings = []
    while len(buildings) < n_buildings:
        c, half = rng.uniform(-50, 50, 2), rng.uniform(3, 10)
        if all(np.hypot(*(c - b[0])) > (half + b[1]) * 1.5 + 1 for b in buildings):
            buildings.append((c, half))
    polys = []
    for c, half in buildings:
        rot = rng.uniform(0, np.pi)
        p = square(0, 0, half, clockwise=rng.random() < 0.5)
        r = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
        polys.append(p @ r.T + c)
    vehicles = []
    while len(vehicles) < n_vehicles:
        p = rng.uniform(-60, 60, 2)
        size = TRUCK if rng.random() < 0.2 else CAR
        r = 0.5 * np.hypot(*size)
        if all(np.hypot(*(p - c)) > half * np.sqrt(2) + r + 0.5 for c, half in buildings) and all(
            np.hypot(*(p - q[:2])) > r + q[2] + 0.5 for q in vehicles
        ):
            vehicles.append((p[0], p[1], r, rng.uniform(-np.pi, np.pi), size))
    fleet = make_fleet(*[(v[0], v[1], v[3], v[4]) for v in vehicles])
    return fleet, Occluders.from_polygons(polys)


def _segments_cross(p, q, a, b) -> bool:
    def orient(u, v, w):
        return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

    return orient(p, q, a) * orient(p, q, b) < 0 and orient(a, b, p) * orient(a, b, q) < 0


def brute_force_visibility(fleet, occ, sensor):
    """Reference: loops over pairs, every building edge and all four edges of every other footprint."""
    n = len(fleet)
    corners = box_corners(fleet.x, fleet.y, fleet.heading, fleet.length, fleet.width)
    vis = np.zeros((n, n), bool)
    for i in range(n):
        o = np.array([fleet.x[i], fleet.y[i]])
        for j in range(n):
            c = np.array([fleet.x[j], fleet.y[j]])
            d = c - o
            if i == j or np.hypot(*d) > sensor.range_m:
                continue
            if abs(wrap_angle(np.arctan2(d[1], d[0]) - fleet.heading[i])) > sensor.fov_rad / 2:
                continue
            rel = wrap_angle(np.arctan2(corners[j, :, 1] - o[1], corners[j, :, 0] - o[0]) - np.arctan2(d[1], d[0]))
            samples = [c, corners[j, rel.argmin()], corners[j, rel.argmax()]]
            blockers = [e for e in occ.edges]
            for k in range(n):
                if k not in (i, j):
                    blockers += [(corners[k, m], corners[k, (m + 1) % 4]) for m in range(4)]
            vis[i, j] = any(not any(_segments_cross(o, s, a, b) for a, b in blockers) for s in samples)
    return vis


@pytest.mark.parametrize("seed", range(6))
def test_matches_brute_force_on_random_scenes(seed):
    rng = np.random.default_rng(seed)
    fleet, occ = random_scene(rng, 25, 6)
    sensor = SensorConfig(range_m=60.0, fov_rad=(2 * np.pi if seed % 2 == 0 else 2.5))
    expected = brute_force_visibility(fleet, occ, sensor)
    got = visibility(fleet, occ, sensor)
    np.testing.assert_array_equal(got, expected)
    assert expected.any() and not expected.all()  # the scene is informative
    # back-face culling must not change the answer
    np.testing.assert_array_equal(visibility(fleet, Occluders.from_edges(occ.edges), sensor), expected)


def test_pairs_are_sorted_and_counted():
    fleet, occ = random_scene(np.random.default_rng(9), 20, 4)
    vp = visible_pairs(fleet, occ, SensorConfig())
    key = vp.obs * len(fleet) + vp.target
    assert np.all(np.diff(key) > 0)
    assert vp.n_candidates >= len(vp.target)


# --------------------------------------------------------------------------------------------- noise


def test_zero_sigma_gives_exact_local_states():
    fleet = make_fleet((3, -2, 0.7), (20, 10, -2.0, TRUCK, 7.5), (-15, 4, 3.0, CAR, 2.0))
    batch = sense(fleet, Occluders.none(), EXACT, np.random.default_rng(0))
    det = batch.of("v0")
    assert det.observer == "v0" and det.ids == ("v1", "v2")
    me = Pose2(fleet.x[0], fleet.y[0], fleet.heading[0])
    np.testing.assert_allclose(det.poses[:, :2], to_frame(me, fleet.positions[1:]), atol=1e-12)
    np.testing.assert_allclose(det.poses[:, 2], wrap_angle(fleet.heading[1:] - fleet.heading[0]), atol=1e-12)
    np.testing.assert_allclose(det.speeds, [7.5, 2.0])
    np.testing.assert_allclose(det.length, [10.0, 4.6])
    np.testing.assert_allclose(det.width, [3.0, 1.9])
    assert np.all(det.cov == 0)


def test_noise_statistics_match_configured_sigmas():
    sensor = SensorConfig(sigma_xy=0.3, sigma_heading=0.05, sigma_speed=0.4)
    # one observer, a ring of 40 targets that do not hide each other
    ang = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    fleet = make_fleet((0, 0, 0.4), *[(30 * np.cos(a), 30 * np.sin(a), a + 1.0) for a in ang])
    me = Pose2(0, 0, 0.4)
    truth_xy = to_frame(me, fleet.positions[1:])
    truth_h = wrap_angle(fleet.heading[1:] - 0.4)
    rng = np.random.default_rng(42)
    errs = []
    for _ in range(150):
        det = sense(fleet, Occluders.none(), sensor, rng, observers=[0])[0]
        assert len(det) == 40
        dh = wrap_angle(det.poses[:, 2] - truth_h)
        errs.append(np.column_stack([det.poses[:, :2] - truth_xy, dh, det.speeds - 10.0]))
    errs = np.concatenate(errs)  # 6000 draws
    sigma = np.array([0.3, 0.3, 0.05, 0.4])
    assert np.all(np.abs(errs.mean(axis=0)) < 4 * sigma / np.sqrt(len(errs)))  # unbiased
    np.testing.assert_allclose(errs.std(axis=0), sigma, rtol=0.05)
    np.testing.assert_allclose(det.cov[0], np.diag([0.09, 0.09, 0.0025, 0.16]))


def test_same_seed_gives_identical_maps_and_other_seeds_differ():
    fleet, occ = random_scene(np.random.default_rng(5), 20, 4)

    def maps(seed):
        batch = sense(fleet, occ, SensorConfig(), np.random.default_rng(seed))
        return [to_sensing_map(d, d.observer, 3, 0.3, (0.0, 0.0, 0.0), SensorConfig()) for d in batch]

    assert maps(11) == maps(11)
    assert maps(11) != maps(12)


def test_sense_requires_a_generator():
    with pytest.raises(ValueError):
        sense(make_fleet((0, 0, 0), (5, 0, 0)), Occluders.none(), SensorConfig(), None)


def test_own_state_noise():
    fleet = make_fleet(*[(k * 10.0, 0.0, 3.1, CAR, 5.0) for k in range(2000)])
    est = own_state_noise(fleet, np.random.default_rng(1))
    cfg = LocalisationConfig()
    err = est - np.column_stack([fleet.x, fleet.y, fleet.heading, fleet.speed])
    err[:, 2] = wrap_angle(err[:, 2])
    sigma = [cfg.sigma_xy, cfg.sigma_xy, cfg.sigma_heading, cfg.sigma_speed]
    np.testing.assert_allclose(err.std(axis=0), sigma, rtol=0.1)
    assert np.all(np.abs(est[:, 2]) <= np.pi)
    exact = own_state_noise(fleet, np.random.default_rng(1), LocalisationConfig(0.0, 0.0, 0.0))
    np.testing.assert_allclose(exact[:, :2], fleet.positions)


def test_to_sensing_map_is_a_valid_wire_message():
    fleet = make_fleet((0, 0, 0), (12, 3, 0.2, TRUCK, 0.0), (-8, -2, 1.0))
    det = sense(fleet, Occluders.none(), SensorConfig(sigma_speed=5.0), np.random.default_rng(2))[0]
    smap = to_sensing_map(det, "v0", 7, 0.7, (1.0, 2.0, 0.3), SensorConfig())
    assert smap.sender == "v0" and smap.seq == 7 and smap.ref_pose == (1.0, 2.0, 0.3)
    assert [o.id for o in smap.objects] == ["v1", "v2"]
    assert smap.sensor == messages.SensorSpec(50.0, 2 * np.pi)
    assert all(o.speed >= -1.0 and o.age_ms == 0 for o in smap.objects)
    assert messages.decode(messages.encode(smap)) == smap


def test_silhouette_corners_are_the_extreme_bearings():
    from cpod_common.world.sensing import _silhouette_corners

    rng = np.random.default_rng(8)
    boxes = [(*rng.uniform(-5, 5, 2), rng.uniform(-4, 4), (rng.uniform(3, 12), rng.uniform(1.5, 3))) for _ in range(300)]
    fleet = make_fleet(*boxes)
    tgt = np.arange(len(fleet))
    # observers outside each footprint, in every region around it
    ang, dist = rng.uniform(-np.pi, np.pi, len(fleet)), fleet.radius + rng.uniform(0.1, 20, len(fleet))
    ox, oy = fleet.x + dist * np.cos(ang), fleet.y + dist * np.sin(ang)
    (ax, ay), (bx, by) = _silhouette_corners(fleet, tgt, ox, oy)
    corners = fleet.corners()
    centre = np.arctan2(fleet.y - oy, fleet.x - ox)
    rel = wrap_angle(np.arctan2(corners[..., 1] - oy[:, None], corners[..., 0] - ox[:, None]) - centre[:, None])
    got = wrap_angle(np.stack([np.arctan2(ay - oy, ax - ox), np.arctan2(by - oy, bx - ox)], 1) - centre[:, None])
    np.testing.assert_allclose(np.sort(got, axis=1), np.stack([rel.min(1), rel.max(1)], 1), atol=1e-9)
