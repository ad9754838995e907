"""Belief tracking of obstacle-vehicle motion intentions, paper §IV-B-3 "Belief Tracking", Eq. (7).

For each observed vehicle ``i``::

    b(ι) ∝ P(z | ι) · Σ_ι' P(ι | ι') b(ι')                                    # paper Eq. (7)

with the Gaussian speed likelihood ``P(z | ι) = N(v_obs; m(ι), Σ)``, ``m = SPEED_FACTOR · v_ref``
(``0, v_ref/2, v_ref, 3 v_ref/2``, paper Table II) and ``Σ = v_ref/σ`` from the road context at the vehicle's
location (:meth:`RoadContext.speed_sigma`).

Choices (documented here once):

* **Switching.** The paper keeps the intention constant in the transition. Here it switches with a small
  probability ``ε`` per update (spread evenly over the other three), so that a vehicle that changes its mind
  (a front vehicle that suddenly stops) is tracked instead of being held by an overwhelming prior.
* **Unseen vehicles.** A known vehicle that is not in this update's map keeps its belief, relaxed toward the
  prior by ``relax_rate`` per update, so it grows ambiguous until it is seen again; a never-seen vehicle has
  the prior (uniform by default).
* **Route.** ``v_ref`` depends on the route (see :mod:`cpod_common.planning.road_context`). Each track keeps a belief
  over its route, narrowed by the lanes it is seen on; the update is over (route, intention) pairs, then
  kept factorised, so the likelihood is the mixture over the candidate routes.
* **Sensor noise.** When the map reports a speed variance, it is added to ``Σ²``.
* **Anticipation.** The "reaction" compared with the road context is the speed the vehicle is heading for,
  ``v + τ·a`` (``τ = anticipation_s``; ``a`` from its last two consecutive observations, clipped), not only
  its speed now. A car braking hard at 8 m/s on a 10 m/s road is about to be slow, and a driver would
  read it so. The default ``τ = 0`` is the paper's plain speed deviation, so that the comparison of the
  modes reproduces the paper's method; ``τ > 0`` is an extension to study.
* **Numerics.** Log-space update, then a floor (``min_prob``) and renormalisation: never NaN, never all zero.
  An observation that is not finite, or off every lane, counts as unseen.

The ego updates the tracker once per decision (2 Hz), so it is plain Python per object.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np
from scipy.special import logsumexp

from ..world.intention import SPEED_FACTOR, Intention
from ..wire.messages import SensingMap
from .road_context import LaneFix, RoadContext
from ..world.perception import perceived_objects

N_INTENTIONS = len(Intention)
LOG_2PI = np.log(2.0 * np.pi)
MAX_OBSERVED_SPEED = 100.0  # a reported speed beyond this is a fault, not evidence (the wire's bound) [m/s]


@dataclass(frozen=True)
class BeliefConfig:
    """Tracker settings; σ of ``Σ = v_ref/σ`` lives in :class:`~cpod_common.planning.road_context.RoadContextConfig`."""

    switch_prob: float = 0.02  # ε: probability the intention changes between updates [-]
    relax_rate: float = 0.1  # fraction of the way back to the prior per update while unseen [-]
    prior: tuple[float, float, float, float] = (0.25, 0.25, 0.25, 0.25)  # in Intention order
    min_prob: float = 1e-6  # floor of every belief entry [-]
    use_sensor_variance: bool = True  # add the map's speed variance to Σ²
    anticipation_s: float = 0.0  # τ of the anticipated speed v + τ·a; 0 is the paper's plain speed [s]
    update_period_s: float = 0.5  # time between updates, to turn speed changes into accelerations [s]
    max_accel_estimate: float = 4.0  # |a| clip on the estimated acceleration [m/s²]


@dataclass(frozen=True, slots=True)
class SpeedObservation:
    """One vehicle in the world frame."""

    id: str
    x: float  # [m]
    y: float  # [m]
    heading: float  # [rad]
    speed: float  # [m/s]
    speed_var: float = 0.0  # variance of the speed measurement [(m/s)²]


def intention_log_likelihood(v_obs, v_ref, sigma, obs_var=0.0) -> np.ndarray:
    """``log N(v_obs; SPEED_FACTOR·v_ref, sigma² + obs_var)`` for each intention, shape ``(..., 4)``.

    paper Eq. (7) observation term with the paper Table II means; ``sigma`` is ``Σ = v_ref/σ`` [m/s].
    """
    v_obs = np.asarray(v_obs, dtype=float)[..., None]
    mean = np.asarray(v_ref, dtype=float)[..., None] * SPEED_FACTOR
    var = np.asarray(sigma, dtype=float)[..., None] ** 2 + np.asarray(obs_var, dtype=float)[..., None]
    return -0.5 * ((v_obs - mean) ** 2 / var + np.log(var) + LOG_2PI)


def transition_matrix(switch_prob: float) -> np.ndarray:
    """``P(ι | ι')`` as ``T[ι', ι]``: stay with ``1 − ε``, switch to each other intention with ``ε/3``."""
    off = switch_prob / (N_INTENTIONS - 1)
    return np.full((N_INTENTIONS, N_INTENTIONS), off) + (1.0 - switch_prob - off) * np.eye(N_INTENTIONS)


@dataclass
class _Track:
    belief: np.ndarray  # (4,) in Intention order
    routes: dict[str, float] = field(default_factory=dict)  # route id → probability
    fix: LaneFix | None = None  # where it was last seen on the road
    seen_updates: int = 0  # updates in which it was observed
    unseen_updates: int = 0  # consecutive updates without an observation
    last_speed: float | None = None  # observed speed at the last update it was seen in [m/s]


def _as_observations(objects, perceived=None) -> list[SpeedObservation]:
    if isinstance(objects, SensingMap):  # a (merged) map: its objects through its ref_pose into the world frame
        perceived = perceived_objects(objects) if perceived is None else perceived
        return [SpeedObservation(p.id, p.x, p.y, p.heading, p.speed, float(o.cov[15]))
                for p, o in zip(perceived, objects.objects)]
    out = []
    for o in objects:
        if isinstance(o, SpeedObservation):
            out.append(o)
        elif hasattr(o, "id"):  # Perceived, VehicleTruth, ... (world frame)
            out.append(SpeedObservation(o.id, float(o.x), float(o.y), float(o.heading), float(o.speed)))
        else:
            out.append(SpeedObservation(str(o[0]), *map(float, o[1:6])))
    return out


class BeliefTracker:
    """Intention beliefs of every obstacle vehicle the ego has seen, keyed by object id."""

    def __init__(self, road_context: RoadContext, ego_id: str, config: BeliefConfig | None = None):
        self.road = road_context
        self.ego_id = ego_id
        self.config = config or BeliefConfig()
        prior = np.asarray(self.config.prior, dtype=float)
        if prior.shape != (N_INTENTIONS,) or np.any(prior < 0) or prior.sum() <= 0:
            raise ValueError(f"prior must be 4 non-negative weights, got {self.config.prior!r}")
        self._prior = self._safe(prior)
        self._transition = transition_matrix(self.config.switch_prob)
        self._tracks: dict[str, _Track] = {}

    @property
    def prior(self) -> np.ndarray:
        return self._prior.copy()

    def _safe(self, b: np.ndarray) -> np.ndarray:
        b = np.where(np.isfinite(b), b, 0.0)
        b = np.maximum(b / b.sum(), self.config.min_prob) if b.sum() > 0 else np.ones(N_INTENTIONS)
        return b / b.sum()

    def update(self, objects: SensingMap | Iterable, perceived: list | None = None) -> None:
        """One Bayes step, paper Eq. (7), for every vehicle in ``objects``; every other known vehicle relaxes.

        ``objects`` is the ego's (merged) SensingMap, or world-frame observations: :class:`SpeedObservation`,
        objects with ``id, x, y, heading, speed`` attributes, or tuples ``(id, x, y, heading, speed[, var])``.
        ``perceived``: the map's ``perceived_objects``, when the caller has them already (computed once).
        """
        seen = set()
        for obs in _as_observations(objects, perceived):
            if obs.id == self.ego_id or obs.id in seen:
                continue
            if not (abs(obs.speed) <= MAX_OBSERVED_SPEED and np.isfinite(obs.x) and np.isfinite(obs.y)
                    and np.isfinite(obs.heading)):
                continue  # NaN or absurd: not an observation
            fix = self.road.locate(obs.x, obs.y, obs.heading)
            if fix is None or not fix.routes:
                continue  # off the road network: no road context to compare with, so not seen
            if self._observe(obs, fix):
                seen.add(obs.id)
        for vid, track in self._tracks.items():
            if vid not in seen:
                self._relax(track)

    def _observe(self, obs: SpeedObservation, fix: LaneFix) -> bool:
        """Bayes step for one vehicle; False (nothing changed) when the observation has no finite likelihood."""
        track = self._tracks.get(obs.id)
        if track is None:
            track = _Track(self._prior.copy())
        # route belief: the old one narrowed to the routes through this place, or this place's if inconsistent
        routes = {r: track.routes.get(r, 0.0) * p for r, p in fix.routes.items()}
        total = sum(routes.values())
        routes = {r: p / total for r, p in routes.items() if p > 0} if total > 0 else dict(fix.routes)
        rids = list(routes)
        v_ref = np.array([float(self.road.v_ref_route(r, fix.route_s[r])) for r in rids])
        var = max(obs.speed_var, 0.0) if self.config.use_sensor_variance else 0.0
        cfg = self.config
        speed = obs.speed
        if track.last_speed is not None and track.unseen_updates == 0 and cfg.anticipation_s > 0:
            accel = np.clip((obs.speed - track.last_speed) / cfg.update_period_s, -cfg.max_accel_estimate,
                            cfg.max_accel_estimate)
            speed = max(obs.speed + cfg.anticipation_s * float(accel), 0.0)
        loglik = intention_log_likelihood(speed, v_ref, self.road.speed_sigma(v_ref), var)  # (routes, 4)
        predicted = track.belief @ self._transition  # Σ_ι' P(ι|ι') b(ι'), paper Eq. (7)
        # joint (route, intention) posterior, kept factorised: the speed informs the route choice too
        joint = loglik + np.log([routes[r] for r in rids])[:, None] + np.log(predicted)[None, :]
        if not np.isfinite(joint.max()):
            return False  # an absurd speed (or variance): no evidence we can weigh
        log_post = logsumexp(joint, axis=0)
        track.belief = self._safe(np.exp(log_post - log_post.max()))
        log_routes = logsumexp(joint, axis=1)
        w = np.exp(log_routes - log_routes.max())
        track.routes = {r: float(p) for r, p in zip(rids, w / w.sum()) if p > 0}
        track.fix = fix
        track.last_speed = float(obs.speed)
        track.seen_updates += 1
        track.unseen_updates = 0
        self._tracks[obs.id] = track
        return True

    def _relax(self, track: _Track) -> None:
        rate = self.config.relax_rate
        track.belief = self._safe((1.0 - rate) * (track.belief @ self._transition) + rate * self._prior)
        track.unseen_updates += 1

    def belief(self, vehicle_id: str) -> np.ndarray:
        """The belief over intentions (Intention order, sums to 1); the prior for a vehicle never seen."""
        track = self._tracks.get(vehicle_id)
        return self._prior.copy() if track is None else track.belief.copy()

    def beliefs(self) -> dict[str, tuple[float, float, float, float]]:
        """Every tracked vehicle's belief, sorted by id."""
        return {vid: tuple(float(p) for p in self._tracks[vid].belief) for vid in sorted(self._tracks)}

    def route_belief(self, vehicle_id: str) -> dict[str, float]:
        """Route id → probability for a tracked vehicle (empty if never seen on a route)."""
        track = self._tracks.get(vehicle_id)
        return dict(track.routes) if track is not None else {}

    def last_fix(self, vehicle_id: str) -> LaneFix | None:
        """Where the vehicle was last seen on the road, or None."""
        track = self._tracks.get(vehicle_id)
        return track.fix if track is not None else None

    def last_speed(self, vehicle_id: str) -> float | None:
        """The speed observed when the vehicle was last seen [m/s], or None."""
        track = self._tracks.get(vehicle_id)
        return track.last_speed if track is not None else None

    def unseen_updates(self, vehicle_id: str) -> int | None:
        """Consecutive updates since the vehicle was last seen (None if never tracked)."""
        track = self._tracks.get(vehicle_id)
        return track.unseen_updates if track is not None else None

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(sorted(self._tracks))

    def forget(self, vehicle_id: str) -> None:
        self._tracks.pop(vehicle_id, None)

    def reset(self) -> None:
        self._tracks.clear()
