"""Local sensing maps of every vehicle, vectorised over the whole fleet.

Each tick the world knows the true state of N vehicles and the static occluders (building footprints). A
vehicle *sees* another when it is within sensor range and field of view and a line of sight reaches it past
buildings and other vehicles' footprints; what it sees it measures with Gaussian noise, in its own frame. The
result is the vehicle's local sensing map, the ``Z^{[i]}`` that cooperative perception shares. paper Eq. (1).

Visibility rule ("seen"): target j is visible to observer i when j != i, the centre of j is within
``range_m`` of i's centre and within the field of view centred on i's heading, and at least one of j's three
sample points -- its centre and the two footprint corners most extreme in bearing seen from i (its
silhouette) -- has a clear line of sight from i's centre. A line of sight is blocked when it properly crosses a
building edge or the footprint of any vehicle other than i and j (a segment crossing a rectangle with both
ends outside crosses one of its diagonals, so each footprint is tested as its two diagonals).

Speed: per tick the work is a ragged product of (observer, target) pairs with each observer's nearby
occluders, culled in polar coordinates around the observer (an occluder can only block a target it overlaps in
bearing and lies in front of), and only the survivors get the exact segment-segment test. No Python loop runs
over observers, pairs or occluders.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator, Sequence

import numpy as np
from scipy.spatial import cKDTree

from cpod_common.world.geometry import TWO_PI, box_corners, wrap_angle
from cpod_common.wire.messages import ObjectState, SensingMap, SensorSpec

N_SAMPLES = 3  # line-of-sight sample points per target: centre + two silhouette corners
SPEED_WIRE_MIN, SPEED_WIRE_MAX = -1.0, 100.0  # ObjectState.speed range accepted on the wire [m/s]


# --------------------------------------------------------------------------------------------- configuration


@dataclass(frozen=True, slots=True)
class SensorConfig:
    """On-board perception sensor (fused lidar/camera) of every vehicle; all defaults live here."""

    range_m: float = 50.0  # detection range, centre to centre [m]
    fov_rad: float = TWO_PI  # field of view centred on the heading [rad]; 2*pi = all around
    sigma_xy: float = 0.2  # position noise std per axis [m]
    sigma_heading: float = 0.02  # heading noise std [rad]
    sigma_speed: float = 0.2  # speed noise std [m/s]

    def covariance(self) -> np.ndarray:
        """Measurement covariance of (x, y, heading, speed): diag(σxy², σxy², σh², σv²)."""
        return np.diag([self.sigma_xy**2, self.sigma_xy**2, self.sigma_heading**2, self.sigma_speed**2])


@dataclass(frozen=True, slots=True)
class LocalisationConfig:
    """Noise of a vehicle's estimate of its own state (GNSS/INS + odometry)."""

    sigma_xy: float = 0.1  # [m]
    sigma_heading: float = 0.01  # [rad]
    sigma_speed: float = 0.05  # [m/s]


# --------------------------------------------------------------------------------------------- world inputs


def _as_float_array(a) -> np.ndarray:
    return np.ascontiguousarray(np.atleast_1d(np.asarray(a, dtype=float)))


@dataclass(frozen=True)
class Fleet:
    """True states of N vehicles in the world frame, as ``(N,)`` arrays; ``ids`` are the stable vehicle ids."""

    ids: tuple[str, ...]
    x: np.ndarray  # [m]
    y: np.ndarray  # [m]
    heading: np.ndarray  # [rad]
    speed: np.ndarray  # [m/s]
    length: np.ndarray  # footprint along the heading [m]
    width: np.ndarray  # [m]

    def __post_init__(self):
        object.__setattr__(self, "ids", tuple(str(i) for i in self.ids))
        n = len(self.ids)
        for name in ("x", "y", "heading", "speed", "length", "width"):
            arr = np.broadcast_to(_as_float_array(getattr(self, name)), (n,)).copy()
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if len(set(self.ids)) != n:
            raise ValueError("vehicle ids must be unique")

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def positions(self) -> np.ndarray:
        return np.stack([self.x, self.y], axis=1)

    @property
    def poses(self) -> np.ndarray:
        """``(N, 3)`` world poses (x, y, heading)."""
        return np.stack([self.x, self.y, self.heading], axis=1)

    @property
    def radius(self) -> np.ndarray:
        """Bounding-circle radius of each footprint [m]."""
        return 0.5 * np.hypot(self.length, self.width)

    def corners(self) -> np.ndarray:
        """``(N, 4, 2)`` footprint corners, counter-clockwise."""
        return box_corners(self.x, self.y, self.heading, self.length, self.width)

    def index_of(self, vehicle_id: str) -> int:
        return self.ids.index(vehicle_id)


@dataclass(frozen=True)
class Occluders:
    """Static occluders: building polygons, precomputed once into edges and a k-d tree over edge midpoints."""

    edges: np.ndarray  # (E, 2, 2): edge e runs from edges[e, 0] to edges[e, 1] [m]
    # True when the edges are closed counter-clockwise polygons: then only edges facing the observer can block
    # (a sight line entering a polygon crosses an edge whose outer side holds the observer), halving the work.
    ccw_polygons: bool = False
    _midpoint_tree: cKDTree | None = field(default=None, repr=False, compare=False)
    _half_length_max: float = field(default=0.0, repr=False, compare=False)  # [m]

    def __post_init__(self):
        # endpoint components as contiguous 1-D arrays, for the vectorised visibility test
        for name, (k, c) in {"_x0": (0, 0), "_y0": (0, 1), "_x1": (1, 0), "_y1": (1, 1)}.items():
            object.__setattr__(self, name, np.ascontiguousarray(self.edges[:, k, c]))

    @classmethod
    def from_polygons(cls, polygons: Sequence[np.ndarray]) -> "Occluders":
        """Closed polygons given as ``(M_i, 2)`` vertex arrays (no repeated closing vertex needed)."""
        edge_list = []
        for poly in polygons:
            p = np.asarray(poly, dtype=float).reshape(-1, 2)
            if len(p) > 1 and np.allclose(p[0], p[-1]):
                p = p[:-1]
            if len(p) < 2:
                continue
            signed_area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
            if signed_area < 0:
                p = p[::-1]
            edge_list.append(np.stack([p, np.roll(p, -1, axis=0)], axis=1))
        edges = np.concatenate(edge_list) if edge_list else np.empty((0, 2, 2))
        return cls.from_edges(edges, ccw_polygons=True)

    @classmethod
    def from_edges(cls, edges, ccw_polygons: bool = False) -> "Occluders":
        """Free segments (walls), or with ``ccw_polygons`` the edges of closed counter-clockwise polygons."""
        edges = np.ascontiguousarray(np.asarray(edges, dtype=float).reshape(-1, 2, 2))
        edges.flags.writeable = False
        if len(edges) == 0:
            return cls(edges, ccw_polygons, None, 0.0)
        mid = edges.mean(axis=1)
        half = 0.5 * np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1)
        return cls(edges, ccw_polygons, cKDTree(mid), float(half.max()))

    @classmethod
    def none(cls) -> "Occluders":
        return cls.from_edges(np.empty((0, 2, 2)))

    def __len__(self) -> int:
        return len(self.edges)


def _observer_indices(n: int, observers) -> np.ndarray:
    if observers is None:
        return np.arange(n)
    obs = np.asarray(observers)
    if obs.dtype == bool:
        return np.flatnonzero(obs)
    return obs.astype(np.intp).reshape(-1)


# --------------------------------------------------------------------------------------------- visibility


@dataclass(frozen=True)
class VisiblePairs:
    """Sparse visibility: pair p means fleet vehicle ``target[p]`` is seen by ``observers[obs[p]]``.

    Pairs are sorted by observer (in the order given), then by target index, so everything built from them is
    deterministic. ``n_candidates`` counts the (observer, target) pairs in range and field of view, before the
    line-of-sight test.
    """

    observers: np.ndarray  # (n_obs,) fleet indices of the observers
    obs: np.ndarray  # (P,) index into ``observers``
    target: np.ndarray  # (P,) fleet index of the seen vehicle
    n_candidates: int


def _origin_segment_distance(ax, ay, bx, by) -> np.ndarray:
    """Distance [m] from the origin to segments a–b given by component arrays (observer-relative)."""
    sx, sy = bx - ax, by - ay
    t = np.minimum(np.maximum(-(ax * sx + ay * sy) / np.maximum(sx * sx + sy * sy, 1e-18), 0.0), 1.0)
    return np.hypot(ax + t * sx, ay + t * sy)


def _angular_radius(radius: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Half the bearing span [rad] of a circle of ``radius`` at ``dist``; pi when the observer is inside."""
    ratio = radius / np.maximum(dist, 1e-9)
    return np.where(ratio < 1.0, np.arcsin(np.minimum(ratio, 1.0)), np.pi)


def _silhouette_corners(fleet: Fleet, tgt: np.ndarray, ox: np.ndarray, oy: np.ndarray):
    """The two footprint corners of each target ``tgt`` most extreme in bearing from observers at (ox, oy).

    Closed form for a rectangle, from where the observer lies in the target's frame: facing a side, the two
    corners of that side; off a corner (diagonal region), the two corners adjacent to the nearest one. Returns
    two (x, y) world-coordinate pairs of (P,) arrays.
    """
    c, s = np.cos(fleet.heading[tgt]), np.sin(fleet.heading[tgt])
    dx, dy = ox - fleet.x[tgt], oy - fleet.y[tgt]
    lx, ly = c * dx + s * dy, -s * dx + c * dy  # observer in the target's frame
    hl, hw = 0.5 * fleet.length[tgt], 0.5 * fleet.width[tgt]
    sx, sy = np.where(lx < 0.0, -1.0, 1.0), np.where(ly < 0.0, -1.0, 1.0)
    beside = np.abs(lx) <= hl  # facing a long side: its two corners
    ahead = ~beside & (np.abs(ly) <= hw)  # facing the front or back: its two corners
    ax_, ay_ = np.where(beside, 1.0, sx), np.where(beside, sy, np.where(ahead, 1.0, -sy))
    bx_, by_ = np.where(beside, -1.0, np.where(ahead, sx, -sx)), np.where(ahead, -1.0, sy)
    ax_, ay_, bx_, by_ = ax_ * hl, ay_ * hw, bx_ * hl, by_ * hw
    x, y = fleet.x[tgt], fleet.y[tgt]
    return (x + c * ax_ - s * ay_, y + s * ax_ + c * ay_), (x + c * bx_ - s * by_, y + s * bx_ + c * by_)


def rays_cross(qx, qy, ax, ay, bx, by) -> np.ndarray:
    """Does the ray from the origin to q properly cross segment a–b? (1-D component arrays, observer-relative.)"""
    sx, sy = bx - ax, by - ay
    den = qx * sy - qy * sx  # q × s; 0 when parallel -> inf/NaN -> False below
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ax * sy - ay * sx) / den  # along the ray
        u = (ax * qy - ay * qx) / den  # along the segment
    return (t > 0.0) & (t < 1.0) & (u >= 0.0) & (u <= 1.0)


def visible_pairs(
    fleet: Fleet, occluders: Occluders, sensor: SensorConfig = SensorConfig(), observers=None
) -> VisiblePairs:
    """Who sees whom this tick, as sparse pairs (see the module docstring for the rule).

    Performance notes (numpy on ~10^4..10^5-element arrays): geometry is kept as separate x / y 1-D arrays,
    since reductions over a length-2 axis, ``np.clip``, ``%`` and fancy row-indexing are each several times
    slower than the plain element-wise equivalents used here.
    """
    n = len(fleet)
    obs_ids = _observer_indices(n, observers)
    n_obs = len(obs_ids)
    empty = np.empty(0, dtype=np.intp)
    if n_obs == 0 or n < 2:
        return VisiblePairs(obs_ids, empty, empty, 0)

    fx, fy = fleet.x, fleet.y
    radius = fleet.radius
    r_max = float(radius.max())
    n_edges = len(occluders)
    # A vehicle can occlude a target only if some point of it is nearer than the target's farthest point.
    occluder_reach = sensor.range_m + 2.0 * r_max  # [m]

    # --- candidate (observer, vehicle) pairs within reach, from k-d trees
    pos = np.stack([fx, fy], axis=1)
    tree_all = cKDTree(pos)
    tree_obs = tree_all if observers is None else cKDTree(pos[obs_ids])
    near = tree_obs.sparse_distance_matrix(tree_all, occluder_reach, output_type="ndarray")
    o_loc = near["i"].astype(np.intp)
    k_all = near["j"].astype(np.intp)
    not_self = obs_ids[o_loc] != k_all
    o_loc, k_all = o_loc[not_self], k_all[not_self]
    ox, oy = fx[obs_ids], fy[obs_ids]  # observer positions [m]
    rx, ry = fx[k_all] - ox[o_loc], fy[k_all] - oy[o_loc]
    dist = np.hypot(rx, ry)
    bearing = np.arctan2(ry, rx)

    # --- targets: in range and field of view, sorted by (observer, target) for determinism
    is_target = dist <= sensor.range_m
    if sensor.fov_rad < TWO_PI:
        off_axis = wrap_angle(bearing - fleet.heading[obs_ids][o_loc])
        is_target &= np.abs(off_axis) <= 0.5 * sensor.fov_rad
    t_idx = np.flatnonzero(is_target)
    t_idx = t_idx[np.lexsort((k_all[t_idx], o_loc[t_idx]))]
    p_obs, p_tgt = o_loc[t_idx], k_all[t_idx]
    n_pairs = len(t_idx)
    if n_pairs == 0:
        return VisiblePairs(obs_ids, empty, empty, 0)
    p_dist, p_bearing = dist[t_idx], bearing[t_idx]
    p_far = p_dist + radius[p_tgt]  # farthest any sample point can be [m]
    p_half = _angular_radius(radius[p_tgt], p_dist)

    # --- occluder entries per observer: nearby vehicles (global id n_edges + k) and nearby building edges,
    # each with its bearing interval (centre, half width) and nearest distance as seen from the observer
    e_obs = [o_loc]
    e_occ = [n_edges + k_all]
    e_bearing = [bearing]
    e_half = [_angular_radius(radius[k_all], dist)]
    e_near = [dist - radius[k_all]]  # [m]
    if n_edges:
        reach = sensor.range_m + r_max + occluders._half_length_max
        en = tree_obs.sparse_distance_matrix(occluders._midpoint_tree, reach, output_type="ndarray")
        eo, ee = en["i"].astype(np.intp), en["j"].astype(np.intp)
        ax, ay = occluders._x0[ee] - ox[eo], occluders._y0[ee] - oy[eo]
        bx, by = occluders._x1[ee] - ox[eo], occluders._y1[ee] - oy[eo]
        cross = ax * by - ay * bx
        d_edge = _origin_segment_distance(ax, ay, bx, by)
        keep = d_edge <= sensor.range_m + r_max
        keep &= (cross < 0.0) if occluders.ccw_polygons else (cross != 0.0)  # facing the observer / not edge-on
        eo, ee, ax, ay, bx, by, cross = eo[keep], ee[keep], ax[keep], ay[keep], bx[keep], by[keep], cross[keep]
        span = np.arctan2(cross, ax * bx + ay * by)  # signed bearing span from a to b [rad]
        e_obs.append(eo)
        e_occ.append(ee)
        e_bearing.append(np.arctan2(ay, ax) + 0.5 * span)
        e_half.append(0.5 * np.abs(span))
        e_near.append(d_edge[keep])
    e_obs = np.concatenate(e_obs)
    order = np.argsort(e_obs, kind="stable")  # CSR rows by observer
    e_occ = np.concatenate(e_occ)[order]
    e_bearing = np.concatenate(e_bearing)[order]
    e_half = np.concatenate(e_half)[order]
    e_near = np.concatenate(e_near)[order]
    row_len = np.bincount(e_obs, minlength=n_obs)
    row_start = np.cumsum(row_len) - row_len

    # --- ragged product: every target pair with every occluder entry of its observer
    per_pair = row_len[p_obs]
    total = int(per_pair.sum())
    pair_of = np.repeat(np.arange(n_pairs), per_pair)
    entry_of = np.arange(total) + np.repeat(row_start[p_obs] - (np.cumsum(per_pair) - per_pair), per_pair)

    # Polar cull: the occluder must overlap the target in bearing and lie (partly) in front of it.
    d_bearing = np.abs(np.repeat(p_bearing, per_pair) - e_bearing[entry_of])
    d_bearing = np.minimum(d_bearing, TWO_PI - d_bearing)  # wrapped |Δbearing|; `%` is ~10x slower
    maybe = d_bearing < np.repeat(p_half, per_pair) + e_half[entry_of]
    maybe &= e_near[entry_of] < np.repeat(p_far, per_pair)
    pair_of, occ_of = pair_of[maybe], e_occ[entry_of[maybe]]
    not_target = occ_of != n_edges + p_tgt[pair_of]  # the target never hides itself
    pair_of, occ_of = pair_of[not_target], occ_of[not_target]

    # --- exact test of the survivors: rays observer -> sample points against occluder segments.
    # Flattened to one row per (survivor, segment): a building edge is one segment, a footprint two diagonals.
    pox, poy = ox[p_obs], oy[p_obs]
    (c1x, c1y), (c2x, c2y) = _silhouette_corners(fleet, p_tgt, pox, poy)
    samples = [(fx[p_tgt] - pox, fy[p_tgt] - poy), (c1x - pox, c1y - poy), (c2x - pox, c2y - poy)]  # N_SAMPLES
    corners = fleet.corners()  # (N, 4, 2), counter-clockwise
    is_edge = occ_of < n_edges
    edge_pair, edge = pair_of[is_edge], occ_of[is_edge]
    veh_pair, veh = pair_of[~is_edge], occ_of[~is_edge] - n_edges
    seg_pair = np.concatenate([edge_pair, veh_pair, veh_pair])
    ax = np.concatenate([occluders._x0[edge], corners[veh, 0, 0], corners[veh, 1, 0]])  # diagonals 0-2, 1-3
    ay = np.concatenate([occluders._y0[edge], corners[veh, 0, 1], corners[veh, 1, 1]])
    bx = np.concatenate([occluders._x1[edge], corners[veh, 2, 0], corners[veh, 3, 0]])
    by = np.concatenate([occluders._y1[edge], corners[veh, 2, 1], corners[veh, 3, 1]])
    sox, soy = pox[seg_pair], poy[seg_pair]
    ax, ay, bx, by = ax - sox, ay - soy, bx - sox, by - soy

    blocked = np.zeros((N_SAMPLES, n_pairs), dtype=bool)
    for k, (qx, qy) in enumerate(samples):  # N_SAMPLES = 3 iterations
        blocked[k, seg_pair[rays_cross(qx[seg_pair], qy[seg_pair], ax, ay, bx, by)]] = True
    seen = ~blocked.all(axis=0)
    return VisiblePairs(obs_ids, p_obs[seen], p_tgt[seen], n_pairs)


def visibility(fleet: Fleet, occluders: Occluders, sensor: SensorConfig = SensorConfig(), observers=None) -> np.ndarray:
    """``(n_obs, N)`` bool: ``[a, j]`` is True when observer ``a`` (the a-th of ``observers``) sees vehicle j."""
    vp = visible_pairs(fleet, occluders, sensor, observers)
    out = np.zeros((len(vp.observers), len(fleet)), dtype=bool)
    out[vp.obs, vp.target] = True
    return out


# --------------------------------------------------------------------------------------------- sensing


@dataclass(frozen=True)
class Detections:
    """What one observer senses this tick, in its local frame (x forward, y left)."""

    observer: str
    ids: tuple[str, ...]
    poses: np.ndarray  # (K, 3) x [m], y [m], heading [rad] in the observer's frame
    speeds: np.ndarray  # (K,) [m/s]
    cov: np.ndarray  # (K, 4, 4) covariance of (x, y, heading, speed), local frame
    length: np.ndarray  # (K,) [m]
    width: np.ndarray  # (K,) [m]

    def __len__(self) -> int:
        return len(self.ids)


@dataclass(frozen=True)
class DetectionBatch:
    """Detections of all observers in flat arrays (CSR by observer); index it to get one ``Detections``."""

    fleet_ids: tuple[str, ...]
    observers: np.ndarray  # (n_obs,) fleet indices
    offsets: np.ndarray  # (n_obs + 1,) observer a owns rows offsets[a]:offsets[a+1]
    target: np.ndarray  # (P,) fleet index of each detected vehicle
    poses: np.ndarray  # (P, 3) local frame of its observer
    speeds: np.ndarray  # (P,)
    cov: np.ndarray  # (P, 4, 4)
    length: np.ndarray  # (P,)
    width: np.ndarray  # (P,)
    n_candidates: int = 0  # pairs in range and field of view, before the line-of-sight test

    def __len__(self) -> int:
        return len(self.observers)

    def __getitem__(self, a: int) -> Detections:
        sl = slice(int(self.offsets[a]), int(self.offsets[a + 1]))
        ids = self.fleet_ids
        return Detections(
            observer=ids[int(self.observers[a])],
            ids=tuple(ids[k] for k in self.target[sl]),
            poses=self.poses[sl],
            speeds=self.speeds[sl],
            cov=self.cov[sl],
            length=self.length[sl],
            width=self.width[sl],
        )

    def __iter__(self) -> Iterator[Detections]:
        return (self[a] for a in range(len(self)))

    def of(self, vehicle_id: str) -> Detections:
        """The detections of the observer with this vehicle id."""
        k = self.fleet_ids.index(vehicle_id)
        hits = np.flatnonzero(self.observers == k)
        if len(hits) == 0:
            raise KeyError(vehicle_id)
        return self[int(hits[0])]


def sense(
    fleet: Fleet,
    occluders: Occluders,
    sensor: SensorConfig = SensorConfig(),
    rng: np.random.Generator | None = None,
    observers=None,
) -> DetectionBatch:
    """Local sensing maps of the observers: visible vehicles with Gaussian noise, in each observer's frame.

    The noise is drawn from ``rng`` in one call, in (observer, target-index) order, so a seed fixes the maps.
    Noise is applied in the local frame; with isotropic position noise the covariance is the same in every
    frame, so the local covariance is just ``sensor.covariance()``.
    """
    if rng is None:
        raise ValueError("sense() needs an explicit np.random.Generator for reproducible noise")
    vp = visible_pairs(fleet, occluders, sensor, observers)
    obs_k = vp.observers[vp.obs]  # fleet index of each pair's observer
    tgt = vp.target
    c, s = np.cos(fleet.heading[obs_k]), np.sin(fleet.heading[obs_k])
    dx, dy = fleet.x[tgt] - fleet.x[obs_k], fleet.y[tgt] - fleet.y[obs_k]
    n_det = len(tgt)
    sigma = np.array([sensor.sigma_xy, sensor.sigma_xy, sensor.sigma_heading, sensor.sigma_speed])
    noise = rng.standard_normal((n_det, 4)) * sigma
    poses = np.empty((n_det, 3))
    poses[:, 0] = c * dx + s * dy + noise[:, 0]
    poses[:, 1] = -s * dx + c * dy + noise[:, 1]
    poses[:, 2] = wrap_angle(fleet.heading[tgt] - fleet.heading[obs_k] + noise[:, 2])
    speeds = fleet.speed[tgt] + noise[:, 3]
    cov = np.broadcast_to(sensor.covariance(), (n_det, 4, 4)).copy()
    offsets = np.concatenate(([0], np.cumsum(np.bincount(vp.obs, minlength=len(vp.observers)))))
    return DetectionBatch(
        fleet_ids=fleet.ids,
        observers=vp.observers,
        offsets=offsets,
        target=tgt,
        poses=poses,
        speeds=speeds,
        cov=cov,
        length=fleet.length[tgt].copy(),
        width=fleet.width[tgt].copy(),
        n_candidates=vp.n_candidates,
    )


def own_state_noise(
    fleet: Fleet, rng: np.random.Generator, noise: LocalisationConfig = LocalisationConfig()
) -> np.ndarray:
    """Every vehicle's estimate of its own world state: ``(N, 4)`` noisy (x, y, heading, speed)."""
    sigma = np.array([noise.sigma_xy, noise.sigma_xy, noise.sigma_heading, noise.sigma_speed])
    truth = np.stack([fleet.x, fleet.y, fleet.heading, fleet.speed], axis=1)
    est = truth + rng.standard_normal((len(fleet), 4)) * sigma
    est[:, 2] = wrap_angle(est[:, 2])
    return est


def to_sensing_map(det: Detections, sender: str, seq: int, t: float, ref_pose, sensor) -> SensingMap:
    """Pack one observer's detections into a ``messages.SensingMap`` (objects in the sender's frame).

    ``ref_pose`` is the sender's (estimated) world pose; ``sensor`` a ``SensorConfig`` or ``SensorSpec``.
    """
    if not isinstance(sensor, SensorSpec):
        sensor = SensorSpec(range_m=float(sensor.range_m), fov_rad=float(sensor.fov_rad))
    objects = tuple(
        ObjectState(
            id=det.ids[k],
            x=float(det.poses[k, 0]),
            y=float(det.poses[k, 1]),
            heading=float(det.poses[k, 2]),
            speed=min(max(float(det.speeds[k]), SPEED_WIRE_MIN), SPEED_WIRE_MAX),  # noise may leave the wire range
            length=float(det.length[k]),
            width=float(det.width[k]),
            cov=tuple(float(v) for v in det.cov[k].reshape(16)),
            age_ms=0,
        )
        for k in range(len(det))
    )
    return SensingMap(
        sender=sender,
        seq=int(seq),
        t=float(t),
        ref_pose=tuple(float(v) for v in ref_pose),
        sensor=sensor,
        objects=objects,
    )
