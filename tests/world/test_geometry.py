import numpy as np
import pytest
from hypothesis import given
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
