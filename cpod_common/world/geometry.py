"""SE(2) geometry: poses, composition, inverse, the paper's ``⊗`` and batch point transforms.

A pose ``(x, y, theta)`` is the frame of a body in a parent frame: position in metres, heading in radians,
counter-clockwise from the parent's x axis. Every function here is pure and works on numpy arrays, so that
sensing and map merging can transform whole maps in one call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


def wrap_angle(theta):
    """Wrap an angle (rad, scalar or array) to [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % TWO_PI - np.pi


@dataclass(frozen=True, slots=True)
class Pose2:
    """A rigid SE(2) transform: the pose of a frame in its parent frame."""

    x: float = 0.0  # [m]
    y: float = 0.0  # [m]
    theta: float = 0.0  # heading [rad]

    @classmethod
    def from_array(cls, a) -> "Pose2":
        return cls(float(a[0]), float(a[1]), float(a[2]))

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.theta], dtype=float)

    def compose(self, other: "Pose2") -> "Pose2":
        """``self ∘ other``: ``other`` expressed in ``self``'s frame, mapped to ``self``'s parent."""
        c, s = np.cos(self.theta), np.sin(self.theta)
        return Pose2(
            self.x + c * other.x - s * other.y,
            self.y + s * other.x + c * other.y,
            float(wrap_angle(self.theta + other.theta)),
        )

    def inverse(self) -> "Pose2":
        c, s = np.cos(self.theta), np.sin(self.theta)
        return Pose2(-c * self.x - s * self.y, s * self.x - c * self.y, float(wrap_angle(-self.theta)))

    def __matmul__(self, other: "Pose2") -> "Pose2":
        return self.compose(other)


def relative_pose(of: Pose2, wrt: Pose2) -> Pose2:
    """``Q^{[j,i]}``: the pose of frame ``of`` (vehicle j) with respect to frame ``wrt`` (vehicle i).

    Both are given in a common (world) frame. paper Eq. (1).
    """
    return wrt.inverse().compose(of)


def transform_points(pose: Pose2, points) -> np.ndarray:
    """Map ``(N, 2)`` points from ``pose``'s frame to its parent frame."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    c, s = np.cos(pose.theta), np.sin(pose.theta)
    out = np.empty_like(p)
    out[:, 0] = pose.x + c * p[:, 0] - s * p[:, 1]
    out[:, 1] = pose.y + s * p[:, 0] + c * p[:, 1]
    return out


def to_frame(pose: Pose2, points) -> np.ndarray:
    """Map ``(N, 2)`` points from ``pose``'s parent frame into ``pose``'s frame (inverse of transform_points)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    c, s = np.cos(pose.theta), np.sin(pose.theta)
    dx, dy = p[:, 0] - pose.x, p[:, 1] - pose.y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)


def otimes(poses, q: Pose2) -> np.ndarray:
    """The paper's ``Z ⊗ Q``: re-express ``(N, 3)`` poses of a map in the frame that ``q`` is relative to.

    ``q`` is ``Q^{[j,i]}``, the pose of the sender j in the receiver i's frame; ``poses`` are in j's frame.
    The result is in i's frame. paper Eq. (1).
    """
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    out = np.empty_like(p)
    out[:, :2] = transform_points(q, p[:, :2])
    out[:, 2] = wrap_angle(p[:, 2] + q.theta)
    return out


def rotation(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def box_corners(x, y, heading, length, width) -> np.ndarray:
    """Corners of oriented rectangles (vehicle footprints), counter-clockwise: ``(N, 4, 2)`` [m].

    Every argument is a scalar or an ``(N,)`` array; the box is centred on ``(x, y)``.
    """
    x, y, heading, length, width = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, float)) for a in (x, y, heading, length, width)))
    hl, hw = length / 2.0, width / 2.0
    local = np.stack(
        [np.stack([hl, hw], -1), np.stack([-hl, hw], -1), np.stack([-hl, -hw], -1), np.stack([hl, -hw], -1)], axis=1
    )  # (N, 4, 2)
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    out = np.empty_like(local)
    out[..., 0] = x[:, None] + c * local[..., 0] - s * local[..., 1]
    out[..., 1] = y[:, None] + s * local[..., 0] + c * local[..., 1]
    return out


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons given as ``(M, 2)`` corner arrays."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pa.max(0) < pb.min(0)) | (pb.max(0) < pa.min(0))):
            return False
    return True


def inset_polygon(polygon, distance: float) -> np.ndarray:
    """The ``(M, 2)`` polygon with every edge moved ``distance`` [m] inward (outward when negative), corners
    mitred: a building set back from the streets along all its walls. Raises ValueError when the inset turns an
    edge around (the polygon is too thin for it)."""
    p = np.asarray(polygon, dtype=float).reshape(-1, 2)
    edges = np.roll(p, -1, axis=0) - p
    area2 = float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    if area2 == 0.0 or np.any(lengths == 0.0):
        raise ValueError("the polygon has no area or a repeated corner")
    unit = edges / lengths[:, None]
    inward = np.sign(area2) * np.stack([-unit[:, 1], unit[:, 0]], axis=1)  # left of a counter-clockwise edge
    before, after = np.roll(inward, 1, axis=0), inward  # the normals of the edges into and out of each corner
    cos = np.sum(before * after, axis=1)
    if np.any(cos <= -1.0 + 1e-9):
        raise ValueError("the polygon turns back on itself")
    out = p + distance * (before + after) / (1.0 + cos)[:, None]
    moved = np.roll(out, -1, axis=0) - out
    if np.any(np.sum(moved * edges, axis=1) <= 0.0):
        raise ValueError(f"an inset of {distance:g} m turns an edge around: the polygon is too thin")
    return out


def _padded(corners: np.ndarray, m: int) -> np.ndarray:
    """``(..., M', 2)`` corners with the last repeated up to ``m``: the same polygon, with zero-length edges."""
    extra = m - corners.shape[-2]
    return corners if extra == 0 else np.concatenate([corners, np.repeat(corners[..., -1:, :], extra, -2)], -2)


def footprint_gaps(corners, others) -> np.ndarray:
    """The signed gap [m] from one convex polygon to each of N others: their smallest distance, or, where they
    overlap, minus the penetration depth (the length of the smallest translation that separates them).

    ``corners`` is ``(M, 2)``, ``others`` ``(N, K, 2)`` (a footprint of :func:`box_corners` is ``(4, 2)``); returns
    ``(N,)``. Two convex polygons are apart exactly when one of their edge normals separates them (the
    separating-axis test of :func:`boxes_overlap`), and the penetration depth is the least overlap of their
    projections on those normals; apart, the nearest points are a corner of one and an edge of the other.
    """
    a = np.asarray(corners, dtype=float)
    b = np.asarray(others, dtype=float)
    if a.ndim != 2 or a.shape[-1] != 2 or b.ndim != 3 or b.shape[-1] != 2:
        raise ValueError(f"footprint_gaps: expected (M, 2) corners and (N, K, 2) others, got {a.shape} and {b.shape}")
    n, m = len(b), max(len(a), b.shape[1])
    polys = np.empty((n, 2, m, 2))  # per pair: [a, the other], padded to as many corners
    polys[:, 0] = _padded(a, m)
    polys[:, 1] = _padded(b, m)
    edges = np.roll(polys, -1, axis=2) - polys  # (N, 2, M, 2)
    length2 = np.sum(edges * edges, axis=-1)  # (N, 2, M)
    edge = length2 > 0.0  # a padded corner's edge has no length, and no normal
    safe2 = np.where(edge, length2, 1.0)
    axes = (np.stack([-edges[..., 1], edges[..., 0]], axis=-1) / np.sqrt(safe2)[..., None]).reshape(n, 2 * m, 2)
    proj = np.einsum("npmd,nad->npam", polys, axes)  # (N, 2, axes, M): every corner of both on every axis
    hi, lo = proj.max(axis=-1), proj.min(axis=-1)
    overlap = np.where(edge.reshape(n, 2 * m), np.minimum(hi[:, 0] - lo[:, 1], hi[:, 1] - lo[:, 0]), np.inf)
    least = overlap.min(axis=1)  # < 0: the widest separation, negated; else the penetration depth
    # apart: every corner of each polygon against every edge of the other
    rel = polys[:, :, :, None, :] - polys[:, ::-1, None, :, :]  # (N, 2, corners, edges, 2)
    along = edges[:, ::-1, None, :, :]
    t = np.clip(np.sum(rel * along, axis=-1) / safe2[:, ::-1, None, :], 0.0, 1.0)
    off = rel - t[..., None] * along
    distance = np.sqrt(np.min(np.sum(off * off, axis=-1).reshape(n, -1), axis=1))
    # apart, the distance is at least the widest separation on an axis: that bound keeps it > 0 in rounding
    return np.where(least < 0.0, np.maximum(distance, -least), 0.0 - least)


def footprint_gap(corners_a, corners_b) -> float:
    """The signed gap [m] between two convex polygons (``(M, 2)`` corners, e.g. footprints of
    :func:`box_corners`): their smallest distance, or minus the penetration depth when they overlap; 0 when they
    touch. See :func:`footprint_gaps`."""
    b = np.asarray(corners_b, dtype=float)
    if b.ndim != 2:
        raise ValueError(f"footprint_gap: expected (M, 2) corners, got {b.shape}")
    return float(footprint_gaps(corners_a, b[None])[0])


def segment_crosses_box(ax: float, ay: float, bx: float, by: float, cx: float, cy: float, c: float, s: float,
                        half_length: float, half_width: float) -> bool:
    """Whether the segment from ``(ax, ay)`` to ``(bx, by)`` passes through the box centred at ``(cx, cy)`` whose
    heading has cosine ``c`` and sine ``s``, with the half sizes given [m]: a vehicle standing on a sight line. An
    end inside the box does not count (an observer or target in it is that box's own vehicle, or touching it).
    Plain arithmetic only, so that :mod:`cpod_common.planning.cpod_kernels` compiles it as it is (the slab test in
    the box's frame; the trigonometry is the caller's, once per box)."""
    ux, uy = (ax - cx) * c + (ay - cy) * s, -(ax - cx) * s + (ay - cy) * c
    vx, vy = (bx - cx) * c + (by - cy) * s, -(bx - cx) * s + (by - cy) * c
    if (abs(ux) < half_length and abs(uy) < half_width) or (abs(vx) < half_length and abs(vy) < half_width):
        return False
    t0, t1 = 0.0, 1.0
    dx, dy = vx - ux, vy - uy
    for p, q in ((-dx, ux + half_length), (dx, half_length - ux), (-dy, uy + half_width), (dy, half_width - uy)):
        if p == 0.0:
            if q < 0.0:
                return False  # parallel to this slab and outside it
        else:
            r = q / p
            if p < 0.0:
                t0 = max(t0, r)
            else:
                t1 = min(t1, r)
            if t0 > t1:
                return False
    return True


def segments_cross_box(ax, ay, bx, by, box) -> np.ndarray:
    """:func:`segment_crosses_box` for arrays of segments (broadcast) against one box ``(cx, cy, heading,
    half_length, half_width)``, with numpy."""
    cx, cy, heading, hl, hw = box
    c, s = math.cos(heading), math.sin(heading)
    ax, ay, bx, by = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (ax, ay, bx, by)))
    ux, uy = (ax - cx) * c + (ay - cy) * s, -(ax - cx) * s + (ay - cy) * c
    vx, vy = (bx - cx) * c + (by - cy) * s, -(bx - cx) * s + (by - cy) * c
    inside = ((np.abs(ux) < hl) & (np.abs(uy) < hw)) | ((np.abs(vx) < hl) & (np.abs(vy) < hw))
    t0, t1 = np.zeros(ax.shape), np.ones(ax.shape)
    ok = ~inside
    dx, dy = vx - ux, vy - uy
    with np.errstate(divide="ignore", invalid="ignore"):
        for p, q in ((-dx, ux + hl), (dx, hl - ux), (-dy, uy + hw), (dy, hw - uy)):
            parallel = p == 0.0
            ok &= ~(parallel & (q < 0.0))
            r = np.where(parallel, 0.0, q / np.where(parallel, 1.0, p))
            t0 = np.where(~parallel & (p < 0.0), np.maximum(t0, r), t0)
            t1 = np.where(~parallel & (p > 0.0), np.minimum(t1, r), t1)
    return ok & (t0 <= t1)
