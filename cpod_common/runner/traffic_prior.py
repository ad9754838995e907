"""``python -m cpod_common.runner.traffic_prior``: the occluded-traffic prior (``[[traffic]]``) and the planning
switch rate (``[planner.model] intention_switch``) by the likelihood of the observed traffic, comparing no modes.

    python -m cpod_common.runner.traffic_prior --scenario single_lane --seeds 0-99

Every development seed runs in process with every vehicle on the driver model (no planner, no mode). At each
ego decision tick the tool keeps the belief of :class:`~cpod_common.planning.occluded_traffic.OccludedTraffic`
as the ego agent keeps it (the same View from the ego's own map; no V2V), with unit density: the survival
fields f_ι(x) do not depend on the density. Per ``[[traffic]]`` lane and decision t it records, inside the
window :meth:`OccludedTraffic.sample` draws from (within reach of the ego, ahead of it on its own route),

- F_ι,t = Σ_x f_ι(x)·STEP_M, the field's mass [m];
- the true vehicles there that have never been in the ego's own local map, each with its true intention ι_i
  and the field f_ι_i(x_i) where it is.

The criterion is the Poisson log-likelihood of those vehicles under the intensity ρ·w_ι·f_ι(x) [1/m]:
``L(ρ, w) = Σ_i log(ρ w_ι_i f_ι_i(x_i)) − ρ Σ_t Σ_ι w_ι F_ι,t`` over decisions and seeds (a vehicle hidden
for many decisions counts at each: a pseudo-likelihood). For fixed w the density is ``ρ = N / Σ_ι w_ι G_ι``
(G_ι = Σ_t F_ι,t); the weights maximise the profile ``Σ_ι (n_ι + α) log w_ι − N log Σ_ι w_ι G_ι``, with a
Dirichlet pseudo-count α per intention so that an intention never seen keeps a small weight. In the
coordinates w = softmax(u) that profile is concave (a linear term less two log-sum-exps), so Newton's method
finds its one maximum. Neither optimum depends on the values f(x_i); they only enter L, where a true vehicle
at a point the model's flow has cleared (f = 0) would make it −inf: f is floored at :data:`FIELD_FLOOR` there,
and how often that happens is counted.

The switch rate is the maximum-likelihood chance per planning step (``[planner.model] step_s``) that a
non-ego vehicle's true intention changes: changes / vehicle-steps over every trial.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field

import numpy as np

from ..command_line import OneLineParser
from ..planning.cpod_model import RouteTables
from ..planning.occluded_traffic import STEP_M, OccludedTraffic
from ..planning.occluded_vehicles import UnseenVehicles
from ..planning.planner_config import PlannerConfig
from ..planning.road_context import RoadContext
from ..world import scenarios
from ..world.intention import Intention
from ..world.perception import perceived_objects
from .map_value import seed_range
from .simulation import Simulation, default_agents

FIELD_FLOOR = 1e-3  # f at a true unseen vehicle where the model's field is 0 (only the reported L depends on it) [-]
PSEUDO_COUNT = 1.0  # the Dirichlet pseudo-count per intention added to the weights' counts [vehicles]
N_INTENTIONS = len(Intention)
PER_KM = 1000.0  # [m/km]


# ---------------------------------------------------------------------------------------------- the evidence
@dataclass
class LaneEvidence:
    """What the likelihood of one traffic lane needs, summed over decisions and seeds."""

    lane: str
    decisions: int = 0
    counts: np.ndarray = field(default_factory=lambda: np.zeros(N_INTENTIONS, dtype=np.int64))  # n_ι
    mass_m: np.ndarray = field(default_factory=lambda: np.zeros(N_INTENTIONS))  # G_ι = Σ_t F_ι,t [m]
    log_field: float = 0.0  # Σ_i log f_ι_i(x_i), floored
    floored: int = 0  # true unseen vehicles at a point where the field was 0

    def add(self, mass_m, unseen) -> None:
        """One decision: the field's mass in the window per intention [m], and ``(intention, f)`` per true
        unseen vehicle in it."""
        self.decisions += 1
        self.mass_m += np.asarray(mass_m, dtype=float)
        for intention, f in unseen:
            self.counts[int(intention)] += 1
            if f <= 0.0:
                self.floored += 1
            self.log_field += math.log(max(float(f), FIELD_FLOOR))

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def log_likelihood(self, density_per_km: float, weights) -> float:
        """L at density ρ [1/km] and intention weights w (normalised here)."""
        w = np.asarray(weights, dtype=float)
        w = w / w.sum()
        rho = density_per_km / PER_KM
        expected = rho * float(w @ self.mass_m)
        if self.n == 0:
            return -expected
        if rho <= 0.0 or np.any((self.counts > 0) & (w <= 0.0)):
            return -math.inf
        seen = self.counts > 0
        return float(self.n * math.log(rho) + self.counts[seen] @ np.log(w[seen]) + self.log_field - expected)


def density_for(weights, n: int, mass_m) -> float:
    """The maximum-likelihood density [1/km] for fixed weights: N / Σ_ι w_ι G_ι (inf when the window never held
    field mass yet held vehicles)."""
    w = np.asarray(weights, dtype=float)
    expected_m = float((w / w.sum()) @ np.asarray(mass_m, dtype=float))
    if n == 0:
        return 0.0
    return math.inf if expected_m <= 0.0 else PER_KM * n / expected_m


def fit_weights(counts, mass_m, pseudo_count: float = PSEUDO_COUNT, tol: float = 1e-12) -> np.ndarray:
    """The intention weights that maximise ``Σ (n_ι + α) log w_ι − N log Σ w_ι G_ι`` on the simplex."""
    n = np.asarray(counts, dtype=float)
    g = np.asarray(mass_m, dtype=float)
    c, k, total = n + pseudo_count, len(n), float(n.sum())
    if total == 0.0 or g.sum() <= 0.0:  # no vehicle, or no field mass to weigh: the pseudo-counts alone
        return c / c.sum() if c.sum() > 0 else np.full(k, 1.0 / k)
    if pseudo_count == 0.0:  # closed form: w_ι ∝ n_ι / G_ι (the intensity n_ι / G_ι of each intention)
        if np.any((n > 0) & (g <= 0)):
            raise ValueError("an intention seen where its field never had mass: its weight is unbounded")
        rate = np.where(n > 0, n / np.where(g > 0, g, 1.0), 0.0)
        return rate / rate.sum()
    # Newton on u (w = softmax(u)): J(u) = c·u − kα LSE(u) − N LSE(u + log G), concave; flat along u + const
    log_g = np.where(g > 0, np.log(np.where(g > 0, g, 1.0)), -np.inf)

    def parts(u):
        w = np.exp(u - u.max())
        w /= w.sum()
        z = u + log_g
        zm = z[np.isfinite(z)].max()
        q = np.exp(z - zm)
        q /= q.sum()
        lse_u = u.max() + math.log(np.exp(u - u.max()).sum())
        lse_z = zm + math.log(np.exp(z - zm).sum())
        return w, q, float(c @ u - k * pseudo_count * lse_u - total * lse_z)

    u = np.log(c)  # the pseudo-counted shares: a start inside the simplex
    for _ in range(200):
        w, q, value = parts(u)
        grad = c - k * pseudo_count * w - total * q
        if np.abs(grad).max() <= tol * c.sum():
            break
        hess = -k * pseudo_count * (np.diag(w) - np.outer(w, w)) - total * (np.diag(q) - np.outer(q, q))
        step = np.linalg.solve(hess - np.ones((k, k)), -grad)  # the ones term fixes the flat direction
        t = 1.0
        while parts(u + t * step)[2] < value - 1e-15 * abs(value) and t > 1e-10:  # backtrack: never go down
            t *= 0.5
        u = u + t * step
    w = np.exp(u - u.max())
    return w / w.sum()


def switch_counts(trial, vehicles, duration_s: float, step_s: float) -> tuple[int, int]:
    """(intention changes, vehicle-steps) of ``vehicles`` over the planning steps k·step_s → (k+1)·step_s that
    end within ``duration_s``."""
    steps = int(math.floor(duration_s / step_s + 1e-9))
    changes = 0
    for vid in vehicles:
        init = trial.vehicles[vid]
        truth = [init.intention_at(k * step_s) for k in range(steps + 1)]
        changes += sum(a != b for a, b in zip(truth, truth[1:]))
    return changes, steps * len(vehicles)


# ------------------------------------------------------------------------------------------- one trial
class BeliefParts:
    """What every trial of a scenario shares: the road context, the route tables and the sight table."""

    def __init__(self, scenario):
        if not scenario.traffic:
            raise ValueError(f"scenario {scenario.name!r} has no [[traffic]] lanes")
        self.scenario = scenario
        self.context = RoadContext.build(scenario)
        tables = RouteTables.build(scenario.network, self.context.v_ref_route)
        cfg = PlannerConfig.from_table(scenario.planner)
        self.unseen = UnseenVehicles(scenario, self.context, tables, scenario.ego.route, cfg.track_memory_s)
        self.reach_m = cfg.relevance_m  # the planner's reach, which sample() is given
        self.step_s = cfg.model.step_s

    def belief(self) -> OccludedTraffic:
        """A fresh belief (every field 1), as the ego agent starts a trial with."""
        return OccludedTraffic(self.scenario, self.context, self.unseen.sight, self.scenario.ego.route)


def _window(lane, network, ego_route: str, ego_s: float, ego_xy, reach_m: float) -> np.ndarray:
    """The lane's points :meth:`OccludedTraffic.sample` draws from: within ``reach_m`` of the ego, and ahead of
    it when the lane is on its own route."""
    near = np.hypot(lane.points[0] - ego_xy[0], lane.points[1] - ego_xy[1]) <= reach_m
    route = network.routes[ego_route]
    ids = [ln.id for ln in route.lanes]
    if lane.spec.lane in ids:
        near &= float(route.lane_start[ids.index(lane.spec.lane)]) + lane.x > ego_s
    return near


def _on_lane(network, route_id: str, s: float, lane_id: str) -> float | None:
    """A vehicle's position along ``lane_id`` [m] when its route runs along that lane there, else None."""
    route = network.routes[route_id]
    ids = [ln.id for ln in route.lanes]
    if lane_id not in ids:
        return None
    k = ids.index(lane_id)
    x = s - float(route.lane_start[k])
    return x if 0.0 <= x <= float(route.lanes[k].length) else None


class _BeliefObserver:
    """The ego on the driver model, keeping beside it the unit-density belief the ego agent would keep."""

    def __init__(self, inner, parts: BeliefParts, trial, reach_m: float):
        self.vehicle_id = inner.vehicle_id
        self.inner, self.parts, self.trial, self.reach_m = inner, parts, trial, reach_m
        sc = parts.scenario
        self.decision_every = round(sc.sim.decision_period / sc.sim.dt)
        self.traffic = parts.belief()
        self.world = None  # the Simulation's world, set once it exists
        self.ever_seen: set[str] = set()  # every vehicle the ego's own local map has held so far
        self.evidence = {lane.spec.lane: LaneEvidence(lane.spec.lane) for lane in self.traffic.lanes}

    def act(self, frame, v2v=None):
        control = self.inner.act(frame, v2v)
        self.ever_seen.update(o.id for o in frame.map.objects)
        if frame.tick % self.decision_every == 0:
            self._decide(frame)
        return control

    def v2v_sources(self) -> tuple[str, ...]:
        return ()

    def _decide(self, frame) -> None:
        sc, world = self.parts.scenario, self.world
        ego_route, ego_s = sc.ego.route, self.inner.s  # the ego's own arc-length estimate, as EgoAgent's
        view = self.parts.unseen.view_of(ego_route, ego_s, perceived_objects(frame.map))
        self.traffic.update(sc.sim.decision_period, [view])  # as EgoAgent._update_unseen, without the IOV's map
        ego_xy = (frame.own.x, frame.own.y)
        for lane in self.traffic.lanes:
            near = _window(lane, sc.network, ego_route, ego_s, ego_xy, self.reach_m)
            unseen = []
            for v in sc.vehicles:
                if v.id == sc.ego.id or v.id in self.ever_seen:
                    continue
                x = _on_lane(sc.network, v.route, world.s[v.id], lane.spec.lane)
                if x is None:
                    continue
                i = min(int(round(x / STEP_M)), len(lane.x) - 1)
                if near[i]:
                    intention = self.trial.vehicles[v.id].intention_at(frame.t)
                    unseen.append((int(intention), float(lane.f[int(intention), i])))
            self.evidence[lane.spec.lane].add(lane.f[:, near].sum(axis=1) * STEP_M, unseen)


@dataclass
class TrialEvidence:
    seed: int
    lanes: dict[str, LaneEvidence]
    switches: int
    vehicle_steps: int
    pedestrian_switches: int = 0  # the same, of the pedestrians alone (the others' are switches, vehicle_steps)
    pedestrian_steps: int = 0


def trial_evidence(parts: BeliefParts, seed: int, reach_m: float | None = None, trial=None) -> TrialEvidence:
    """One trial on the driver model (``trial`` overrides the one drawn from ``seed``): its lanes' evidence and
    its non-ego vehicles' intention changes."""
    sc = parts.scenario
    drawn = trial if trial is not None else sc.draw(seed)
    agents = default_agents(sc, drawn)
    observer = agents[sc.ego.id] = _BeliefObserver(agents[sc.ego.id], parts, drawn,
                                                   parts.reach_m if reach_m is None else reach_m)
    sim = Simulation(sc, seed, agents=agents, trial=drawn)
    observer.world = sim.world
    sim.run()
    others = [v.id for v in sc.vehicles if v.id != sc.ego.id and v.kind != "pedestrian"]
    walkers = [v.id for v in sc.vehicles if v.id != sc.ego.id and v.kind == "pedestrian"]
    switches, steps = switch_counts(drawn, others, sim.world.t, parts.step_s)
    walker_switches, walker_steps = switch_counts(drawn, walkers, sim.world.t, parts.step_s)
    return TrialEvidence(seed, observer.evidence, switches, steps, walker_switches, walker_steps)


# ------------------------------------------------------------------------------------------- all seeds
@dataclass
class LaneFit:
    evidence: LaneEvidence
    current: tuple[float, np.ndarray]  # the scenario's density [1/km] and weights
    density_per_km: float
    weights: np.ndarray

    @property
    def best(self) -> float:
        return self.evidence.log_likelihood(self.density_per_km, self.weights)

    @property
    def at_current(self) -> float:
        return self.evidence.log_likelihood(*self.current)


@dataclass
class TrafficPrior:
    lanes: list[LaneFit]
    switches: int
    vehicle_steps: int
    pedestrian_switches: int = 0
    pedestrian_steps: int = 0

    @property
    def switch_rate(self) -> float:
        """Of the vehicles that are not pedestrians (``[planner.model] intention_switch``)."""
        return self.switches / self.vehicle_steps if self.vehicle_steps else 0.0

    @property
    def pedestrian_switch_rate(self) -> float | None:
        """Of the pedestrians (``[planner.model] pedestrian_switch``); None without any."""
        return self.pedestrian_switches / self.pedestrian_steps if self.pedestrian_steps else None


def traffic_prior(scenario, seeds, reach_m: float | None = None, pseudo_count: float = PSEUDO_COUNT) -> TrafficPrior:
    """The evidence of every seed, summed, and the prior that maximises its likelihood per lane."""
    parts = BeliefParts(scenario)
    total = {t.lane: LaneEvidence(t.lane) for t in scenario.traffic}
    switches = steps = walker_switches = walker_steps = 0
    for seed in seeds:
        one = trial_evidence(parts, seed, reach_m)
        for lane, ev in one.lanes.items():
            acc = total[lane]
            acc.decisions += ev.decisions
            acc.counts += ev.counts
            acc.mass_m += ev.mass_m
            acc.log_field += ev.log_field
            acc.floored += ev.floored
        switches += one.switches
        steps += one.vehicle_steps
        walker_switches += one.pedestrian_switches
        walker_steps += one.pedestrian_steps
    fits = []
    for spec in scenario.traffic:
        ev = total[spec.lane]
        w = fit_weights(ev.counts, ev.mass_m, pseudo_count)
        fits.append(LaneFit(ev, (spec.density_per_km, np.asarray(spec.intentions)), density_for(w, ev.n, ev.mass_m), w))
    return TrafficPrior(fits, switches, steps, walker_switches, walker_steps)


# ------------------------------------------------------------------------------------------- the command
def _weights_text(w) -> str:
    """``NAME = w, ...`` to 3 significant digits, so that a small weight does not print as 0."""
    return ", ".join(f"{Intention(i).name} = {float(x):.3g}" for i, x in enumerate(w))


def _per_intention(values, digits: str) -> str:
    return ", ".join(f"{Intention(i).name} {v:{digits}}" for i, v in enumerate(values))


def render(scenario, prior: TrafficPrior, command: str, seeds_text: str, reach_m: float, pseudo_count: float) -> str:
    """The table per lane, the switch rate and a TOML snippet to paste into the scenario."""
    lines = [f"{scenario.name}: the unseen traffic's likelihood on seeds {seeds_text} (every vehicle on the driver "
             f"model; reach {reach_m:g} m, pseudo-count {pseudo_count:g} per intention, field floor {FIELD_FLOOR:g})"]
    for fit in prior.lanes:
        ev = fit.evidence
        lines += [f"lane {ev.lane}: density {fit.density_per_km:.2f} /km, weights {{{_weights_text(fit.weights)}}}",
                  f"  N {ev.n} unseen vehicle-decisions ({_per_intention(ev.counts, 'd')}) over {ev.decisions} "
                  f"decisions; floored {ev.floored}",
                  f"  field mass in the window, summed over decisions [m]: {_per_intention(ev.mass_m, '.0f')}",
                  f"  log-likelihood {fit.best:.2f} at the optimum, {fit.at_current:.2f} at the scenario's "
                  f"{fit.current[0]:g} /km {{{_weights_text(fit.current[1])}}}"]
    step_s = PlannerConfig.from_table(scenario.planner).model.step_s
    lines.append(f"switch rate {prior.switch_rate:.4f} a {step_s:g} s step ({prior.switches} changes in "
                 f"{prior.vehicle_steps} vehicle-steps, pedestrians apart)")
    if prior.pedestrian_switch_rate is not None:
        lines.append(f"pedestrian switch rate {prior.pedestrian_switch_rate:.4f} a {step_s:g} s step "
                     f"({prior.pedestrian_switches} changes in {prior.pedestrian_steps} pedestrian-steps)")
    lines += ["", f"# chosen by the likelihood of the unseen traffic on development seeds {seeds_text} ({command})"]
    for fit in prior.lanes:
        lines += ["[[traffic]]", f'lane = "{fit.evidence.lane}"',
                  f"density_per_km = {fit.density_per_km:.1f}" if math.isfinite(fit.density_per_km)
                  else "# density_per_km: not identified (vehicles where the window never held field mass)",
                  f"intention = {{ {_weights_text(fit.weights)} }}"]
        kind = next((t.kind for t in scenario.traffic if t.lane == fit.evidence.lane), "car")
        lines += ([f'kind = "{kind}"'] if kind != "car" else []) + [""]
    lines += ["[planner.model]", f"intention_switch = {prior.switch_rate:.3g}"]
    if prior.pedestrian_switch_rate is not None:
        lines.append(f"pedestrian_switch = {prior.pedestrian_switch_rate:.3g}")
    return "\n".join(lines)


def _number(kind: str, lo: float, strict: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        if not math.isfinite(v) or v < lo or (strict and v == lo):
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text}")
        return v
    parse.__name__ = kind
    return parse


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m cpod_common.runner.traffic_prior", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="single_lane", help="a scenario name or a TOML path")
    p.add_argument("--seeds", type=seed_range, default="0-99", help="N or N-M, inclusive: development seeds")
    p.add_argument("--reach-m", type=_number("a positive distance in m", 0.0, True), default=None,
                   help="the window's reach from the ego [m] (default: the planner's relevance_m, 100)")
    p.add_argument("--pseudo-count", type=_number("a pseudo-count of 0 or more", 0.0, False), default=PSEUDO_COUNT,
                   help="Dirichlet pseudo-count per intention on the weights")
    args = p.parse_args(argv)
    try:
        scenario = scenarios.load(args.scenario)
        reach_m = PlannerConfig.from_table(scenario.planner).relevance_m if args.reach_m is None else args.reach_m
        if not scenario.traffic:
            raise ValueError(f"scenario {scenario.name!r} has no [[traffic]] lanes")
    except (ValueError, OSError) as e:
        p.error(str(e))  # one line, exit 2
    seeds = args.seeds
    seeds_text = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    command = f"python -m cpod_common.runner.traffic_prior --scenario {args.scenario} --seeds {seeds_text}"
    if args.reach_m is not None:
        command += f" --reach-m {args.reach_m:g}"
    if args.pseudo_count != PSEUDO_COUNT:
        command += f" --pseudo-count {args.pseudo_count:g}"
    prior = traffic_prior(scenario, seeds, reach_m, args.pseudo_count)
    print(render(scenario, prior, command, seeds_text, reach_m, args.pseudo_count))
    return 0


if __name__ == "__main__":
    sys.exit(main())
