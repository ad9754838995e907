"""The road context of paper §IV-B-4: reference speeds learned from demonstrations, branch and route choice.

The reference speed ``v_ref`` is what a NORMAL driver does at a place on the road (paper: "generalized from the
vehicle behavior training data using Gaussian Process"). Here the training data are demonstrations generated
by the simulator itself: for each route, one NORMAL vehicle drives alone (so it never gives way) with the
project's :class:`~cpod_common.world.driver_model.DriverModel`, :class:`~cpod_common.world.kinematics.PurePursuit` and
:func:`~cpod_common.world.kinematics.step_car` at the scenario's ``dt``, from a few seeded start positions and speeds
near the route's entry. The demonstrations are averaged on 1 m bins, a Gaussian process (RBF kernel plus
noise, hyper-parameters by maximum log marginal likelihood) is fitted to ``speed(s)`` on each lane, and its
posterior mean and std are tabulated every 0.5 m, so that a run-time query is one ``np.interp``.

Choices (documented here once):

* **One GP per lane and per route through it.** A lane shared by routes (the main road after the T-junction's
  merge) carries vehicles with different speed histories: a merging vehicle still accelerating out of the
  turn and a main-road vehicle at the limit. Pooling them into one GP would make the main-road vehicle look
  AGGRESSIVE right after the junction, so each (route, lane) segment has its own GP, and
  ``v_ref(lane, s)`` without a route is the route-probability-weighted mixture of the segments on that lane
  (its std includes the spread between routes).
* Demonstrations start within a few metres of the route's entry, at 0.9-1.1 × the limit, as entering
  traffic does. (The driver model starts braking for a lower limit ahead at any distance, so a NORMAL
  vehicle on a long lane before a slower one decelerates all along it; starting demonstrations mid-lane at
  the limit would misrepresent that.)
* The result is cached as ``.npz`` under ``$CPOD_CACHE_DIR`` (default ``~/.cache/cpod``), keyed by a hash of
  every input (lane geometry and limits, routes, driver params, ``dt``, demonstration and GP settings, the
  kinematics constants and :data:`CONTEXT_VERSION`). A cache file that cannot be read is rebuilt, with a
  warning.
* The observation std of the paper's belief tracker, ``Σ = v_ref/σ`` (paper §IV-B-3), is
  :meth:`RoadContext.speed_sigma`; ``v_ref`` is floored there so a stopped context is not degenerate.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.optimize import minimize

from ..world import kinematics
from ..world.driver_model import DriverModel
from ..world.geometry import wrap_angle
from ..world.intention import SPEED_FACTOR, Intention
from ..world.kinematics import CarState, PurePursuit, step_car
from ..world.roads import Route

log = logging.getLogger(__name__)

CONTEXT_VERSION = 1  # bump when the learning changes, so old caches are not used
_BUILT: dict[str, tuple] = {}  # this process's contexts: setting -> (segments, hyper, key, cache file, its stamp)
JITTER = 1e-8  # added to the GP covariance diagonal for a stable Cholesky [(m/s)²]


@dataclass(frozen=True)
class RoadContextConfig:
    """Settings of the road context: the paper's σ, demonstrations, the GP and lane matching."""

    # paper §IV-B-3: Σ = v_ref/σ, the std of the speed observation; a NORMAL vehicle's mean is 2Σ from
    # HESITATING's and AGGRESSIVE's with σ = 4
    sigma: float = 4.0  # [-]
    v_ref_floor: float = 0.5  # v_ref used in Σ is at least this, so Σ > 0 where traffic stops [m/s]
    # demonstrations (NORMAL driver alone on each route)
    demos_per_route: int = 5
    start_window: float = 3.0  # starts drawn uniformly in [0, start_window] along the route [m]
    start_speed_factor: tuple[float, float] = (0.9, 1.1)  # start speeds span this, × the speed limit there [-]
    vehicle_length: float = 4.5  # [m]
    max_demo_time: float = 300.0  # a demonstration stops here if it has not reached the route's end [s]
    demo_seed: int = 0
    # Gaussian process
    # subsample per (route, lane) segment, for speed: dense next to the fitted length scales, and small enough
    # that OpenBLAS keeps the Cholesky single-threaded (above ~128 it threads, which is far slower on a busy
    # machine)
    max_points: int = 120
    bin_width: float = 1.0  # demonstrations are averaged on bins of at least this along the lane [m]
    fit_hyperparameters: bool = True  # else the initial values below are used as they are
    length_scale: float = 10.0  # initial RBF length scale [m]
    length_scale_bounds: tuple[float, float] = (2.0, 100.0)  # [m]
    signal_std_bounds: tuple[float, float] = (0.05, 20.0)  # [m/s]
    noise_std: float = 0.2  # initial noise std [m/s]
    noise_std_bounds: tuple[float, float] = (0.02, 5.0)  # [m/s]; the floor keeps the fit smooth
    grid_step: float = 0.5  # spacing of the tabulated posterior [m]
    # lane matching in locate()
    lateral_gate: float = 0.5  # an object is on a lane within this fraction of the lane width [-]
    max_heading_error: float = 1.0  # and with its heading within this of the lane's [rad]
    end_tolerance: float = 0.5  # how far before a lane's start / past its end a projection may fall [m]

    def demo_key(self) -> dict:
        """The settings the learned tables depend on (not σ nor matching: those are applied at query time)."""
        keys = ("demos_per_route", "start_window", "start_speed_factor", "vehicle_length", "max_demo_time",
                "demo_seed", "max_points", "bin_width", "fit_hyperparameters", "length_scale", "length_scale_bounds",
                "signal_std_bounds", "noise_std", "noise_std_bounds", "grid_step")
        return {k: getattr(self, k) for k in keys}


@dataclass(frozen=True)
class LaneFix:
    """Where a world-frame object is on the road network."""

    lane_id: str  # the most likely lane
    s: float  # arc length along that lane [m]
    lateral: float  # signed offset from its centreline, left positive [m]
    routes: dict[str, float]  # candidate route id → probability (sums to 1; empty on a lane no route uses)
    route_s: dict[str, float]  # candidate route id → arc length along that route [m]


@dataclass
class _Table:
    """A tabulated GP posterior along one lane."""

    s: np.ndarray  # grid [m]
    mean: np.ndarray  # posterior mean of the speed [m/s]
    std: np.ndarray  # posterior std of the mean [m/s]


# ---------------------------------------------------------------------------------------------------------
# Gaussian-process regression (RBF + noise), numpy/scipy only
# ---------------------------------------------------------------------------------------------------------

def _rbf(a: np.ndarray, b: np.ndarray, length_scale: float, signal_std: float) -> np.ndarray:
    d = (a[:, None] - b[None, :]) / length_scale
    return signal_std**2 * np.exp(-0.5 * d * d)


def _neg_log_marginal_likelihood(log_theta: np.ndarray, x: np.ndarray, y: np.ndarray):
    """``-log p(y | x, θ)`` and its gradient in ``log θ = log(ℓ, σ_f, σ_n)`` (Rasmussen & Williams 2006, Eq. 5.9)."""
    ell, sf, sn = np.exp(log_theta)
    d2 = ((x[:, None] - x[None, :]) / ell) ** 2
    kf = sf**2 * np.exp(-0.5 * d2)
    k = kf.copy()
    k[np.diag_indices_from(k)] += sn**2 + JITTER
    try:
        c, low = cho_factor(k, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return 1e12, np.zeros(3)
    alpha = cho_solve((c, low), y, check_finite=False)
    nll = float(0.5 * y @ alpha + np.log(np.diag(c)).sum() + 0.5 * len(x) * np.log(2 * np.pi))
    w = np.outer(alpha, alpha) - cho_solve((c, low), np.eye(len(x)), check_finite=False)
    grad = -0.5 * np.array([np.sum(w * kf * d2), np.sum(w * 2.0 * kf), np.trace(w) * 2.0 * sn**2])
    return nll, grad


def fit_gp(x: np.ndarray, y: np.ndarray, grid: np.ndarray, cfg: RoadContextConfig):
    """Posterior mean and std of the latent speed on ``grid``, and the hyper-parameters (ℓ, σ_f, σ_n).

    The prior mean is the data mean; hyper-parameters maximise the log marginal likelihood (Rasmussen &
    Williams 2006, Eq. 5.8) within the config's bounds, from a fixed start, so the fit is deterministic.
    """
    mu = float(y.mean())
    r = y - mu
    sf0 = float(np.clip(r.std(), *cfg.signal_std_bounds)) if r.std() > 0 else cfg.signal_std_bounds[0]
    theta0 = np.log([cfg.length_scale, sf0, cfg.noise_std])
    if cfg.fit_hyperparameters and len(x) >= 3:
        bounds = np.log([cfg.length_scale_bounds, cfg.signal_std_bounds, cfg.noise_std_bounds])
        res = minimize(_neg_log_marginal_likelihood, np.clip(theta0, bounds[:, 0], bounds[:, 1]), args=(x, r),
                       jac=True, method="L-BFGS-B", bounds=bounds)
        theta = res.x if np.all(np.isfinite(res.x)) else theta0
    else:
        theta = theta0
    ell, sf, sn = np.exp(theta)
    k = _rbf(x, x, ell, sf)
    k[np.diag_indices_from(k)] += sn**2 + JITTER
    c, low = cho_factor(k, lower=True)
    alpha = cho_solve((c, low), r)
    ks = _rbf(grid, x, ell, sf)
    mean = mu + ks @ alpha
    v = solve_triangular(np.tril(c), ks.T, lower=True)
    var = np.maximum(sf**2 - np.sum(v * v, axis=0), 0.0)
    return np.maximum(mean, 0.0), np.sqrt(var), np.array([ell, sf, sn])


# ---------------------------------------------------------------------------------------------------------
# demonstrations
# ---------------------------------------------------------------------------------------------------------

def demonstrate(scenario, route: Route, s0: float, v0: float, cfg: RoadContextConfig):
    """One NORMAL vehicle alone on ``route`` from ``s0`` [m] at ``v0`` [m/s]: arrays (s along route, speed)."""
    model = DriverModel(scenario.network, route, Intention.NORMAL, cfg.vehicle_length, scenario.driver)
    pursuit = PurePursuit()
    dt = scenario.sim.dt
    x, y, h = route.point_at(s0)
    state = CarState(float(x), float(y), float(h), float(v0))
    s, t = float(s0), 0.0
    ss, vs = [], []
    while s < route.length and t < cfg.max_demo_time:
        steer, s = pursuit.steer(route, state.x, state.y, state.heading, state.speed, s)
        ss.append(s)
        vs.append(state.speed)
        acc = model.acceleration(s, state.speed, [])  # alone: no leader, nobody to give way to
        state = step_car(state, acc, steer, dt)
        t += dt
    return np.array(ss), np.array(vs)


def _demonstrations(scenario, cfg: RoadContextConfig) -> dict[tuple[str, str], tuple[np.ndarray, np.ndarray]]:
    """(route id, lane id) → (s along the lane [m], speed [m/s]) from every demonstration on that route."""
    out: dict[tuple[str, str], list] = {}
    for k, rid in enumerate(sorted(scenario.network.routes)):
        route = scenario.network.routes[rid]
        rng = np.random.default_rng([cfg.demo_seed, k])
        # start speeds evenly spread over the range (their mean is the limit), in a seeded order; seeded starts
        factors = rng.permutation(np.linspace(*cfg.start_speed_factor, cfg.demos_per_route))
        for factor in factors:
            s0 = float(rng.uniform(0.0, min(cfg.start_window, 0.5 * route.length)))
            v0 = float(factor * route.speed_limit(s0))
            s, v = demonstrate(scenario, route, s0, v0, cfg)
            idx = route.lane_index(s)
            for i, lane in enumerate(route.lanes):
                m = idx == i
                if m.any():
                    out.setdefault((rid, lane.id), []).append((s[m] - route.lane_start[i], v[m]))
    return {key: (np.concatenate([a for a, _ in parts]), np.concatenate([b for _, b in parts]))
            for key, parts in out.items()}


def _bin_means(s: np.ndarray, v: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean arc length and mean speed of the samples in each ``width`` [m] bin that has any.

    The demonstrations differ by their start speed, a spread that shrinks along the road; averaging them
    first leaves the GP the mean profile with a near-homoscedastic noise, which a stationary GP fits well
    (fitting the raw spread would smooth the mean through the narrow end and disagree at lane joins).
    """
    idx = np.floor(s / width).astype(int)
    bins, inv, counts = np.unique(idx, return_inverse=True, return_counts=True)
    return np.bincount(inv, s) / counts, np.bincount(inv, v) / counts


def _setting(scenario, cfg: RoadContextConfig) -> dict:
    """Everything the demonstrations and the learning read, but the demonstrations themselves."""
    net = scenario.network
    return {
        "version": CONTEXT_VERSION,
        "lanes": [[lid, net.lanes[lid].line.points.tolist(), net.lanes[lid].speed_limit, net.lanes[lid].priority,
                   net.lanes[lid].width] for lid in sorted(net.lanes)],
        "routes": [[rid, [lane.id for lane in net.routes[rid].lanes]] for rid in sorted(net.routes)],
        "driver": dataclasses.asdict(scenario.driver),
        "dt": scenario.sim.dt,
        "demo": cfg.demo_key(),
        "kinematics": [kinematics.WHEELBASE, kinematics.MAX_STEER, kinematics.MAX_SPEED,
                       dataclasses.asdict(PurePursuit()), SPEED_FACTOR.tolist()],
    }


def _cache_key(scenario, cfg: RoadContextConfig, demos) -> str:
    """A hash of the demonstrations themselves (so any change to the driver model or the kinematics that
    changes them invalidates the cache) and of everything else the learning reads."""
    digest = hashlib.sha256()
    for k in sorted(demos):
        digest.update(repr(k).encode())
        for a in demos[k]:
            digest.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    payload = {"demonstrations": digest.hexdigest(), **_setting(scenario, cfg)}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def _stamp(path: Path):
    """The cache file's (mtime, size), or None when it is gone."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_mtime_ns, st.st_size


def default_cache_dir() -> Path:
    return Path(os.environ.get("CPOD_CACHE_DIR") or Path.home() / ".cache" / "cpod")


# ---------------------------------------------------------------------------------------------------------
# the road context
# ---------------------------------------------------------------------------------------------------------

class RoadContext:
    """Reference speeds, branch and route probabilities, and lane matching for one scenario's road network."""

    def __init__(self, scenario, config: RoadContextConfig, segments: dict[tuple[str, str], _Table],
                 hyper: dict[tuple[str, str], np.ndarray], key: str):
        self.scenario = scenario
        self.network = scenario.network
        self.config = config
        self.key = key
        self.segments = segments  # (route id, lane id) → tabulated GP posterior
        self.hyper = hyper  # (route id, lane id) → (length scale [m], signal std [m/s], noise std [m/s])
        self.from_cache = False
        self.cache_path: Path | None = None
        self.build_seconds = 0.0  # wall time of build() (learning or loading) [s]
        self._route_weight = {rid: 1.0 for rid in self.network.routes}  # uniform route choice a priori
        self._routes_on_lane: dict[str, list[str]] = {lid: [] for lid in self.network.lanes}
        for rid in sorted(self.network.routes):
            for lane in self.network.routes[rid].lanes:
                if rid not in self._routes_on_lane[lane.id]:
                    self._routes_on_lane[lane.id].append(rid)
        self._lane_tables = {lid: self._pooled(lid) for lid in self.network.lanes}
        self._route_tables = {rid: self._route_table(rid) for rid in self.network.routes}
        self._lane_order = sorted(self.network.lanes)

    # ---- construction ------------------------------------------------------------------------------------

    @classmethod
    def build(cls, scenario, config: RoadContextConfig | None = None, cache_dir: str | os.PathLike | None = None,
              use_cache: bool = True) -> "RoadContext":
        """Learn the road context of ``scenario`` from demonstrations, or load it from the cache."""
        cfg = config or RoadContextConfig()
        t0 = time.perf_counter()
        # within one process the code cannot change: the same setting gives the same context, without
        # simulating the demonstrations again (0.5 s, a tenth of a trial: an evaluation builds one a trial)
        folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        setting = json.dumps([str(folder), _setting(scenario, cfg)], sort_keys=True) if use_cache else None
        hit = _BUILT.get(setting)
        if hit is not None and _stamp(hit[3]) == hit[4]:  # and only while its cache file is the one it wrote
            segments, hyper, key, path, _ = hit
            ctx = cls(scenario, cfg, segments, hyper, key)
            ctx.from_cache, ctx.cache_path, ctx.build_seconds = True, path, time.perf_counter() - t0
            return ctx
        demos = _demonstrations(scenario, cfg)  # cheap next to the GP fit; they key the cache
        key = _cache_key(scenario, cfg, demos)
        path = folder / f"road_context-{scenario.name}-{key[:20]}.npz"
        loaded = cls._load(path, key) if use_cache and path.is_file() else None
        if loaded is not None:
            segments, hyper = loaded
            ctx = cls(scenario, cfg, segments, hyper, key)
            ctx.from_cache = True
        else:
            segments, hyper = cls._learn(scenario, cfg, demos)
            ctx = cls(scenario, cfg, segments, hyper, key)
            if use_cache:
                cls._save(path, key, segments, hyper)
        ctx.cache_path = path if use_cache else None
        ctx.build_seconds = time.perf_counter() - t0
        if setting is not None:
            _BUILT[setting] = (segments, hyper, key, path, _stamp(path))
        return ctx

    @staticmethod
    def _learn(scenario, cfg: RoadContextConfig, demos):
        rng = np.random.default_rng([cfg.demo_seed, 10_007])  # the subsample's own stream
        segments, hyper = {}, {}
        for (rid, lid), (s, v) in sorted(demos.items()):
            lane = scenario.network.lanes[lid]
            s, v = _bin_means(s, v, max(cfg.bin_width, lane.length / cfg.max_points))
            if len(s) > cfg.max_points:
                keep = np.sort(rng.choice(len(s), cfg.max_points, replace=False))
                s, v = s[keep], v[keep]
            grid = np.linspace(0.0, lane.length, int(np.ceil(lane.length / cfg.grid_step)) + 1)
            mean, std, theta = fit_gp(s, v, grid, cfg)
            segments[(rid, lid)] = _Table(grid, mean, std)
            hyper[(rid, lid)] = theta
        # a segment no demonstration reached (a route never driven that far): the speed limit, fully uncertain
        for rid, route in scenario.network.routes.items():
            for lane in route.lanes:
                if (rid, lane.id) not in segments:
                    grid = np.linspace(0.0, lane.length, int(np.ceil(lane.length / cfg.grid_step)) + 1)
                    segments[(rid, lane.id)] = _Table(grid, np.full_like(grid, lane.speed_limit),
                                                      np.full_like(grid, lane.speed_limit))
                    hyper[(rid, lane.id)] = np.full(3, np.nan)
        return segments, hyper

    @staticmethod
    def _save(path: Path, key: str, segments, hyper) -> None:
        names = sorted(segments)
        arrays = {"key": np.array(key), "version": np.array(CONTEXT_VERSION),
                  "routes": np.array([r for r, _ in names]), "lanes": np.array([l for _, l in names])}
        for i, name in enumerate(names):
            t = segments[name]
            arrays[f"s_{i}"], arrays[f"mean_{i}"], arrays[f"std_{i}"] = t.s, t.mean, t.std
            arrays[f"hyper_{i}"] = hyper[name]
        tmp = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **arrays)
            os.replace(tmp, path)  # atomic: a concurrent reader never sees half a file
            tmp = None
        except OSError as e:  # a read-only or full disk costs the cache, not the run
            log.warning("road context: cannot write the cache %s: %s", path, e)
        finally:
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)

    @staticmethod
    def _load(path: Path, key: str):
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["key"]) != key or int(z["version"]) != CONTEXT_VERSION:
                    raise ValueError("the key does not match")
                segments, hyper = {}, {}
                for i, (rid, lid) in enumerate(zip(z["routes"].tolist(), z["lanes"].tolist())):
                    t = _Table(z[f"s_{i}"], z[f"mean_{i}"], z[f"std_{i}"])
                    if not (t.s.shape == t.mean.shape == t.std.shape and t.s.ndim == 1 and len(t.s) >= 2
                            and np.all(np.isfinite(t.mean)) and np.all(np.isfinite(t.std))):
                        raise ValueError(f"bad table for {rid}/{lid}")
                    segments[(rid, lid)] = t
                    hyper[(rid, lid)] = z[f"hyper_{i}"]
            return segments, hyper
        except Exception as e:  # any unreadable cache is rebuilt, never fatal
            log.warning("road context: rebuilding the unreadable cache %s (%s: %s)", path, type(e).__name__, e)
            return None

    def _pooled(self, lane_id: str) -> _Table:
        """The lane's table without a route: the mixture of its route segments, weighted by route probability."""
        probs = self.route_probabilities(lane_id)
        if not probs:
            lane = self.network.lanes[lane_id]
            grid = np.array([0.0, lane.length])
            return _Table(grid, np.full(2, lane.speed_limit), np.full(2, lane.speed_limit))
        tabs = [(p, self.segments[(rid, lane_id)]) for rid, p in probs.items()]
        grid = tabs[0][1].s
        mean = sum(p * t.mean for p, t in tabs)
        second = sum(p * (t.std**2 + t.mean**2) for p, t in tabs)
        return _Table(grid, mean, np.sqrt(np.maximum(second - mean**2, 0.0)))

    def _route_table(self, route_id: str) -> _Table:
        route = self.network.routes[route_id]
        parts = []
        for i, lane in enumerate(route.lanes):
            t = self.segments[(route_id, lane.id)]
            sl = slice(None) if i == len(route.lanes) - 1 else slice(0, -1)  # no repeated s at lane joins
            parts.append((t.s[sl] + route.lane_start[i], t.mean[sl], t.std[sl]))
        return _Table(*(np.concatenate([p[k] for p in parts]) for k in range(3)))

    # ---- reference speed ---------------------------------------------------------------------------------

    def v_ref(self, lane_id: str, s, route_id: str | None = None):
        """Reference speed [m/s] at arc length ``s`` [m] along a lane (vectorised over ``s``).

        With ``route_id``, that route's demonstrations; without, the mixture over the routes on the lane.
        """
        t = self._lane_tables[lane_id] if route_id is None else self.segments[(route_id, lane_id)]
        return np.interp(s, t.s, t.mean)

    def v_ref_std(self, lane_id: str, s, route_id: str | None = None):
        """Posterior std [m/s] of ``v_ref`` (the mixture's spread too when no route is given)."""
        t = self._lane_tables[lane_id] if route_id is None else self.segments[(route_id, lane_id)]
        return np.interp(s, t.s, t.std)

    def v_ref_route(self, route_id: str, s):
        """Reference speed [m/s] at arc lengths ``s`` [m] along a route, across its lanes (vectorised).

        Clamped to the first and last tabulated values before the route's start and past its end.
        """
        t = self._route_tables[route_id]
        return np.interp(s, t.s, t.mean)

    def v_ref_std_route(self, route_id: str, s):
        t = self._route_tables[route_id]
        return np.interp(s, t.s, t.std)

    def speed_sigma(self, v_ref):
        """Std [m/s] of the speed observation, ``Σ = v_ref/σ`` (paper §IV-B-3), with ``v_ref`` floored."""
        return np.maximum(v_ref, self.config.v_ref_floor) / self.config.sigma

    # ---- branches and routes -----------------------------------------------------------------------------

    def successors(self, lane_id: str) -> list[str]:
        """Lanes that start where ``lane_id`` ends (within 1 m), or follow it in some route."""
        lane = self.network.lanes[lane_id]
        end = lane.line.points[-1]
        out = {lid for lid, other in self.network.lanes.items()
               if lid != lane_id and np.hypot(*(other.line.points[0] - end)) <= 1.0}
        for route in self.network.routes.values():
            ids = [l.id for l in route.lanes]
            out |= {ids[i + 1] for i in range(len(ids) - 1) if ids[i] == lane_id}
        return sorted(out)

    def branch_probabilities(self, lane_id: str) -> dict[str, float]:
        """Successor lane → probability of taking it at the end of ``lane_id``.

        Counts the routes (each weighted by its prior) that continue onto each successor; uniform over the
        geometric successors when no route continues; empty at a dead end.
        """
        succ = self.successors(lane_id)
        counts = dict.fromkeys(succ, 0.0)
        for rid, route in self.network.routes.items():
            ids = [l.id for l in route.lanes]
            for i in range(len(ids) - 1):
                if ids[i] == lane_id:
                    counts[ids[i + 1]] += self._route_weight[rid]
        total = sum(counts.values())
        if total <= 0:
            return {lid: 1.0 / len(succ) for lid in succ} if succ else {}
        return {lid: c / total for lid, c in counts.items()}

    def route_probabilities(self, lane_id: str) -> dict[str, float]:
        """Route id → probability that a vehicle on ``lane_id`` follows it, over the routes containing the lane.

        Proportional to each route's prior weight (uniform); summed over the routes that take a successor it
        equals that successor's branch probability. Empty for a lane that no route uses.
        """
        rids = self._routes_on_lane[lane_id]
        total = sum(self._route_weight[r] for r in rids)
        return {r: self._route_weight[r] / total for r in rids} if total > 0 else {}

    def routes_on_lane(self, lane_id: str) -> tuple[str, ...]:
        return tuple(self._routes_on_lane[lane_id])

    # ---- lane matching -----------------------------------------------------------------------------------

    def locate(self, x: float, y: float, heading: float) -> LaneFix | None:
        """The most likely lane of a world-frame object [m, m, rad], its route candidates, or None off-road.

        Every lane is a match when the object is within ``lateral_gate`` lane widths of its centreline, drives
        along it, and does not project before its start or past its end. Overlapping matches (at lane joins,
        or where a turn meets the road it turns onto) are weighted by how well they fit, and their routes
        combined.
        """
        cfg = self.config
        matches = []  # (score, lane, s, lateral)
        for lid in self._lane_order:
            lane = self.network.lanes[lid]
            s, lat = lane.line.project((x, y))
            if s > lane.length + cfg.end_tolerance:
                continue
            fx, fy, h = lane.line.point_at(s)
            # the distance to the foot point gates, not |lat|: project() gives 0 for a point in line with a
            # segment beyond its clamped end
            if np.hypot(x - float(fx), y - float(fy)) > cfg.lateral_gate * lane.width:
                continue
            along = (x - float(fx)) * np.cos(h) + (y - float(fy)) * np.sin(h)  # < 0: before the lane's start
            if along < -cfg.end_tolerance:
                continue
            dh = abs(float(wrap_angle(heading - float(h))))
            if dh > cfg.max_heading_error:
                continue
            overshoot = max(0.0, s - lane.length, -along) / cfg.end_tolerance
            score = (lat / (0.5 * lane.width)) ** 2 + (dh / cfg.max_heading_error) ** 2 + overshoot**2
            matches.append((score, lid, min(s, lane.length), lat))
        if not matches:
            return None
        matches.sort(key=lambda m: (m[0], m[1]))
        routes: dict[str, float] = {}
        route_s: dict[str, float] = {}
        for score, lid, s, _ in matches:
            w = float(np.exp(-0.5 * score))
            for rid, p in self.route_probabilities(lid).items():
                routes[rid] = routes.get(rid, 0.0) + w * p
                if rid not in route_s:  # the best-fitting lane on that route gives its arc length
                    route = self.network.routes[rid]
                    i = next(k for k, lane in enumerate(route.lanes) if lane.id == lid)
                    route_s[rid] = float(route.lane_start[i] + s)
        total = sum(routes.values())
        routes = {r: p / total for r, p in sorted(routes.items())} if total > 0 else {}
        _, lid, s, lat = matches[0]
        return LaneFix(lid, float(s), float(lat), routes, {r: route_s[r] for r in routes})
