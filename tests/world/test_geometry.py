import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cpod_common.world.geometry import Pose2, box_corners, boxes_overlap, otimes, relative_pose, to_frame, transform_points, wrap_angle

coord = st.floats(-1e3, 1e3, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)
poses = st.builds(Pose2, coord, coord, angle)


def close(a: Pose2, b: Pose2, tol=1e-6):
    return abs(a.x - b.x) < tol and abs(a.y - b.y) < tol and abs(float(wrap_angle(a.theta - b.theta))) < tol


@given(poses)
def test_compose_with_inverse_is_identity(p):
    assert close(p.compose(p.inverse()), Pose2())
    assert close(p.inverse().compose(p), Pose2())


@given(poses, poses, poses)
def test_compose_is_associative(a, b, c):
    assert close((a @ b) @ c, a @ (b @ c), tol=1e-5)


@given(poses, st.lists(st.tuples(coord, coord), min_size=1, max_size=20))
def test_points_to_frame_and_back(p, pts):
    pts = np.array(pts)
    np.testing.assert_allclose(transform_points(p, to_frame(p, pts)), pts, atol=1e-6)


@given(poses, poses)
def test_otimes_maps_relative_poses_into_the_receiver_frame(sender, receiver):
    # an object at the sender's own origin lands, in the receiver's frame, at Q^{[j,i]}
    q = relative_pose(sender, receiver)
    out = otimes([[0.0, 0.0, 0.0]], q)[0]
    assert close(Pose2(*out), q)
    # and going through the world gives the same as going through Q
    obj = np.array([[3.0, -2.0, 0.4]])
    world = otimes(obj, sender)
    via_q = otimes(obj, q)
    back = otimes(via_q, receiver)
    np.testing.assert_allclose(back[:, :2], world[:, :2], atol=1e-6)


def test_box_overlap():
    a = box_corners(0, 0, 0, 4.5, 1.8)[0]
    assert boxes_overlap(a, box_corners(4.0, 0.5, 0.3, 4.5, 1.8)[0])
    assert not boxes_overlap(a, box_corners(5.0, 0.0, 0.0, 4.5, 1.8)[0])
    assert not boxes_overlap(a, box_corners(0.0, 2.0, 0.0, 4.5, 1.8)[0])


def test_an_inset_moves_every_wall_inward_and_refuses_to_turn_one_around():
    from cpod_common.world.geometry import inset_polygon

    square = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 4.0], [0.0, 4.0]])
    for poly in (square, square[::-1]):  # either winding
        inner = inset_polygon(poly, 1.0)
        assert sorted(map(tuple, inner)) == [(1.0, 1.0), (1.0, 3.0), (9.0, 1.0), (9.0, 3.0)]
    outer = inset_polygon(square, -0.5)
    assert outer.min(axis=0).tolist() == [-0.5, -0.5] and outer.max(axis=0).tolist() == [10.5, 4.5]
    with pytest.raises(ValueError, match="too thin"):
        inset_polygon(square, 2.5)  # 4 m wide: walls 2.5 m in from each side cross


# ------------------------------------------------------------------------------------------ footprint gaps
from cpod_common.world.geometry import footprint_gap, footprint_gaps  # noqa: E402

place = st.floats(-100.0, 100.0, allow_nan=False)
size = st.floats(0.5, 12.0, allow_nan=False)
boxes = st.builds(lambda x, y, h, ln, w: box_corners(x, y, h, ln, w)[0], place, place, angle, size, size)


@given(boxes, boxes)
def test_the_footprint_gap_is_symmetric_and_negative_exactly_when_the_boxes_overlap(a, b):
    gap = footprint_gap(a, b)
    assert gap == pytest.approx(footprint_gap(b, a), abs=1e-9)
    assert (gap < 0.0) == boxes_overlap(a, b) or abs(gap) < 1e-9  # touching: 0 either way


@given(boxes, boxes, place, place)
def test_the_footprint_gap_does_not_change_when_both_move_together(a, b, dx, dy):
    shift = np.array([dx, dy])
    assert footprint_gap(a + shift, b + shift) == pytest.approx(footprint_gap(a, b), abs=1e-9)


@given(place, place, size, size, place, place, size, size, st.integers(0, 3))
def test_aligned_boxes_have_the_axis_aligned_gap(xa, ya, la, wa, xb, yb, lb, wb, quarter):
    a = box_corners(xa, ya, quarter * np.pi / 2, la, wa)[0]
    b = box_corners(xb, yb, 0.0, lb, wb)[0]
    if quarter % 2:  # a quarter turn swaps a's extents
        la, wa = wa, la
    gx = abs(xb - xa) - (la + lb) / 2  # per axis: > 0 apart, < 0 minus the overlap
    gy = abs(yb - ya) - (wa + wb) / 2
    want = np.hypot(max(gx, 0.0), max(gy, 0.0)) if max(gx, gy) > 0.0 else max(gx, gy)
    assert footprint_gap(a, b) == pytest.approx(want, abs=1e-9)


@given(place, place, angle, size, size, st.floats(0.05, np.pi / 2 - 0.05), st.floats(-0.99, 0.99), size, size)
def test_boxes_that_touch_have_a_gap_of_zero(x, y, heading, la, wa, tilt, along, lb, wb):
    # in a's frame: b, tilted, has its leftmost corner on a's front edge and lies ahead of it
    b = box_corners(0.0, 0.0, tilt, lb, wb)[0]
    b = b - b[np.argmin(b[:, 0])] + np.array([la / 2, along * wa / 2])
    pose = Pose2(x, y, heading)
    a_world = box_corners(x, y, heading, la, wa)[0]
    b_world = transform_points(pose, b)
    assert footprint_gap(a_world, b_world) == pytest.approx(0.0, abs=1e-9)
    # and edge to edge, side by side
    beside = transform_points(pose, box_corners(0.0, (wa + wb) / 2, 0.0, lb, wb)[0])
    assert footprint_gap(a_world, beside) == pytest.approx(0.0, abs=1e-9)


def test_footprint_gaps_by_hand():
    a = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)[0]
    # a corner of a square turned 45° points at a's front edge, 1 m ahead of it
    diamond = box_corners(2.0 + 1.0 + np.sqrt(2.0) / 2, 0.0, np.pi / 4, 1.0, 1.0)[0]
    assert footprint_gap(a, diamond) == pytest.approx(1.0)
    # overlapping by 0.3 m along x and 1 m along y: the cheapest way out is 0.3 m
    assert footprint_gap(a, box_corners(2.7, 0.5, 0.0, 2.0, 2.0)[0]) == pytest.approx(-0.3)
    # corner to corner, diagonally apart by (3, 4)
    assert footprint_gap(a, box_corners(2.0 + 3.0 + 1.0, 1.0 + 4.0 + 1.0, 0.0, 2.0, 2.0)[0]) == pytest.approx(5.0)
    # the same box: it must move by its smaller extent, 2 m
    assert footprint_gap(a, a) == pytest.approx(-2.0)
    many = footprint_gaps(a, box_corners([10.0, 0.0, 2.7], [0.0, 5.0, 0.5], 0.0, 2.0, 2.0))
    np.testing.assert_allclose(many, [7.0, 3.0, -0.3])
    with pytest.raises(ValueError, match="expected"):
        footprint_gaps(a, a)


def test_polygons_of_other_corner_counts():
    square = box_corners(0.0, 0.0, 0.0, 2.0, 2.0)[0]
    triangle = np.array([[1.0, 0.0], [4.0, -1.0], [4.0, 1.0]])  # its tip on the square's right edge
    assert footprint_gap(square, triangle) == pytest.approx(0.0, abs=1e-12)
    assert footprint_gap(square, triangle + [1.5, 0.0]) == pytest.approx(1.5)
    assert footprint_gap(triangle + [-0.25, 0.0], square) == pytest.approx(-0.25)  # the tip 0.25 m in
    hexagon = np.array([[np.cos(k * np.pi / 3), np.sin(k * np.pi / 3)] for k in range(6)]) + [4.0, 0.0]
    assert footprint_gaps(square, np.stack([hexagon, hexagon + [0.0, 10.0]])) == pytest.approx(
        [2.0, np.hypot(4.0 - np.cos(np.pi / 3) - 1.0, 10.0 - np.sin(np.pi / 3) - 1.0)])


def test_a_box_on_a_sight_line_blocks_it_and_one_beside_it_does_not():
    from cpod_common.world.geometry import segment_crosses_box

    van = (10.0, 0.0, 1.0, 0.0, 3.0, 1.1)  # 6 m by 2.2 m, along x (cos, sin of its heading)
    assert segment_crosses_box(0.0, 0.0, 20.0, 0.0, *van)  # straight through
    assert segment_crosses_box(0.0, -3.0, 20.0, 3.0, *van)  # diagonally through its middle
    assert not segment_crosses_box(0.0, 2.0, 20.0, 2.0, *van)  # passes beside it
    assert not segment_crosses_box(0.0, 0.0, 5.0, 0.0, *van)  # ends before it
    assert not segment_crosses_box(0.0, 0.0, 10.0, 0.5, *van)  # ends inside it: its own vehicle
    turned = (10.0, 0.0, 0.0, 1.0, 3.0, 1.1)  # across the line now: 2.2 m along x
    assert segment_crosses_box(0.0, 2.5, 20.0, 2.5, *turned) and not segment_crosses_box(0.0, 3.5, 20.0, 3.5, *turned)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-30, 30), min_size=4, max_size=4), st.floats(-30, 30), st.floats(-30, 30),
       st.floats(-math.pi, math.pi), st.floats(0.2, 5.0), st.floats(0.2, 3.0))
def test_the_array_test_agrees_with_the_scalar_one_and_with_sampling(ends, cx, cy, heading, hl, hw):
    from cpod_common.world.geometry import segment_crosses_box, segments_cross_box

    ax, ay, bx, by = ends
    box = (cx, cy, heading, hl, hw)
    one = segment_crosses_box(ax, ay, bx, by, cx, cy, math.cos(heading), math.sin(heading), hl, hw)
    assert bool(segments_cross_box(np.array([ax]), np.array([ay]), np.array([bx]), np.array([by]), box)[0]) == one
    # sampled along the segment: some inner point is inside the box (with a margin, where the answer is clear)
    t = np.linspace(0.0, 1.0, 2001)
    x, y = ax + t * (bx - ax), ay + t * (by - ay)
    c, s = math.cos(heading), math.sin(heading)
    u, w = (x - cx) * c + (y - cy) * s, -(x - cx) * s + (y - cy) * c
    ends_in = (abs(u[0]) < hl and abs(w[0]) < hw) or (abs(u[-1]) < hl and abs(w[-1]) < hw)
    deep = np.any((np.abs(u) < hl - 0.05) & (np.abs(w) < hw - 0.05))
    clear = not np.any((np.abs(u) < hl + 0.05) & (np.abs(w) < hw + 0.05))
    if not ends_in and deep:
        assert one
    if clear:
        assert not one
