"""``python -m cpod_common.runner.braking_prediction``: how well the planner's model predicts the speeds of the
vehicles it observes 1-3 s ahead, and how its braking detector fires, per setting of the model, comparing no
planner modes.

    python -m cpod_common.runner.braking_prediction --scenario single_lane --seeds 0-29 \\
        --set brake_hold_s=0,1,3,inf --set brake_z=2,2.5,3

Every development seed runs in process with every vehicle, the ego included, on the driver model. Beside the ego
rides a shadow :class:`~cpod_common.planning.ego_agent.EgoAgent` per setting, in mode cpwo, fed the ego's own
SensorFrames every tick (its controls are discarded), so that its speed estimator, beliefs and occlusion
hypotheses see what a planning ego sees. At each decision tick it builds the search's inputs
(:meth:`EgoAgent.search_inputs`: the model and its weighted particles, no search), and every particle is rolled
forward by the model's own ``step`` under (DEACTIVE, CONSTANT), the rollouts' random numbers from
``[seed, PREDICTION_STREAM, tick]`` for every setting alike. Each vehicle the ego observes now (not the
occlusion hypotheses) gets the weighted mean of its predicted speeds after 2, 4 and 6 steps (1, 2, 3 s),
set against the world's true speed then; decisions whose horizon passes the trial's end are left out there.

Per setting, the RMS error and the bias (predicted - true) of those speeds at 1/2/3 s, over

- all vehicle-decisions;
- *braking*: those where the model's braking column is < 0 in some particle (with ``brake_hold_s = 0`` the model
  has no column: those where the detector of the same floor and z fires, so that the row predicts without the
  term on the decisions where the others use it);
- *braking by the defaults*: the braking decisions of the defaults' row, the same set for every row (a row with
  another detector, ``brake_z`` say, is compared on the decisions where the defaults model braking);
- *truly braking*: those where the vehicle's true speed fell by at least :data:`NOT_BRAKING_DROP_MPS` over the
  last :data:`~cpod_common.planning.motion_estimate.RECENT_S` (the same set for every setting);

and the detector's record: its *false alarms*, the share of vehicle-decisions that are not truly braking (the
true speed fell by less than that) where the vehicle has a braking column, and the *delay* from each true
braking onset (a braking episode of the situation audit, :func:`~cpod_common.runner.situation.braking_episodes`
at ``BRAKE_MPS2``, that takes at least ``EVENT_DROP_MPS`` off the speed, of a vehicle observed at the first
decision after it) to the first decision that gives it a braking column, a miss counting as never.
``--set KEY=V1,V2,...`` (any ``[planner.model]`` field, repeatable) adds a row per value, each varied alone
around the scenario's own settings. The output is the same for the same arguments; ``--timing`` adds the time
of each setting's decision (its search inputs and a DESPOT search from them, the settings in turn on every
decision), which is wall time.
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..command_line import OneLineParser
from ..planning.cpod_model import CONSTANT, EGO_COLS, VEH_COLS, CpodConfig
from ..planning.ego_agent import EgoAgent
from ..planning.motion_estimate import RECENT_S, WINDOW_S, observed_braking
from ..planning.planner_config import PlannerConfig, load_scenario
from ..planning.pomdp.despot import Despot
from ..planning.road_context import RoadContext
from .map_value import seed_range
from .simulation import Simulation, default_agents
from .situation import BRAKE_MPS2, EVENT_DROP_MPS, braking_episodes

HORIZON_STEPS = (2, 4, 6)  # model steps of 0.5 s: 1, 2, 3 s ahead
HORIZON_LABELS = tuple(f"{n * CpodConfig().step_s:g} s" for n in HORIZON_STEPS)
FIXED = ("step_s",)  # the model's step, which the horizons count in: not a setting to compare here
PREDICTION_STREAM = 5  # the rollouts' random numbers at decision tick k: [seed, PREDICTION_STREAM, k]
NOT_BRAKING_DROP_MPS = BRAKE_MPS2 * RECENT_S  # a vehicle whose true speed fell less than this over RECENT_S [m/s]
SUBSETS = ("all", "braking", "braking by the defaults", "truly braking")


# ---------------------------------------------------------------------------------------------- bookkeeping
@dataclass(frozen=True)
class VehicleDecision:
    """One observed vehicle at one decision: the model's predicted speeds and whether it modelled braking."""

    tick: int
    vid: str
    predicted_mps: tuple[float, ...]  # the weighted mean speed after each horizon [m/s]
    braking: bool  # the decision counts among the braking ones (see the module docstring)
    column: bool  # the model gave the vehicle a braking column (< 0 in some particle)


@dataclass
class Trace:
    """One trial under one setting: the true speeds and what the model predicted at each decision."""

    dt: float  # the world's tick [s]
    step_ticks: int  # ticks per model step
    horizons: tuple[int, ...]  # model steps ahead, one per entry of ``predicted_mps``
    truth: dict[str, list[float]]  # per vehicle, its true speed at tick 0, 1, ... [m/s]
    decision_ticks: list[int]  # every decision of the trial, in order
    decisions: list[VehicleDecision] = field(default_factory=list)
    has_column: bool = True  # False: the model carries no braking (brake_hold_s = 0)


def truly_braking(speeds: list[float], tick: int, dt: float) -> bool | None:
    """Whether the true speed fell by at least NOT_BRAKING_DROP_MPS over the last RECENT_S before ``tick``;
    None before that much history exists."""
    back = int(round(RECENT_S / dt))
    if tick < back or tick >= len(speeds):
        return None
    return speeds[tick - back] - speeds[tick] >= NOT_BRAKING_DROP_MPS - 1e-12


def braking_onsets(speeds: list[float], dt: float) -> list[tuple[int, int]]:
    """The true braking episodes ``(onset, end)`` ticks that take at least EVENT_DROP_MPS off the speed."""
    return [(a, b) for a, b in braking_episodes(speeds, dt, BRAKE_MPS2) if speeds[a] - speeds[b] >= EVENT_DROP_MPS]


def onset_delays(trace: Trace) -> list[float]:
    """Per true braking onset of a vehicle observed at the first decision at or after it: the time [s] to the first
    decision from then on that gives it a braking column, up to WINDOW_S after the episode's end; inf: none."""
    by_vid: dict[str, dict[int, bool]] = {}
    for d in trace.decisions:
        by_vid.setdefault(d.vid, {})[d.tick] = d.column
    window = int(round(WINDOW_S / trace.dt))
    out = []
    for vid, seen in sorted(by_vid.items()):
        for onset, end in braking_onsets(trace.truth[vid], trace.dt):
            i = bisect.bisect_left(trace.decision_ticks, onset)
            if i == len(trace.decision_ticks) or trace.decision_ticks[i] > end or trace.decision_ticks[i] not in seen:
                continue  # no decision while it braked, or the ego did not observe it then
            hit = next((k for k in trace.decision_ticks[i:] if k <= end + window and seen.get(k)), None)
            out.append(math.inf if hit is None else (hit - onset) * trace.dt)
    return out


@dataclass
class ErrorSums:
    """Per horizon: the count, sum and sum of squares of predicted - true speed [m/s]."""

    n: np.ndarray
    total: np.ndarray
    squares: np.ndarray

    @classmethod
    def empty(cls, horizons: int) -> "ErrorSums":
        return cls(np.zeros(horizons, dtype=np.int64), np.zeros(horizons), np.zeros(horizons))

    def add(self, h: int, error: float) -> None:
        self.n[h] += 1
        self.total[h] += error
        self.squares[h] += error * error

    def merge(self, other: "ErrorSums") -> None:
        self.n += other.n
        self.total += other.total
        self.squares += other.squares

    def rms(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(self.squares / self.n)

    def bias(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.total / self.n


@dataclass
class PredictionStats:
    """The errors per subset, false alarms and onset delays of one setting, summed over trials."""

    horizons: tuple[int, ...] = HORIZON_STEPS
    errors: dict[str, ErrorSums] = field(default_factory=dict)
    false_alarms: int = 0
    not_braking: int = 0  # vehicle-decisions not truly braking (with the history to tell)
    delays_s: list[float] = field(default_factory=list)
    has_column: bool = True

    def __post_init__(self):
        for name in SUBSETS:
            self.errors.setdefault(name, ErrorSums.empty(len(self.horizons)))

    def add_trace(self, trace: Trace, reference: set[tuple[int, str]] | None = None) -> None:
        """One trial's vehicle-decisions; ``reference``: the (tick, vehicle) of the defaults' braking decisions
        (None: this trace's own)."""
        if reference is None:
            reference = {(d.tick, d.vid) for d in trace.decisions if d.braking}
        assert tuple(trace.horizons) == tuple(self.horizons), "a trace of other horizons"
        self.has_column = self.has_column and trace.has_column
        for d in trace.decisions:
            speeds = trace.truth[d.vid]
            really = truly_braking(speeds, d.tick, trace.dt)
            for h, (steps, predicted) in enumerate(zip(trace.horizons, d.predicted_mps)):
                k = d.tick + steps * trace.step_ticks
                if k >= len(speeds) or not math.isfinite(predicted):
                    continue
                error = predicted - speeds[k]
                self.errors["all"].add(h, error)
                if d.braking:
                    self.errors["braking"].add(h, error)
                if (d.tick, d.vid) in reference:
                    self.errors["braking by the defaults"].add(h, error)
                if really:
                    self.errors["truly braking"].add(h, error)
            if really is False:
                self.not_braking += 1
                self.false_alarms += d.column
        self.delays_s += onset_delays(trace)

    def merge(self, other: "PredictionStats") -> None:
        for name in SUBSETS:
            self.errors[name].merge(other.errors[name])
        self.false_alarms += other.false_alarms
        self.not_braking += other.not_braking
        self.delays_s += other.delays_s
        self.has_column = self.has_column and other.has_column

    @property
    def false_alarm_share(self) -> float:
        return self.false_alarms / self.not_braking if self.not_braking else math.nan

    @property
    def median_delay_s(self) -> float:
        return float(np.median(self.delays_s)) if self.delays_s else math.nan

    @property
    def detected(self) -> int:
        return sum(math.isfinite(d) for d in self.delays_s)


# ---------------------------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class Setting:
    """One row: the scenario's own ``[planner.model]`` with ``overrides`` over it."""

    label: str
    overrides: tuple[tuple[str, float], ...] = ()

    def scenario(self, scenario):
        """``scenario`` with the overrides in its ``[planner.model]`` table."""
        if not self.overrides:
            return scenario
        model = {**scenario.planner.get("model", {}), **dict(self.overrides)}
        return dataclasses.replace(scenario, planner={**scenario.planner, "model": model})


def parse_set(text: str) -> list[Setting]:
    """``KEY=V1,V2,...`` (an argparse ``type=``): one Setting per value of a ``CpodConfig`` field."""
    key, eq, values = text.partition("=")
    key = key.strip()
    if not eq or not key or not values.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=V1,V2,..., got {text!r}")
    if key not in CpodConfig.__dataclass_fields__:
        raise argparse.ArgumentTypeError(f"{key!r} is not a [planner.model] field (CpodConfig)")
    if key in FIXED:
        raise argparse.ArgumentTypeError(f"{key} is the model step the horizons count in: it cannot vary here")
    out = []
    for v in values.split(","):
        try:
            x = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{key}: expected a number, got {v.strip()!r}") from None
        if math.isnan(x):
            raise argparse.ArgumentTypeError(f"{key}: expected a number, got {v.strip()!r}")
        out.append(Setting(f"{key}={x:g}", ((key, x),)))
    return out


def settings_of(sets: list[list[Setting]]) -> list[Setting]:
    """The defaults first, then each ``--set`` value in the order given (a repeated one once)."""
    rows = [Setting("defaults")]
    for group in sets:
        rows += [s for s in group if s not in rows]
    return rows


# ---------------------------------------------------------------------------------------------- one trial
class ShadowEgo(EgoAgent):
    """An EgoAgent that builds each decision's search inputs and never searches: its controls are discarded."""

    def decide(self, frame):
        self.search_inputs(frame)
        return None


def predict(search, steps: tuple[int, ...], u: np.ndarray):
    """Each observed vehicle's weighted mean speed after each of ``steps`` model steps under (DEACTIVE,
    CONSTANT), and whether some particle carries a braking column for it: ``[(slot, speeds, column), ...]``.
    ``u``: (max steps, K) uniform stream numbers, one per particle and step."""
    model, states = search.model, np.array(search.particles, dtype=float)
    k = len(states)
    w = np.full(k, 1.0 / k) if search.weights is None else np.asarray(search.weights, dtype=float)
    w = w / w.sum()
    slots = [i for i, v in enumerate(model.ctx.vehicles) if v.samples is None]
    cols = [EGO_COLS + VEH_COLS * i for i in slots]
    column = [bool((states[:, c + 4] < 0.0).any()) for c in cols]
    speeds = np.empty((len(steps), len(slots)))
    want = {n: j for j, n in enumerate(steps)}
    for n in range(1, max(steps) + 1):
        states = model.step(states, CONSTANT, u[n - 1, :k]).next_states  # CONSTANT: DEACTIVE or pinned
        if n in want:
            speeds[want[n]] = [float(w @ states[:, c + 1]) for c in cols]
    return [(i, tuple(speeds[:, j]), column[j]) for j, i in enumerate(slots)]


class _Observer:
    """The ego on the driver model, with a shadow planning ego per setting beside it."""

    def __init__(self, inner, shadows: dict[Setting, ShadowEgo], seed: int, world, timing: bool):
        self.vehicle_id = inner.vehicle_id
        self.inner, self.shadows, self.seed, self.world, self.timing = inner, shadows, seed, world, timing
        sc = next(iter(shadows.values())).scenario
        self.decision_every = round(sc.sim.decision_period / sc.sim.dt)
        self.truth: dict[str, list[float]] = {vid: [] for vid in world.ids}
        self.decision_ticks: list[int] = []
        self.decisions: dict[Setting, list[VehicleDecision]] = {s: [] for s in shadows}
        self.times_s: dict[Setting, list[tuple[float, float]]] = {s: [] for s in shadows}  # (inputs, search)

    def act(self, frame, v2v=None):
        control = self.inner.act(frame, v2v)
        for vid in self.world.ids:  # the world has not moved yet: its truth at this frame's tick
            self.truth[vid].append(self.world.states[vid].speed)
        decides = frame.tick % self.decision_every == 0
        if decides:
            self.decision_ticks.append(frame.tick)
            u = np.random.default_rng([self.seed, PREDICTION_STREAM, frame.tick]).random(
                (max(HORIZON_STEPS), max(s.cfg.num_scenarios for s in self.shadows.values())))
        order = list(self.shadows.items())
        if self.timing and len(self.decision_ticks) % 2 == 0:
            order.reverse()  # the settings take turns at going first, so that no one pays for a cold cache
        for setting, shadow in order:
            t0 = time.perf_counter()
            shadow.act(frame, None)  # the shadow's control is discarded: the driver model drives
            if decides:
                t1 = time.perf_counter()
                self._record(setting, shadow, frame, u)
                if self.timing:
                    s = shadow.last_search
                    t2 = time.perf_counter()
                    Despot(s.model, s.config).search_particles(s.particles, s.weights)
                    self.times_s[setting].append((t1 - t0, time.perf_counter() - t2))
        return control

    def v2v_sources(self) -> tuple[str, ...]:
        return ()

    def _record(self, setting: Setting, shadow: ShadowEgo, frame, u) -> None:
        search = shadow.last_search
        m = shadow.cfg.model
        for slot, speeds, column in predict(search, HORIZON_STEPS, u):
            vid = search.model.ctx.vehicles[slot].id
            if m.brake_hold_s > 0.0:
                braking = column
            else:  # no column: where the detector of the same floor and z would have given one
                braking = observed_braking(shadow.motion, vid, frame.t, m.brake_floor, m.brake_z, m.brake) < 0.0
            self.decisions[setting].append(VehicleDecision(frame.tick, vid, speeds, braking, column))


def trial_traces(scenario, seed: int, settings: list[Setting], context: RoadContext | None = None,
                 timing: bool = False):
    """One trial on the driver model: a Trace per distinct setting, and with ``timing`` the (inputs, search)
    times [s] per setting and decision."""
    drawn = scenario.draw(seed)
    agents = default_agents(scenario, drawn)
    context = context or RoadContext.build(scenario)
    shadows: dict[Setting, ShadowEgo] = {}
    for s in settings:
        shadows[s] = ShadowEgo(s.scenario(scenario), drawn.vehicles[scenario.ego.id], mode="cpwo", seed=seed,
                               road_context=context)
    sim = Simulation(scenario, seed, agents=agents, trial=drawn)
    observer = sim.agents[scenario.ego.id] = _Observer(agents[scenario.ego.id], shadows, seed, sim.world, timing)
    sim.run()
    traces = {}
    for s, shadow in shadows.items():
        step_ticks = int(round(shadow.cfg.model.step_s / scenario.sim.dt))
        traces[s] = Trace(scenario.sim.dt, step_ticks, HORIZON_STEPS, observer.truth, observer.decision_ticks,
                          observer.decisions[s], shadow.cfg.model.brake_hold_s > 0.0)
    return traces, observer.times_s


def distinct(scenario, settings: list[Setting]) -> dict[Setting, Setting]:
    """Each row's setting, mapped to the first row with the same planner config in ``scenario`` (computed once)."""
    out, seen = {}, {}
    for s in settings:
        cfg = PlannerConfig.from_table(s.scenario(scenario).planner)
        key = repr(cfg)
        out[s] = seen.setdefault(key, s)
    return out


def scenario_stats(scenario, seeds, settings: list[Setting], timing: bool = False):
    """Per row, the PredictionStats of every seed (the first row's braking decisions are the reference set: the
    defaults'); with ``timing``, per distinct row and decision, the (inputs, search) times [s] and whether the
    first row's model has a vehicle braking there."""
    same = distinct(scenario, settings)
    runs = sorted(set(same.values()), key=settings.index)
    stats = {s: PredictionStats() for s in runs}
    times = {s: [] for s in runs}
    context = RoadContext.build(scenario)
    for seed in seeds:
        traces, t = trial_traces(scenario, seed, runs, context, timing)
        reference = {(d.tick, d.vid) for d in traces[runs[0]].decisions if d.braking}  # runs[0]: the defaults
        braking_ticks = {k for k, _ in reference}
        for s in runs:
            stats[s].add_trace(traces[s], reference)
            times[s] += [(a, b, k in braking_ticks) for (a, b), k in zip(t[s], traces[s].decision_ticks)]
    return {s: stats[same[s]] for s in settings}, same, times


# ---------------------------------------------------------------------------------------------- the report
def _f(x: float, spec: str) -> str:
    return "-" if not math.isfinite(x) else format(x, spec)


def _delay_text(delay_s: float) -> str:
    if delay_s == math.inf:
        return "never"
    return "-" if math.isnan(delay_s) else f"{delay_s:.2f} s"


def render_stats(title: str, settings: list[Setting], stats: dict[Setting, PredictionStats],
                 same: dict[Setting, Setting] | None = None) -> str:
    """The error tables per subset, then the detector's, one row per setting."""
    same = same or {}
    width = max(len(s.label) for s in settings) + 2
    hdr = " ".join(h.rjust(6) for h in HORIZON_LABELS)
    lines = [title]
    for name in SUBSETS:
        lines.append(f"  {name}: RMS [m/s] and bias (predicted - true) [m/s] at {', '.join(HORIZON_LABELS)}")
        lines.append(f"    {'setting':<{width}}{'n at ' + HORIZON_LABELS[0]:>9}  RMS {hdr}   bias {hdr}")
        for s in settings:
            e = stats[s].errors[name]
            rms = " ".join(_f(x, ".3f").rjust(6) for x in e.rms())
            bias = " ".join(_f(x, "+.3f").rjust(6) for x in e.bias())
            lines.append(f"    {s.label:<{width}}{int(e.n[0]):>9}      {rms}        {bias}")
    lines.append(f"  detector: false alarms (braking column while not truly braking), onsets (>= {EVENT_DROP_MPS:g} "
                 f"m/s off) detected and the median delay to the first column (misses as never)")
    for s in settings:
        st = stats[s]
        note = f"  (= {same[s].label})" if same.get(s, s) != s else ""
        if not st.has_column:
            lines.append(f"    {s.label:<{width}}no braking column{note}")
            continue
        delay = st.median_delay_s
        lines.append(f"    {s.label:<{width}}false alarms {st.false_alarms:>5} of {st.not_braking:>6} "
                     f"({_f(100 * st.false_alarm_share, '5.2f')} %)   onsets detected {st.detected:>4} of "
                     f"{len(st.delays_s):>4}, median delay {_delay_text(delay)}"
                     f"{note}")
    return "\n".join(lines)


def render_timing(name: str, settings: list[Setting], times: dict[Setting, list[tuple[float, float, bool]]]) -> str:
    """Median times [ms] per distinct setting on the same decisions, and each one's median ratio to the first row's,
    over every decision and over those where the first row's model has a vehicle braking."""
    rows = [s for s in settings if times.get(s)]
    if not rows:
        return ""
    base = np.array(times[rows[0]], dtype=float)
    braking = base[:, 2] > 0
    lines = [f"{name}: time of a decision (search inputs + DESPOT from them, cpwo), the settings in turn on the same "
             f"{len(base)} decisions ({int(braking.sum())} with a vehicle braking in the {rows[0].label}' model); "
             f"medians"]
    for s in rows:
        t = np.array(times[s], dtype=float)
        whole = t[:, 0] + t[:, 1]
        ratio = whole / (base[:, 0] + base[:, 1])
        text = (f"  {s.label:<24} whole {1e3 * np.median(whole):7.2f} ms   inputs {1e3 * np.median(t[:, 0]):6.2f} ms"
                f"   search {1e3 * np.median(t[:, 1]):7.2f} ms   ratio to {rows[0].label} {np.median(ratio):.3f}")
        if braking.any():
            text += (f";  braking decisions: whole {1e3 * np.median(whole[braking]):7.2f} ms, ratio "
                     f"{np.median(ratio[braking]):.3f}")
        lines.append(text)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m cpod_common.runner.braking_prediction", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", action="append", default=None,
                   help="a scenario name or a TOML path; repeat for more (default: single_lane)")
    p.add_argument("--seeds", type=seed_range, default="0-29", help="N or N-M, inclusive: development seeds")
    p.add_argument("--set", dest="sets", action="append", type=parse_set, default=[], metavar="KEY=V1,V2,...",
                   help="a [planner.model] field and the values to compare, one row each; repeat for more fields")
    p.add_argument("--timing", action="store_true",
                   help="also time each setting's decisions (its search inputs and a DESPOT search from them)")
    args = p.parse_args(argv)
    settings = settings_of(args.sets)
    names = args.scenario or ["single_lane"]
    try:
        loaded = []
        for name in names:
            sc = load_scenario(name)
            for s in settings:
                PlannerConfig.from_table(s.scenario(sc).planner)
            loaded.append(sc)
    except (ValueError, OSError) as e:
        p.error(str(e))  # one line, exit 2
    seeds = args.seeds
    seeds_text = f"{seeds[0]}" if len(seeds) == 1 else f"{seeds[0]}-{seeds[-1]}"
    print(f"the model's speed prediction of observed vehicles 1-3 s ahead, every vehicle on the driver model, seeds "
          f"{seeds_text}")
    pooled = {s: PredictionStats() for s in settings}
    timings = []
    for sc in loaded:
        stats, same, times = scenario_stats(sc, seeds, settings, args.timing)
        print(render_stats(f"{sc.name}:", settings, stats, same), flush=True)
        for s in settings:
            pooled[s].merge(stats[s])
        if args.timing:
            timings.append(render_timing(sc.name, settings, times))
    if len(loaded) > 1:
        print(render_stats(f"pooled over {', '.join(sc.name for sc in loaded)}:", settings, pooled))
    for text in timings:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
