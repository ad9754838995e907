"""``cpod frontier``: safety against V2V bytes of every sharing policy on one scenario, on the same trials.

A policy is an ego mode at one setting (:class:`Policy`): ``cpod`` at each price of sharing (``[planner.model]
r_comm``, ``--prices``), ``rule`` at each NORMAL belief threshold (``[planner] rule_normal_below``,
``--rule-thresholds``), ``periodic`` at each period (``[planner] periodic_every``, ``--periods``), and ``cpwo``
and ``cpw``, which have none. Trial ``i`` of every policy runs seed ``seed + i``, so the policies are compared
on the same drawn situations. The machinery is the sweep's (:mod:`cpod_common.runner.sweep`): each policy is a
point whose settings override the scenario file, its trials run by :func:`~cpod_common.runner.sweep.run_sweep_trial`
in a local spawn pool (``--jobs``) or on a Dask cluster (``--scheduler``), journaled as they come
(``--resume`` runs only the missing ones).

Files, in the output folder:

- ``frontier.json``: what the frontier is (scenario and its SHA-256, policies, trials, seed, planner budget),
  written first (``--resume`` continues only the same); once done, also ``results``: per policy the statistics
  of frontier.csv.
- ``journal.csv``: every finished trial's row (``point`` then the columns of trials.csv), as the sweep's.
- ``trials.csv``: every trial's row in order (policy, trial), after its policy and setting.
- ``frontier.csv``: per policy: bytes per trial, the ACTIVE share, hazard clearance, time to goal and mean speed
  (mean and 95 % BCa bootstrap interval over the trials where defined), and the trials with an ego collision
  (Wilson interval).

Floats are written with ``repr`` and nothing depends on the order results arrive in, so the same arguments give
byte-identical files. ``cpod report DIR`` draws ``frontier.png`` (:mod:`cpod_common.runner.frontier_report`).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..world import scenarios
from .evaluation import (CSV_COLUMNS, EvalError, TrialTask, check_occlusion, fmt_cell, planner_budget)
from .sweep import Journal, SweepTrial, _csv_line, check_folder, new_folder, run_trials
from .sweep_grid import SweepError, point_scenario
from .trial_statistics import CONFIDENCE, BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, bootstrap_mean, trial_value, wilson

FRONTIER_KIND = "cpod frontier"
DEFAULT_PRICES = (0.0, -0.1, -0.25, -0.5, -1.0, -2.0)  # r_comm per ACTIVE step; -0.5 is the model's default
DEFAULT_THRESHOLDS = (0.2, 0.35, 0.5, 0.65, 0.8, 0.95)  # the rule's NORMAL belief threshold; 0.5 its default
DEFAULT_PERIODS = (1, 2, 4, 8, 16)  # decisions; 1 is cpw's schedule
# a policy family: (its ego mode, the scenario key of its setting, the flag that lists the settings)
FAMILIES = (("cpod", "planner.model.r_comm", "--prices"), ("rule", "planner.rule_normal_below", "--rule-thresholds"),
            ("periodic", "planner.periodic_every", "--periods"))
FIXED = ("cpwo", "cpw")  # modes without a setting: one point each
FRONTIER_FILES = ("frontier.json", "journal.csv", "trials.csv", "frontier.csv")
SAME_FRONTIER = ("kind", "scenario_name", "scenario_sha256", "policies", "trials", "seed", "occlusion", "planner")
# per policy: the metrics with a mean and interval (bootstrap), in frontier.csv's order
FRONTIER_METRICS = ("v2v_bytes", "active_share", "hazard_clearance_m", "time_to_goal_s", "mean_speed_mps")
FRONTIER_COLUMNS = (("point", "policy", "key", "setting", "trials", "ego_collision_trials", "ego_collision_share",
                     "ego_collision_share_lo", "ego_collision_share_hi")
                    + tuple(f"{k}{end}" for k in FRONTIER_METRICS for end in ("", "_lo", "_hi", "_n"))
                    + ("reached_goal",))


class FrontierError(ValueError):
    """A frontier that cannot run as asked; the message is one line naming the flag at fault."""


@dataclass(frozen=True)
class FrontierConfig:
    scenario: str  # a name or a TOML path, as given
    prices: tuple[float, ...] = DEFAULT_PRICES
    rule_thresholds: tuple[float, ...] = DEFAULT_THRESHOLDS
    periods: tuple[int, ...] = DEFAULT_PERIODS
    trials: int = 10
    seed: int = 0
    jobs: int = 1
    scheduler: str | None = None  # a Dask scheduler's address; None: the local pool of ``jobs``
    out: Path = Path("runs/frontier")
    occlusion: str | None = None
    resume: bool = False
    force: bool = False


@dataclass(frozen=True)
class Policy:
    """One point of the frontier: an ego mode, and the scenario key and value of its setting (none for cpwo, cpw)."""

    index: int
    mode: str
    key: str | None = None
    value: float | int | None = None

    @property
    def settings(self) -> tuple[tuple[str, float | int], ...]:
        return () if self.key is None else ((self.key, self.value),)

    @property
    def label(self) -> str:
        """The setting as a figure labels it: ``-0.5`` (a price), ``0.35`` (a threshold), ``n=4``; empty: none."""
        if self.key is None:
            return ""
        return f"n={self.value}" if self.mode == "periodic" else f"{self.value:g}"

    @property
    def name(self) -> str:
        return self.mode if self.key is None else f"{self.mode} {self.label}"


@dataclass
class FrontierRun:
    """What a finished frontier did: its policies, the trials it ran now (a resume skips those done), the wall
    time and each trial's own time on its worker [s]."""

    policies: int
    trials_total: int
    trials_run: int
    wall_s: float
    trial_s: list[float] = field(default_factory=list)


# ------------------------------------------------------------------------------------------ the flags
def parse_values(text: str, flag: str) -> tuple[float, ...]:
    """A comma-separated list of numbers; FrontierError naming ``flag``."""
    values = []
    for part in (p.strip() for p in str(text).split(",")):
        try:
            x = float(part)
        except ValueError:
            x = math.nan
        if not math.isfinite(x):
            raise FrontierError(f"{flag}: {part!r} is not a number (give comma-separated values, e.g. {flag}=0,-0.5)")
        values.append(x)
    return tuple(values)


def check_settings(cfg: FrontierConfig) -> tuple[tuple[float, ...], tuple[float, ...], tuple[int, ...]]:
    """(prices, thresholds, periods) checked: at least one of each, none twice, each within its range."""
    for values, flag in ((cfg.prices, "--prices"), (cfg.rule_thresholds, "--rule-thresholds"), (cfg.periods, "--periods")):
        if not values:
            raise FrontierError(f"{flag}: give at least one value")
        seen = set()
        for v in values:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise FrontierError(f"{flag}: {v!r} is not a number")
            if v in seen:
                raise FrontierError(f"{flag}: {v:g} is given twice")
            seen.add(v)
    for v in cfg.prices:
        if v > 0:
            raise FrontierError(f"--prices: {v:g} is no price (r_comm > 0 pays the ego to share): give r_comm values "
                                f"of 0 or less, e.g. --prices=0,-0.5,-2")
    for v in cfg.rule_thresholds:
        if not 0.0 <= v <= 1.0:
            raise FrontierError(f"--rule-thresholds: {v:g} is not a NORMAL belief within [0, 1]")
    for v in cfg.periods:
        if not float(v).is_integer() or v < 1:
            raise FrontierError(f"--periods: {v:g} is not a whole number of decisions, at least 1")
    return (tuple(float(v) for v in cfg.prices), tuple(float(v) for v in cfg.rule_thresholds),
            tuple(int(v) for v in cfg.periods))


def policies_of(prices, thresholds, periods) -> tuple[Policy, ...]:
    """Every policy, in the frontier's order: cpod by price, rule by threshold, periodic by period, cpwo, cpw."""
    out = []
    for (mode, key, _), values in zip(FAMILIES, (prices, thresholds, periods)):
        out += [Policy(len(out) + i, mode, key, v) for i, v in enumerate(values)]
    return tuple(out) + tuple(Policy(len(out) + i, m) for i, m in enumerate(FIXED))


# ------------------------------------------------------------------------------------------ the plan
@dataclass(frozen=True)
class Plan:
    """A checked frontier: its policies, its identity (frontier.json) and every trial, policy-major."""

    cfg: FrontierConfig
    policies: tuple[Policy, ...]
    identity: dict
    trials: tuple[SweepTrial, ...]

    def has_trial(self, point: int, mode: str, trial: int, seed: int) -> bool:
        """Whether (policy, mode, trial, seed) is one of this frontier's trials (a journal line to keep)."""
        return (0 <= point < len(self.policies) and self.policies[point].mode == mode
                and 0 <= trial < self.cfg.trials and seed == self.cfg.seed + trial)


def plan(cfg: FrontierConfig) -> Plan:
    """Check every argument and every policy's scenario; raises FrontierError, EvalError or ScenarioError (one
    line, naming the flag)."""
    from .evaluation import check_counts

    check_counts(("cpod",), cfg.trials, cfg.jobs, cfg.seed)
    prices, thresholds, periods = check_settings(cfg)
    if cfg.occlusion is not None:
        check_occlusion(cfg.occlusion)
    path = scenarios.resolve(cfg.scenario).resolve()
    text = path.read_text(encoding="utf-8")
    raw = scenarios.read_toml(path)
    base = scenarios.from_data(raw, path)
    from ..world.link_model import services_only

    why = services_only(base.link)
    if why:
        raise FrontierError(f"--scenario: {base.name}: {why}; a frontier runs its trials in-process, where the link "
                            f"is the paper's perfect one")
    policies = policies_of(prices, thresholds, periods)
    flags = {mode: flag for mode, _, flag in FAMILIES}
    for p in policies:  # each policy's scenario loads, as a file would
        try:
            point_scenario(raw, p.settings, str(path))
        except (scenarios.ScenarioError, SweepError) as e:
            raise FrontierError(f"{flags.get(p.mode, '--scenario')}: {p.name}: {' '.join(str(e).split())}") from None
    identity = {"kind": FRONTIER_KIND, "scenario": cfg.scenario, "scenario_name": base.name,
                "scenario_file": str(path), "scenario_sha256": hashlib.sha256(text.encode()).hexdigest(),
                "policies": [{"point": p.index, "policy": p.mode, "key": p.key, "setting": p.value} for p in policies],
                "prices": list(prices), "rule_thresholds": list(thresholds), "periods": list(periods),
                "trials": cfg.trials, "seed": cfg.seed, "seeds": [cfg.seed, cfg.seed + cfg.trials - 1],
                "occlusion": cfg.occlusion, "planner": planner_budget(base)}
    identity = json.loads(json.dumps(identity))  # as frontier.json will read back
    trials = tuple(SweepTrial(p.index, text, str(path), p.settings,
                              TrialTask(str(path), p.mode, i, cfg.seed + i, False, False, str(cfg.out), cfg.occlusion))
                   for p in policies for i in range(cfg.trials))
    return Plan(cfg, policies, identity, trials)


def check_out(p: Plan) -> bool:
    """Whether the output folder holds this frontier to resume; else it takes a new one (EvalError naming the flag)."""
    return check_folder(Path(p.cfg.out), p.identity, "frontier.json", SAME_FRONTIER, p.cfg.resume, p.cfg.force,
                        "frontier")


# ------------------------------------------------------------------------------------------ the run
def run_frontier(cfg: FrontierConfig, progress: bool = False, progress_every_s: float = 5.0,
                 announce=lambda line: None) -> FrontierRun:
    """Run the frontier (or what a stopped one left) and write its files; ``announce`` gets one line on what it
    resumes. Raises FrontierError, EvalError or ScenarioError (one line); KeyboardInterrupt leaves the journal."""
    from .frontier_report import FIGURE

    p = plan(cfg)
    out = Path(cfg.out)
    if not check_out(p):
        new_folder(out, p.identity, "frontier.json", FRONTIER_FILES + (FIGURE,))
    journal = Journal(out / "journal.csv")
    done = journal.read(p) if cfg.resume else {}
    todo = [t for t in p.trials if (t.point, t.task.mode, t.task.trial) not in done]
    if cfg.resume:
        complete = sum(all((q.index, q.mode, i) in done for i in range(cfg.trials)) for q in p.policies)
        announce(f"resume: {len(done)} of {len(p.trials)} trials done ({complete} of {len(p.policies)} policies "
                 f"complete); running the {len(todo)} left")
    run = FrontierRun(len(p.policies), len(p.trials), len(todo), 0.0)
    run.wall_s, run.trial_s = run_trials(todo, journal, cfg.jobs, cfg.scheduler, progress, progress_every_s,
                                         "frontier")
    write_results(p, journal.read(p))
    return run


def policy_stats(rows: list[dict]) -> dict:
    """One policy's statistics over its trials: each of FRONTIER_METRICS (mean, interval, n), the trials with
    an ego collision (Wilson) and those that reached the goal."""
    stats = {k: bootstrap_mean(trial_value(r, k) for r in rows) for k in FRONTIER_METRICS}
    collided = int(sum(trial_value(r, "ego_collision") for r in rows))
    return {"trials": len(rows), "ego_collision": wilson(collided, len(rows)), **stats,
            "reached_goal": sum(math.isfinite(r["time_to_goal_s"]) for r in rows)}


def _num(x) -> float:
    return math.nan if x is None else float(x)


def frontier_cells(policy: Policy, s: dict) -> list:
    """One frontier.csv row (FRONTIER_COLUMNS) from a policy's :func:`policy_stats`."""
    c = s["ego_collision"]
    cells = [policy.index, policy.mode, policy.key or "", policy.value, s["trials"], c["k"], _num(c["share"]),
             _num(c["ci"][0]), _num(c["ci"][1])]
    for k in FRONTIER_METRICS:
        cells += [_num(s[k]["mean"]), _num(s[k]["ci"][0]), _num(s[k]["ci"][1]), s[k]["n"]]
    return cells + [s["reached_goal"]]


def write_results(p: Plan, done: dict[tuple[int, str, int], dict]) -> None:
    """trials.csv, frontier.csv and frontier.json's results from every trial's row, in the policies' order."""
    out, cfg = Path(p.cfg.out), p.cfg
    missing = [t for t in p.trials if (t.point, t.task.mode, t.task.trial) not in done]
    if missing:
        raise EvalError(f"{len(missing)} trials have no result (the first: {p.policies[missing[0].point].name}, "
                        f"trial {missing[0].task.trial})")
    trial_lines = [_csv_line(("point", "policy", "setting") + CSV_COLUMNS)]
    lines = [_csv_line(FRONTIER_COLUMNS)]
    results = []
    for q in p.policies:
        rows = [done[(q.index, q.mode, i)] for i in range(cfg.trials)]
        trial_lines += [_csv_line([q.index, q.mode, fmt_cell(q.value)] + [fmt_cell(r[c]) for c in CSV_COLUMNS])
                        for r in rows]
        s = policy_stats(rows)
        lines.append(_csv_line([fmt_cell(x) for x in frontier_cells(q, s)]))
        results.append({"point": q.index, "policy": q.mode, "key": q.key, "setting": q.value, "label": q.label, **s})
    (out / "trials.csv").write_text("".join(trial_lines))
    (out / "frontier.csv").write_text("".join(lines))
    from .launcher import finite_or_null

    # the identity as written first (a planner setting may be inf, as in sweep.json), so a resume still matches it
    summary = {**p.identity, "confidence": CONFIDENCE,
               "interval": f"BCa bootstrap of the mean ({BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}) over "
                           f"the trials where the metric is defined; ego collisions (trials where the ego touched "
                           f"another road user): Wilson",
               "results": finite_or_null(results)}
    (out / "frontier.json").write_text(json.dumps(summary, indent=2) + "\n")
