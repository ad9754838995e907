"""``cpod sweep``: a paired evaluation at every point of a grid of scenario overrides (where does sharing pay?).

Every grid point (:mod:`cpod_common.runner.sweep_grid`) is evaluated as ``cpod eval`` evaluates a scenario: trial ``i``
of every mode at every point runs seed ``seed + i`` (a fixed value takes its one draw of the trial's stream,
so every other draw is the same at every point). A trial is :func:`cpod_common.runner.evaluation.run_task` on the
point's scenario, in a local spawn pool (``--jobs``) or on a Dask cluster (``--scheduler``,
:mod:`cpod_common.runner.dask_trials`). Each task carries the base file's text and the point's settings, so a
worker on another host needs no shared folder.

Files, in the output folder:

- ``sweep.json``: what the sweep is (scenario and its SHA-256, axes, modes, trials, seed, planner budget),
  written first; ``--resume`` continues only a sweep with the same.
- ``journal.csv``: every finished trial's row (``point`` then the columns of trials.csv), appended as its result
  comes back, in the order they finish; what ``--resume`` reads, so finished trials are not run again.
- ``trials.csv``: the same rows in order (point, mode as given, trial), with the point's settings as columns.
- ``points.csv``: per point and mode, the means and 95 % intervals of BOC, MOC, hazard clearance and hazard BOC,
  bytes, the ACTIVE share, time to goal, mean speed and distance (BCa bootstrap), the collision share (Wilson),
  and the situation audit: trials where the IOV had its event, the median and least information lead (``inf``:
  the ego's own sensors never saw the obstacle).
- ``pairs.csv``: per point and pair (cpw − cpwo: does sharing help here? cpod − cpw: does on-demand keep up?
  cpod − cpwo), the paired differences over the trials, with their 95 % intervals, of the metrics ``cpod eval``
  pairs (:data:`~cpod_common.runner.trial_statistics.PAIRED_METRICS`: BOC, MOC, the hazard's, progress, an ego
  collision, bytes).

Floats are written with ``repr`` and nothing depends on the order results arrive in, so the same arguments give
byte-identical CSVs whatever ran them. ``cpod report DIR`` draws the heat maps (:mod:`cpod_common.runner.sweep_report`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..world import scenarios
from .evaluation import (CSV_COLUMNS, EvalError, Progress, TrialTask, check_counts, check_occlusion, fmt_cell,
                         planner_budget, run_task, run_tasks, summarize, typed_row)
from .trial_statistics import PAIRED_METRICS, bootstrap_mean, paired_values
from .service_agents import PLANNER_MODES
from .sweep_grid import Grid, SweepError, build_grid, point_scenario

SWEEP_MODES = ("cpod", "cpwo", "cpw")  # the three the heat maps compare
PAIRS = (("cpw", "cpwo"), ("cpod", "cpw"), ("cpod", "cpwo"))  # (a, b): a − b, where both are swept
PAIR_METRICS = PAIRED_METRICS  # those of cpod eval's summary.json
JOURNAL_COLUMNS = ("point",) + CSV_COLUMNS
SWEEP_FILES = ("sweep.json", "journal.csv", "trials.csv", "points.csv", "pairs.csv")
SWEEP_KIND = "cpod sweep"


@dataclass(frozen=True)
class SweepConfig:
    scenario: str  # a name or a TOML path, as given
    varies: tuple[str, ...]  # the --vary texts
    modes: tuple[str, ...] = SWEEP_MODES
    trials: int = 10
    seed: int = 0
    jobs: int = 1
    scheduler: str | None = None  # a Dask scheduler's address; None: the local pool of ``jobs``
    out: Path = Path("runs/sweep")
    occlusion: str | None = None
    resume: bool = False
    force: bool = False


@dataclass(frozen=True)
class SweepTrial:
    """One trial of one grid point, all a worker needs: the base file's text, the point's settings, the task."""

    point: int
    scenario_text: str
    scenario_file: str
    settings: tuple[tuple[str, float | int], ...]
    task: TrialTask


@dataclass
class SweepRun:
    """What a finished sweep did: its points, the trials it ran now and those a resume found done, the wall time
    and each trial's own time on its worker [s]."""

    points: int
    trials_total: int
    trials_run: int
    wall_s: float
    trial_s: list[float] = field(default_factory=list)


# ------------------------------------------------------------------------------------------ on a worker
_POINTS: dict[tuple, "scenarios.Scenario"] = {}  # a worker builds each grid point's scenario once


def run_sweep_trial(st: SweepTrial) -> tuple[int, dict, float]:
    """(point, the trial's CSV row, its time on this worker [s]). Runs in a worker process or on a Dask worker."""
    t0 = time.perf_counter()
    key = (hashlib.sha256(st.scenario_text.encode()).hexdigest(), st.scenario_file, st.settings)
    if key not in _POINTS:
        _POINTS[key] = point_scenario(tomllib.loads(st.scenario_text), st.settings, st.scenario_file)
    row, _ = run_task(st.task, _POINTS[key])
    return st.point, row, time.perf_counter() - t0


# ------------------------------------------------------------------------------------------ the plan
@dataclass(frozen=True)
class Plan:
    """A checked sweep: its grid, its identity (sweep.json) and every trial, point-major."""

    cfg: SweepConfig
    grid: Grid
    identity: dict
    trials: tuple[SweepTrial, ...]

    @property
    def columns(self) -> tuple[str, ...]:
        return ("point",) + self.grid.keys

    def has_trial(self, point: int, mode: str, trial: int, seed: int) -> bool:
        """Whether (point, mode, trial, seed) is one of this sweep's trials (a journal line to keep)."""
        cfg = self.cfg
        return (0 <= point < self.identity["points"] and mode in cfg.modes and 0 <= trial < cfg.trials
                and seed == cfg.seed + trial)


def plan(cfg: SweepConfig) -> Plan:
    """Check every argument and grid point; raises EvalError, SweepError or ScenarioError (one line)."""
    check_counts(cfg.modes, cfg.trials, cfg.jobs, cfg.seed)
    if cfg.occlusion is not None:
        check_occlusion(cfg.occlusion)
    path = scenarios.resolve(cfg.scenario).resolve()
    text = path.read_text(encoding="utf-8")
    raw = scenarios.read_toml(path)
    base = scenarios.from_data(raw, path)
    grid = build_grid(str(path), raw, list(cfg.varies))
    points = grid.points()
    budget = planner_budget(base) if any(m in PLANNER_MODES for m in cfg.modes) else None
    identity = {"kind": SWEEP_KIND, "scenario": cfg.scenario, "scenario_name": base.name, "scenario_file": str(path),
                "scenario_sha256": hashlib.sha256(text.encode()).hexdigest(),
                "axes": [{"keys": list(a.keys), "values": list(a.values), "vary": a.text} for a in grid.axes],
                "points": len(points), "modes": list(cfg.modes), "trials": cfg.trials, "seed": cfg.seed,
                "seeds": [cfg.seed, cfg.seed + cfg.trials - 1], "occlusion": cfg.occlusion, "planner": budget}
    identity = json.loads(json.dumps(identity))  # as sweep.json will read back (tuples as lists)
    trials = tuple(SweepTrial(p.index, text, str(path), p.settings,
                              TrialTask(str(path), mode, i, cfg.seed + i, False, False, str(cfg.out), cfg.occlusion))
                   for p in points for i in range(cfg.trials) for mode in cfg.modes)
    return Plan(cfg, grid, identity, trials)


SAME_SWEEP = ("kind", "scenario_name", "scenario_sha256", "axes", "modes", "trials", "seed", "occlusion", "planner")


def check_out(p: Plan) -> bool:
    """Whether the output folder holds this sweep to resume; else it takes a new one: empty (or, with --force,
    holding a sweep's files). Raises EvalError naming the flag."""
    return check_folder(Path(p.cfg.out), p.identity, "sweep.json", SAME_SWEEP, p.cfg.resume, p.cfg.force, "sweep")


def check_folder(out: Path, identity: dict, identity_file: str, same: tuple[str, ...], resume: bool, force: bool,
                 what: str) -> bool:
    """Whether ``out`` holds the run of ``identity`` (its ``identity_file`` agrees on every key of ``same``) to
    resume; else it takes a new one: empty, or with ``force`` anything. Raises EvalError naming the flag;
    ``what`` names the kind of run ("sweep", "frontier") in the messages."""
    from ..out_folder import OutFolderError, is_empty, writable_folder

    try:
        writable_folder(out)
    except OutFolderError as e:
        raise EvalError(str(e)) from None
    found = out / identity_file
    if resume and found.is_file():
        try:
            before = json.loads(found.read_text())
        except (OSError, ValueError) as e:
            raise EvalError(f"--resume: {found}: not a {what}'s {identity_file} ({e})") from None
        for k in same:
            if not isinstance(before, dict) or before.get(k) != identity[k]:
                was, now = json.dumps(before.get(k) if isinstance(before, dict) else None), json.dumps(identity[k])
                differs = f"its {k} is {was}, here {now}" if len(was) + len(now) < 120 else f"its {k} differs"
                raise EvalError(f"--resume: {out} holds another {what} ({differs}): give the same arguments, or "
                                f"another --out")
        return True
    if not is_empty(out) and not force:
        how = "give --resume to finish it, or --force" if found.is_file() else "give an empty or new folder, or --force"
        raise EvalError(f"--out {out}: not empty: {how} to replace the {what} files there")
    return False


def prepare_out(p: Plan) -> None:
    """Make the output folder ready (:func:`check_out`): a new sweep starts with its sweep.json alone."""
    from .sweep_report import FIGURES

    if not check_out(p):
        new_folder(Path(p.cfg.out), p.identity, "sweep.json", SWEEP_FILES + FIGURES)


def new_folder(out: Path, identity: dict, identity_file: str, files: tuple[str, ...]) -> None:
    """A new run in ``out``: its ``files`` (data and figures) of an earlier run removed, ``identity`` written."""
    for name in files:
        (out / name).unlink(missing_ok=True)
    (out / identity_file).write_text(json.dumps(identity, indent=2) + "\n")


# ------------------------------------------------------------------------------------------ the journal
def _csv_line(cells) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(cells)
    return buf.getvalue()


class Journal:
    """journal.csv: one line per finished trial, appended and flushed as each result comes back."""

    def __init__(self, path: Path):
        self.path = path

    def read(self, p) -> dict[tuple[int, str, int], dict]:
        """The trials already done, by (point, mode, trial); a line cut short by a stop is dropped (and cut off the
        file). EvalError for a line that is not one of the trials of ``p`` (a plan with ``has_trial``)."""
        if not self.path.is_file():
            return {}
        text = self.path.read_text()
        if text and not text.endswith("\n"):  # the process stopped mid-line: that trial runs again
            text = text[:text.rfind("\n") + 1]
            self.path.write_text(text)
        lines = list(csv.reader(io.StringIO(text)))
        if not lines:
            return {}
        if tuple(lines[0]) != JOURNAL_COLUMNS:
            raise EvalError(f"--resume: {self.path}: not a journal of trials (its header is not "
                            f"{','.join(JOURNAL_COLUMNS)})")
        done = {}
        for n, cells in enumerate(lines[1:], start=2):
            try:
                r = dict(zip(JOURNAL_COLUMNS, cells, strict=True))
                point, row = int(r["point"]), typed_row(r)
            except (KeyError, ValueError) as e:
                raise EvalError(f"--resume: {self.path}: line {n} is not a trial's row ({e})") from None
            if not p.has_trial(point, row["mode"], row["trial"], row["seed"]):
                raise EvalError(f"--resume: {self.path}: line {n} is no trial of this run")
            done.setdefault((point, row["mode"], row["trial"]), row)
        return done

    def open(self):
        new = not self.path.is_file() or self.path.stat().st_size == 0
        f = open(self.path, "a", newline="")
        if new:
            f.write(_csv_line(JOURNAL_COLUMNS))
            f.flush()
        return f

    @staticmethod
    def append(f, point: int, row: dict) -> None:
        f.write(_csv_line([point] + [fmt_cell(row[c]) for c in CSV_COLUMNS]))
        f.flush()


# ------------------------------------------------------------------------------------------ the sweep
def run_sweep(cfg: SweepConfig, progress: bool = False, progress_every_s: float = 5.0,
              announce=lambda line: None) -> SweepRun:
    """Run the sweep (or what a stopped one left) and write its CSVs; ``announce`` gets one line on what it
    resumes. Raises EvalError, SweepError or ScenarioError (one line); KeyboardInterrupt leaves the journal."""
    p = plan(cfg)
    prepare_out(p)
    journal = Journal(Path(cfg.out) / "journal.csv")
    done = journal.read(p) if cfg.resume else {}
    todo = [t for t in p.trials if (t.point, t.task.mode, t.task.trial) not in done]
    if cfg.resume:
        complete = sum(all((pt, m, i) in done for m in cfg.modes for i in range(cfg.trials))
                       for pt in range(p.identity["points"]))
        announce(f"resume: {len(done)} of {len(p.trials)} trials done ({complete} of {p.identity['points']} points "
                 f"complete); running the {len(todo)} left")
    run = SweepRun(p.identity["points"], len(p.trials), len(todo), 0.0)
    run.wall_s, run.trial_s = run_trials(todo, journal, cfg.jobs, cfg.scheduler, progress, progress_every_s, "sweep")
    write_results(p, journal.read(p))
    return run


def run_trials(todo: list[SweepTrial], journal: Journal, jobs: int, scheduler: str | None, progress: bool,
               progress_every_s: float, label: str) -> tuple[float, list[float]]:
    """Run ``todo`` (:func:`run_sweep_trial` each) in ``jobs`` local processes or on the Dask cluster of
    ``scheduler``, appending every result to ``journal`` as it comes; (the wall time, each trial's time on its
    worker) [s]. KeyboardInterrupt leaves the journal as it is."""
    t0 = time.perf_counter()
    trial_s: list[float] = []
    client = None
    if todo and scheduler:
        from .dask_trials import connect

        client = connect(scheduler)
    bar = Progress(len(todo), progress, every_s=progress_every_s, label=label)
    with journal.open() as f:
        def on_result(i, result):
            point, row, seconds = result
            Journal.append(f, point, row)
            trial_s.append(seconds)

        bar.start()
        try:
            if client is not None:
                from .dask_trials import run_on_cluster

                run_on_cluster(client, todo, run_sweep_trial, on_result, bar.update)
            elif todo:
                run_tasks(todo, jobs, bar.update, bar.tick, fn=run_sweep_trial, on_result=on_result)
        finally:
            bar.close()
    return time.perf_counter() - t0, trial_s


def write_results(p: Plan, done: dict[tuple[int, str, int], dict]) -> None:
    """trials.csv, points.csv and pairs.csv from every trial's row, in the grid's order."""
    out, cfg = Path(p.cfg.out), p.cfg
    missing = [t for t in p.trials if (t.point, t.task.mode, t.task.trial) not in done]
    if missing:
        raise EvalError(f"{len(missing)} trials have no result (the first: point {missing[0].point}, "
                        f"{missing[0].task.mode} trial {missing[0].task.trial})")
    points = p.grid.points()
    trial_cols = p.columns + CSV_COLUMNS
    trial_lines, point_lines, pair_lines = [_csv_line(trial_cols)], [_csv_line(p.columns + POINT_COLUMNS)], \
        [_csv_line(p.columns + PAIR_COLUMNS)]
    for pt in points:
        lead = [fmt_cell(pt.index)] + [fmt_cell(v) for _, v in pt.settings]
        rows = [done[(pt.index, m, i)] for m in cfg.modes for i in range(cfg.trials)]
        trial_lines += [_csv_line(lead + [fmt_cell(r[c]) for c in CSV_COLUMNS]) for r in rows]
        summary = summarize(rows, cfg.modes)
        for m in cfg.modes:
            point_lines.append(_csv_line(lead + [fmt_cell(x) for x in point_cells(m, summary["modes"][m])]))
        for a, b in PAIRS:
            if a in cfg.modes and b in cfg.modes:
                pair_lines.append(_csv_line(lead + [fmt_cell(x) for x in pair_cells(a, b, rows)]))
    (out / "trials.csv").write_text("".join(trial_lines))
    (out / "points.csv").write_text("".join(point_lines))
    (out / "pairs.csv").write_text("".join(pair_lines))


def _interval(stat: dict) -> list:
    lo, hi = stat["ci"]
    return [_num(stat["mean"]), _num(lo), _num(hi)]


def _num(x) -> float:
    return math.nan if x is None else float(x)


POINT_COLUMNS = ("mode", "trials", "boc_m", "boc_m_lo", "boc_m_hi", "boc_defined", "moc_m", "moc_m_lo", "moc_m_hi",
                 "hazard_clearance_m", "hazard_clearance_m_lo", "hazard_clearance_m_hi",
                 "hazard_boc_m", "hazard_boc_m_lo", "hazard_boc_m_hi", "hazard_boc_defined",
                 "collision_trials", "collision_share", "collision_share_lo", "collision_share_hi", "ego_collision_trials",
                 "v2v_bytes", "v2v_bytes_lo", "v2v_bytes_hi", "active_share", "active_share_lo", "active_share_hi",
                 "time_to_goal_s", "time_to_goal_s_lo", "time_to_goal_s_hi", "reached_goal",
                 "mean_speed_mps", "mean_speed_mps_lo", "mean_speed_mps_hi", "distance_m", "distance_m_lo", "distance_m_hi",
                 "iov_event_trials", "info_lead_s_median", "info_lead_s_min")


def point_cells(mode: str, e: dict) -> list:
    """One points.csv row's cells after the point's own (POINT_COLUMNS), from a mode's entry of summarize."""
    share = e["collision_share"]
    s = e["situation"]

    def seconds(x):
        return math.nan if x is None else math.inf if x == "never" else float(x)

    return [mode, e["trials"], *_interval(e["boc_m"]), e["boc_defined"], *_interval(e["moc_m"]),
            *_interval(e["hazard_clearance_m"]), *_interval(e["hazard_boc_m"]), e["hazard_boc_defined"],
            e["collision_trials"], _num(share["share"]), _num(share["ci"][0]), _num(share["ci"][1]),
            e["ego_collision_trials"],
            *_interval(e["v2v_bytes"]), *_interval(e["active_share"]), *_interval(e["time_to_goal_s"]),
            e["reached_goal"], *_interval(e["mean_speed_mps"]), *_interval(e["distance_m"]),
            s["iov_event"], seconds(s["info_lead_s_median"]), seconds(s["info_lead_s_min"])]


PAIR_COLUMNS = ("pair",) + tuple(f"{k}{end}" for k in PAIR_METRICS for end in ("_diff", "_diff_lo", "_diff_hi", "_n"))


def pair_cells(a: str, b: str, rows: list[dict]) -> list:
    """One pairs.csv row's cells after the point's own: ``a − b`` paired by trial, over the trials where both
    are defined (BOC is undefined where the ego never braked into the IOV's event)."""
    first, second = ([r for r in rows if r["mode"] == m] for m in (a, b))
    cells = [f"{a}-{b}"]
    for k in PAIR_METRICS:
        stat = bootstrap_mean(x - y for x, y in paired_values(first, second, k))
        cells += [*_interval(stat), stat["n"]]
    return cells
