"""Cooperative perception: merging neighbours' local sensing maps into the receiver's extended map.

paper Eq. (1): the receiver i's extended map is the union of its own map ``Z^{[i]}`` and every neighbour map
re-expressed in i's frame, ``Z^{[j]} ⊗ Q^{[j,i]}``, where ``Q^{[j,i]}`` is the pose of sender j relative to
receiver i, computed from both reference poses. Objects carry stable ids, so association is by id; an object
reported more than once is fused in information form, weighting each report by its covariance.

Choices (documented here once):

* The merged map keeps to the union of the maps' objects: a sender appears in it only if some map reports it
  (usually the receiver's own, since the sender is in view); it is not synthesised from its ``ref_pose``.
* The receiver never appears in its own extended map, even when a neighbour reports it.
* Objects are sorted by id. Reports are fused in map order (own map first), so the result is deterministic.
* No motion compensation: neighbour objects keep their poses, but their ``age_ms`` grows by how much older
  the neighbour map is than the receiver's (``own.t - other.t``), so consumers can tell stale reports apart.

All functions are pure and work on ``messages.SensingMap`` values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np

from cpod_common.world.driver_model import Perceived
from cpod_common.world.geometry import Pose2, otimes, relative_pose, wrap_angle
from cpod_common.wire.messages import ObjectState, SensingMap

COV_FLOOR = 1e-9  # added to every covariance diagonal before inversion, so exact (zero-noise) reports fuse [SI²]
AGE_MS_MAX = 60_000  # the wire limit of ObjectState.age_ms [ms]


@dataclass(frozen=True)
class MapArrays:
    """The objects of one sensing map as arrays (in whatever frame the map is in)."""

    ids: tuple[str, ...]
    state: np.ndarray  # (K, 4): x [m], y [m], heading [rad], speed [m/s]
    cov: np.ndarray  # (K, 4, 4) covariance of the state
    length: np.ndarray  # (K,) [m]
    width: np.ndarray  # (K,) [m]
    age_ms: np.ndarray  # (K,) int [ms]

    @property
    def poses(self) -> np.ndarray:
        return self.state[:, :3]


def map_arrays(smap: SensingMap) -> MapArrays:
    objs = smap.objects
    return MapArrays(
        ids=tuple(o.id for o in objs),
        state=np.array([(o.x, o.y, o.heading, o.speed) for o in objs], dtype=float).reshape(-1, 4),
        cov=np.array([o.cov for o in objs], dtype=float).reshape(-1, 4, 4),
        length=np.array([o.length for o in objs], dtype=float),
        width=np.array([o.width for o in objs], dtype=float),
        age_ms=np.array([o.age_ms for o in objs], dtype=np.int64),
    )


def _rotate_covariances(cov: np.ndarray, theta: float) -> np.ndarray:
    """``J P Jᵀ`` with ``J = blockdiag(R(theta), 1, 1)``: only the (x, y) block turns with the frame."""
    jac = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    jac[:2, :2] = [[c, -s], [s, c]]
    out = jac @ cov @ jac.T
    return 0.5 * (out + np.swapaxes(out, -1, -2))  # keep exactly symmetric for the wire check


def _arrays_in_frame(smap: SensingMap, ref_pose) -> MapArrays:
    """``Z^{[j]} ⊗ Q^{[j,i]}``: the map's objects re-expressed in the frame whose world pose is ``ref_pose``."""
    a = map_arrays(smap)
    q = relative_pose(Pose2(*smap.ref_pose), Pose2(*ref_pose))  # Q^{[j,i]}, paper Eq. (1)
    state = a.state.copy()
    state[:, :3] = otimes(a.state[:, :3], q)
    return MapArrays(a.ids, state, _rotate_covariances(a.cov, q.theta), a.length, a.width, a.age_ms)


def _objects(a: MapArrays) -> tuple[ObjectState, ...]:
    return tuple(
        ObjectState(
            id=a.ids[k],
            x=float(a.state[k, 0]),
            y=float(a.state[k, 1]),
            heading=float(a.state[k, 2]),
            speed=float(a.state[k, 3]),
            length=float(a.length[k]),
            width=float(a.width[k]),
            cov=tuple(float(v) for v in a.cov[k].reshape(16)),
            age_ms=int(a.age_ms[k]),
        )
        for k in range(len(a.ids))
    )


def transform_map(smap: SensingMap, ref_pose) -> SensingMap:
    """The same map with its objects re-expressed relative to another world pose ``ref_pose``."""
    a = _arrays_in_frame(smap, ref_pose)
    return SensingMap(
        sender=smap.sender,
        seq=smap.seq,
        t=smap.t,
        ref_pose=tuple(float(v) for v in ref_pose),
        sensor=smap.sensor,
        objects=_objects(a),
    )


def fuse_states(states: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Covariance-weighted (information-form) fusion of ``m`` reports of one object.

    ``P = (Σ P_k⁻¹)⁻¹``, ``x = P Σ P_k⁻¹ x_k``. Headings are fused as residuals relative to the first report,
    so reports either side of ±pi average correctly; every covariance gets ``COV_FLOOR`` on its diagonal so
    that singular (exact) reports still invert.
    """
    x = np.array(states, dtype=float).reshape(-1, 4)
    x[:, 2] = x[0, 2] + wrap_angle(x[:, 2] - x[0, 2])
    info = np.linalg.inv(np.asarray(covs, dtype=float).reshape(-1, 4, 4) + COV_FLOOR * np.eye(4))
    fused_cov = np.linalg.inv(info.sum(axis=0))
    fused = fused_cov @ np.einsum("kab,kb->a", info, x)
    fused[2] = wrap_angle(fused[2])
    return fused, 0.5 * (fused_cov + fused_cov.T)


def merge_maps(own: SensingMap, others: Iterable[SensingMap]) -> SensingMap:
    """The receiver's extended map, in its own frame: own map ∪ each ``Z^{[j]} ⊗ Q^{[j,i]}``. paper Eq. (1)."""
    parts = [map_arrays(own)]
    for other in others:
        if other.sender == own.sender:
            continue
        a = _arrays_in_frame(other, own.ref_pose)
        keep = np.array([i != own.sender for i in a.ids], dtype=bool)
        staleness_ms = max(0, int(round((own.t - other.t) * 1000.0)))
        parts.append(
            MapArrays(
                ids=tuple(i for i, k in zip(a.ids, keep) if k),
                state=a.state[keep],
                cov=a.cov[keep],
                length=a.length[keep],
                width=a.width[keep],
                age_ms=np.minimum(a.age_ms[keep] + staleness_ms, AGE_MS_MAX),
            )
        )

    ids = [i for p in parts for i in p.ids]
    state = np.concatenate([p.state for p in parts])
    cov = np.concatenate([p.cov for p in parts])
    length = np.concatenate([p.length for p in parts])
    width = np.concatenate([p.width for p in parts])
    age = np.concatenate([p.age_ms for p in parts])

    reports: dict[str, list[int]] = {}
    for k, i in enumerate(ids):  # in map order: own first
        reports.setdefault(i, []).append(k)
    out_ids = tuple(sorted(reports))
    n = len(out_ids)
    m_state, m_cov = np.empty((n, 4)), np.empty((n, 4, 4))
    m_len, m_wid, m_age = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
    for r, oid in enumerate(out_ids):
        rows = reports[oid]
        if len(rows) == 1:
            m_state[r], m_cov[r] = state[rows[0]], cov[rows[0]]
        else:
            m_state[r], m_cov[r] = fuse_states(state[rows], cov[rows])
        m_len[r], m_wid[r] = length[rows].mean(), width[rows].mean()
        m_age[r] = age[rows].min()  # the freshest report
    merged = MapArrays(out_ids, m_state, m_cov, m_len, m_wid, m_age)
    return SensingMap(
        sender=own.sender, seq=own.seq, t=own.t, ref_pose=own.ref_pose, sensor=own.sensor, objects=_objects(merged)
    )


def to_world(smap: SensingMap) -> tuple[tuple[str, ...], np.ndarray]:
    """Object ids and their ``(K, 3)`` world poses, through the map's ``ref_pose``."""
    a = map_arrays(smap)
    return a.ids, otimes(a.poses, Pose2(*smap.ref_pose))


def extended_map_world(own: SensingMap, others: Iterable[SensingMap]) -> dict[str, np.ndarray]:
    """The receiver's extended map as ``{id: world pose (x, y, heading)}``, sorted by id."""
    ids, poses = to_world(merge_maps(own, others))
    return {i: poses[k] for k, i in enumerate(ids)}


def perceived_objects(smap: SensingMap) -> list[Perceived]:
    """The objects of a sensing map, in the world frame through the sender's reference pose."""
    if not smap.objects:
        return []
    q = Pose2(*smap.ref_pose)
    local = [(o.x, o.y, o.heading) for o in smap.objects]
    world = otimes(local, q)
    return [Perceived(o.id, float(w[0]), float(w[1]), float(w[2]), o.speed, o.length, o.width)
            for o, w in zip(smap.objects, world)]
