"""``cpod eval``: many trials of one scenario per ego mode, paired by seed, and their statistics (paper §V-B).

Trial ``i`` of every mode runs the situation ``scenario.draw(seed + i)`` with every agent seeded ``seed + i``,
so the modes are compared on the same drawn situations (a paired comparison). A trial runs either in-process
(the lockstep :class:`~cpod_common.runner.simulation.Simulation`) or, with ``distributed=True``, through the real
Zenoh services in lockstep (the launcher of ``cpod run``, one run folder, run id and set of ports per trial).
Trials run in a ``ProcessPoolExecutor`` with the ``spawn`` start method, so no process forks after a Zenoh
session opened anywhere.

Outputs, in the output folder:

- ``trials.csv``: one row per (mode, trial), columns :data:`CSV_COLUMNS`, rows in the order of the modes as
  given, then by trial. Floats are written with ``repr`` (the shortest text that reads back to the same
  float, so the file is deterministic and exact); an undefined metric (NaN: no BOC, no time to goal) is an
  empty field; ``collided_with`` lists whom the ego touched (ids joined by ``;``), and
  ``iov_reacts_before_ego_sight`` is 1, 0 or empty (the IOV never saw the hazard). No wall time is written,
  so the same arguments give a byte-identical file.
- ``summary.json``: per mode, the mean and 95 % interval (:mod:`cpod_common.runner.trial_statistics`) of every
  metric over the trials where it is defined (BOC, MOC, hazard clearance and hazard BOC, time to goal, distance,
  mean speed, ...), collision counts and bytes; per other mode, the paired difference ``mode − reference`` (the
  reference is ``cpod`` when evaluated, else the first mode) of the paired metrics, over the trials where both
  are defined, with its 95 % interval; ``pairs``: the same for each pair of
  :data:`~cpod_common.runner.trial_statistics.PAIRS` evaluated, with the first's mean as a share of the second's;
  the arguments and the planner budget.
- ``traces/<mode>-<trial>.json`` (in-process runs): per tick ``t``, the ego–IOV clearance, the footprint gap to
  every obstacle (``clearance_<id>_m``), the ego's and the IOV's speeds and the ego's acceleration command, and
  per decision ``a_acc``, ``a_cpod``, the IOV id and the intention beliefs; floats rounded to 6 decimals. ``cpod report`` draws Fig. 5 from it. A distributed run
  writes none (the world service keeps no per-tick trace); ``cpod report`` then re-runs that one trial
  in-process, which makes the same decisions (the parity the service tests check).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import multiprocessing
import os
import secrets
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from ..planning.planner_config import load_scenario

from ..world import scenarios
from .interrupts import StopRequests
from .launcher import finite_or_null
from .service_agents import EGO_MODES, PLANNER_MODES
from .trial_statistics import (BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, CONFIDENCE, PAIRED_METRICS, PAIRS,  # noqa: F401
                               bootstrap_mean, compare_modes, mean_ci, trial_value, wilson)

CSV_COLUMNS = ("scenario", "mode", "trial", "seed", "boc_m", "moc_m", "hazard_clearance_m", "hazard_boc_m",
               "collisions", "collided_with", "time_to_goal_s", "distance_m", "mean_speed_mps", "active_share",
               "v2v_bytes", "end_reason", "obstacle", "hazard", "ego_first_sight_s", "iov_first_sight_s",
               "iov_brake_onset_s", "iov_event_s", "info_lead_s", "iov_reacts_before_ego_sight")
# the situation audit's columns (cpod_common.runner.situation): who could see the obstacle when, and the IOV's event
AUDIT_COLUMNS = ("ego_first_sight_s", "iov_first_sight_s", "iov_brake_onset_s", "iov_event_s", "info_lead_s")
TEXT_COLUMNS = ("scenario", "mode", "end_reason", "obstacle", "hazard", "collided_with")  # collided_with: ids;ids
FLAG_COLUMNS = ("iov_reacts_before_ego_sight",)  # 1, 0, or empty (None: the IOV never saw the hazard)
METRICS = ("boc_m", "moc_m", "hazard_clearance_m", "hazard_boc_m", "collisions", "time_to_goal_s", "distance_m",
           "mean_speed_mps", "active_share", "v2v_bytes")
DEFAULT_MODES = ("cpod", "cpwo", "cpw", "rule")  # the paper's comparison; "periodic" when asked for
PROGRESS_EVERY_S = 5.0  # when stderr is no terminal: a progress line this often [s]
END_REASONS = ("goal", "resolved", "collision", "time_limit")  # how a trial ends (RunRecorder.end)
TRACE_DIGITS = 6
DISTRIBUTED_TIMEOUT_S = 900.0  # one distributed trial that has not finished by then fails the eval [s]
TICK_TIMEOUT_S = 5.0


class EvalError(RuntimeError):
    """An evaluation that cannot run or did not finish; the message is one line."""


@dataclass(frozen=True)
class EvalConfig:
    scenario: str  # a name or a TOML path, as given
    modes: tuple[str, ...] = DEFAULT_MODES
    trials: int = 4
    seed: int = 0
    jobs: int = 1
    distributed: bool = False
    out: Path = Path("runs/eval")
    traces: bool = True
    occlusion: str | None = None  # overrides the scenario's [planner] occlusion (in-process only)
    force: bool = False  # an --out folder with files in it: replace the eval's own files there (else refuse)

    def validate(self) -> "scenarios.Scenario":
        """Check the arguments; returns the loaded scenario. Raises EvalError or ScenarioError (one line)."""
        check_counts(self.modes, self.trials, self.jobs, self.seed)
        scenario = load_scenario(self.scenario)
        if self.occlusion is not None:
            check_occlusion(self.occlusion)
            if self.distributed:
                raise EvalError("--occlusion: the services read the scenario file; with --distributed, set "
                                "[planner] occlusion in it")
            scenario = with_occlusion(scenario, self.occlusion)
        from ..world.link_model import services_only

        why = None if self.distributed else services_only(scenario.link)
        if why:
            raise EvalError(f"--scenario: {scenario.name}: {why}; add --distributed")
        from ..out_folder import OutFolderError, is_empty, writable_folder

        if not is_empty(self.out) and not self.force:
            raise EvalError(f"--out {self.out}: not empty (an earlier eval's traces would mix with this one's): "
                            f"give an empty or new folder, or --force to replace the eval files there")
        try:
            writable_folder(self.out)
        except OutFolderError as e:
            raise EvalError(str(e)) from None
        return scenario


def check_counts(modes: tuple[str, ...], trials: int, jobs: int, seed: int) -> None:
    """The arguments every paired evaluation takes (``cpod eval``, ``cpod sweep``); EvalError naming the flag."""
    if not modes:
        raise EvalError("--modes: give at least one mode")
    for m in modes:
        if m not in EGO_MODES:
            raise EvalError(f"--modes: unknown mode {m!r}; expected some of {', '.join(EGO_MODES)}")
    if len(set(modes)) != len(modes):
        raise EvalError(f"--modes: a mode is repeated in {','.join(modes)}")
    if not isinstance(trials, int) or trials < 1:
        raise EvalError(f"--trials: expected a positive number of trials, got {trials}")
    if not isinstance(jobs, int) or jobs < 1:
        raise EvalError(f"--jobs: expected at least 1 job, got {jobs}")
    if not isinstance(seed, int) or seed < 0:
        raise EvalError(f"--seed: expected a non-negative integer, got {seed}")


def check_occlusion(occlusion: str) -> None:
    from ..planning.planner_config import OCCLUSION

    if occlusion not in OCCLUSION:
        raise EvalError(f"--occlusion: {occlusion!r} is not one of {', '.join(OCCLUSION)}")


def with_occlusion(scenario: "scenarios.Scenario", occlusion: str | None) -> "scenarios.Scenario":
    """The scenario with its ``[planner] occlusion`` set (unchanged for None)."""
    if occlusion is None:
        return scenario
    return dataclasses.replace(scenario, planner={**scenario.planner, "occlusion": occlusion})


def parse_modes(text: str) -> tuple[str, ...]:
    return tuple(m.strip() for m in text.split(",") if m.strip())


def planner_budget(scenario: "scenarios.Scenario") -> dict:
    """The ego's planner settings for this scenario (its ``[planner]`` table over the defaults)."""
    from ..planning.planner_config import PlannerConfig

    try:
        cfg = PlannerConfig.from_table(scenario.planner)
    except ValueError as e:
        raise EvalError(f"{scenario.path}: {e}") from None
    return dataclasses.asdict(cfg)


# ------------------------------------------------------------------------------------------ one trial
@dataclass(frozen=True)
class TrialTask:
    scenario_path: str  # resolved, absolute
    mode: str
    trial: int
    seed: int
    distributed: bool
    traces: bool
    out: str  # the eval's folder; a distributed trial runs in out/runs/<mode>-<trial>
    occlusion: str | None = None  # the planner's occlusion model, over the scenario's


_SCENARIOS: dict[tuple, "scenarios.Scenario"] = {}  # a worker loads each scenario file once


def _scenario(path: str) -> "scenarios.Scenario":
    st = os.stat(path)
    key = (path, st.st_mtime_ns, st.st_size)
    if key not in _SCENARIOS:
        _SCENARIOS[key] = load_scenario(path)
    return _SCENARIOS[key]


def _r(x) -> float | None:
    """A float rounded for a trace; None for NaN or infinity (JSON has neither)."""
    if x is None:
        return None
    x = float(x)
    return round(x, TRACE_DIGITS) if math.isfinite(x) else None


def _row(scenario: str, task: TrialTask, metrics: dict, end_reason: str) -> dict:
    def num(v):
        return math.nan if v is None else float(v)

    situation = metrics.get("situation") or {}
    lead = situation.get("info_lead_s")
    if lead is None and situation.get("iov_first_sight_s") is not None:
        lead = math.inf  # the IOV saw the obstacle and the ego's own sensors never did (JSON has no inf)
    reacts = situation.get("iov_reacts_before_ego_sight")
    return {"scenario": scenario, "mode": task.mode, "trial": task.trial, "seed": task.seed,
            "boc_m": num(metrics.get("boc_m")), "moc_m": num(metrics.get("moc_m")),
            "hazard_clearance_m": num(metrics.get("hazard_clearance_m")), "hazard_boc_m": num(metrics.get("hazard_boc_m")),
            "collisions": int(metrics["collisions"]), "collided_with": ";".join(metrics.get("collided_with") or ()),
            "time_to_goal_s": num(metrics.get("time_to_goal_s")), "distance_m": num(metrics.get("distance_m")),
            "mean_speed_mps": num(metrics.get("mean_speed_mps")),
            "active_share": num(metrics.get("active_share")), "v2v_bytes": int(metrics["v2v_bytes"]),
            "end_reason": end_reason, "obstacle": situation.get("obstacle") or "", "hazard": metrics.get("hazard") or "",
            **{k: num(situation.get(k)) for k in AUDIT_COLUMNS if k != "info_lead_s"}, "info_lead_s": num(lead),
            "iov_reacts_before_ego_sight": None if reacts is None else int(bool(reacts))}


def decision_record(d) -> dict:
    return {"tick": d.tick, "t": _r(d.t), "a_acc": d.a_acc, "a_cpod": d.a_cpod, "iov": d.iov,
            "beliefs": {vid: [_r(p) for p in b] for vid, b in sorted(d.beliefs.items())}}


def initial_state(trial: "scenarios.Trial") -> dict:
    """The drawn situation of a trial, per vehicle (what pairs the modes' trial i)."""
    return {vid: {"s_m": _r(v.s), "speed_mps": _r(v.speed), "intention": v.intention.name,
                  "switch_time_s": _r(v.switch_time), "switch_to": v.switch_to.name if v.switch_to is not None else None}
            for vid, v in sorted(trial.vehicles.items())}


def run_in_process(scenario: "scenarios.Scenario", mode: str, seed: int, with_trace: bool = True
                   ) -> tuple[dict, dict | None]:
    """One trial in the in-process Simulation: (its metrics, its trace or None)."""
    from .service_agents import make_agents
    from .simulation import Simulation

    trial = scenario.draw(seed)
    sim = Simulation(scenario, seed, agents=make_agents(scenario, trial, mode, seed), trial=trial)
    ticks = {"t": [], "clearance_m": [], "ego_speed_mps": [], "iov_speed_mps": [], "ego_acc_mps2": []}
    obstacles = [v.id for v in scenario.vehicles if v.role == "obstacle"]
    ticks.update({f"clearance_{o}_m": [] for o in obstacles})

    def on_tick(s, controls):
        w = s.world
        ticks["t"].append(_r(w.t))
        ticks["clearance_m"].append(_r(w.clearance(s.ego, s.iov)) if s.iov else None)
        ticks["ego_speed_mps"].append(_r(w.states[s.ego].speed))
        ticks["iov_speed_mps"].append(_r(w.states[s.iov].speed) if s.iov else None)
        ticks["ego_acc_mps2"].append(_r(controls[s.ego].acc))
        gaps = w.footprint_gaps(s.ego)
        for o in obstacles:
            ticks[f"clearance_{o}_m"].append(_r(gaps[o]))  # footprint to footprint

    result = sim.run(on_tick if with_trace else None)
    metrics = {**result.metrics, "end_reason": result.end_reason}
    trace = None
    if with_trace:
        trace = {"scenario": scenario.name, "mode": mode, "seed": seed, "dt": scenario.sim.dt,
                 "ego": sim.ego, "iov": sim.iov, "obstacles": obstacles, "initial": initial_state(trial), "ticks": ticks,
                 "decisions": [decision_record(d) for d in result.decisions],
                 "metrics": {k: _r(v) if isinstance(v, float) else v for k, v in metrics.items()}}
    return metrics, trace


def run_distributed(scenario: "scenarios.Scenario", mode: str, seed: int, out: Path,
                    timeout_s: float = DISTRIBUTED_TIMEOUT_S) -> dict:
    """One trial through the real services in lockstep (``cpod run``'s launcher); returns its results.json."""
    from .launcher import Launcher, local_services

    run_id = f"eval-{mode}-{seed}-{secrets.token_hex(3)}"
    specs = local_services(scenario, scenario_arg=str(scenario.path), run_id=run_id, seed=seed, mode=mode,
                           clock="lockstep", out=out, tick_timeout_s=TICK_TIMEOUT_S)
    for s in specs:
        if s.name == "world":
            s.argv.append("--quiet")
            s.inherit_stdout = False  # its lines go to the log, not over the progress bar
    results = out / "results.json"
    results.unlink(missing_ok=True)
    (out / "ego.json").unlink(missing_ok=True)
    launcher = Launcher(specs, out / "logs")
    launcher.start()
    code, reason = launcher.wait(timeout_s)
    if code != 0:
        raise EvalError(f"distributed run {run_id} failed: {' '.join(str(reason).split())}")
    try:
        res = json.loads(results.read_text())
    except (OSError, ValueError) as e:
        raise EvalError(f"distributed run {run_id}: the world wrote no results ({e})") from None
    if res.get("interrupted"):
        raise EvalError(f"distributed run {run_id} was interrupted")
    return res


def interrupted(e: BaseException) -> bool:
    """Whether ``e`` stands for a Ctrl-C: a KeyboardInterrupt in its chain of causes. A SIGINT that lands while a
    compiled kernel (numba) runs comes back as ``SystemError: ... returned a result with an exception set``
    caused by the KeyboardInterrupt; that is a stop, not a failed trial."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def run_task(task: TrialTask, scenario: "scenarios.Scenario | None" = None) -> tuple[dict, dict | None]:
    """One (mode, trial): its CSV row and its trace (None when not kept). Runs in a worker process. The scenario
    is the task's file, unless given (a sweep's grid point, built from the file and its overrides)."""
    scenario = with_occlusion(scenario or _scenario(task.scenario_path), task.occlusion)
    try:
        if task.distributed:
            res = run_distributed(scenario, task.mode, task.seed, Path(task.out) / "runs" / f"{task.mode}-{task.trial}")
            return _row(scenario.name, task, res, res.get("end_reason") or ""), None
        metrics, trace = run_in_process(scenario, task.mode, task.seed, task.traces)
        return _row(scenario.name, task, metrics, metrics["end_reason"]), trace
    except EvalError:
        raise
    except Exception as e:  # one line, naming the trial, back to the parent
        if interrupted(e):
            raise KeyboardInterrupt from e
        raise EvalError(f"{task.mode} trial {task.trial} (seed {task.seed}): {type(e).__name__}: {e}") from None


# ------------------------------------------------------------------------------------------ progress
class Progress:
    """Progress on stderr: on a terminal a one-line bar, redrawn; elsewhere (a log, CI, a pipe) a plain line
    every ``every_s`` seconds and one at the end. Silent when disabled."""

    def __init__(self, total: int, enabled: bool, stream=None, width: int = 28, tty: bool | None = None,
                 every_s: float = PROGRESS_EVERY_S, label: str = "eval"):
        self.total, self.enabled, self.width, self.label = total, enabled, width, label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.every_s = every_s
        self.done = 0
        self.t0 = time.monotonic()
        self.last_line = self.t0

    @staticmethod
    def fmt_time(s: float) -> str:
        if not math.isfinite(s):
            return "--:--"
        s = int(round(s))
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:02d}:{s % 60:02d}"

    def counts(self) -> str:
        elapsed = time.monotonic() - self.t0
        rate = self.done / elapsed if elapsed > 0 and self.done else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        return (f"{self.done}/{self.total} trials {rate * 60:.1f}/min  elapsed {self.fmt_time(elapsed)}  "
                f"left {self.fmt_time(left)}")

    def line(self) -> str:
        fill = int(self.width * self.done / self.total) if self.total else self.width
        return f"{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {self.counts()}"

    def _write(self, text: str) -> None:
        self.stream.write(text)
        self.stream.flush()

    def update(self, n: int = 1) -> None:
        self.done += n
        self.tick()

    def tick(self) -> None:
        """Show the progress now on a terminal; elsewhere when a line is due."""
        if not self.enabled:
            return
        if self.tty:
            self._write("\r" + self.line() + "\x1b[K")
        elif time.monotonic() - self.last_line >= self.every_s:
            self.last_line = time.monotonic()
            self._write(f"{self.label}: {self.counts()}\n")

    def start(self) -> None:
        if self.enabled:
            self._write(self.line() if self.tty else f"{self.label}: {self.counts()}\n")

    def close(self) -> None:
        if self.enabled:
            self._write("\n" if self.tty else f"{self.label}: {self.counts()}\n")


# ------------------------------------------------------------------------------------------ the whole eval
def tasks_for(cfg: EvalConfig, scenario_path: Path) -> list[TrialTask]:
    """Trial-major order (trial 0 of every mode, then trial 1, ...), so a partial run stays paired."""
    return [TrialTask(str(scenario_path), mode, i, cfg.seed + i, cfg.distributed, cfg.traces, str(cfg.out),
                      cfg.occlusion) for i in range(cfg.trials) for mode in cfg.modes]


def run_tasks(tasks: list, jobs: int, on_done: Callable[[], None] = lambda: None,
              on_wait: Callable[[], None] = lambda: None, fn: Callable = run_task,
              on_result: Callable[[int, object], None] = lambda i, result: None) -> list:
    """``fn`` (by default :func:`run_task`) of every task, in ``jobs`` spawned worker processes (in this process
    when jobs is 1); ``on_result(i, result)`` as each task's result comes, then ``on_done``, and ``on_wait`` every
    PROGRESS_EVERY_S while the workers run. Returns the results in the tasks' order. In this process a Ctrl-C
    that Python swallowed where it landed (a ``__del__``) still stops it, after the task that was running."""
    if jobs == 1:
        out = []
        with StopRequests() as stop:  # a Ctrl-C that Python swallowed (in a __del__) still stops between trials
            for i, t in enumerate(tasks):
                out.append(fn(t))
                on_result(i, out[-1])
                on_done()
                stop.check()
        return out
    results: dict[int, tuple[dict, dict | None]] = {}
    ctx = multiprocessing.get_context("spawn")  # never fork: a Zenoh session may be open somewhere
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx) as pool:
        pending = {pool.submit(fn, t): i for i, t in enumerate(tasks)}
        try:
            while pending:
                done, _ = wait(pending, timeout=PROGRESS_EVERY_S, return_when=FIRST_COMPLETED)
                if not done:
                    on_wait()
                for f in done:
                    i = pending.pop(f)
                    results[i] = f.result()  # a failed trial raises here
                    on_result(i, results[i])
                    on_done()
        except BrokenProcessPool as e:
            pool.shutdown(wait=False, cancel_futures=True)
            raise EvalError(f"a worker process died ({e})") from None
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return [results[i] for i in range(len(tasks))]


def evaluate(cfg: EvalConfig, progress: bool = False, progress_every_s: float = PROGRESS_EVERY_S) -> dict:
    """Run the evaluation and write trials.csv, summary.json and the traces; returns the summary. ``progress``:
    on stderr, a bar on a terminal, else a line every ``progress_every_s``."""
    scenario = cfg.validate()
    budget = planner_budget(scenario) if any(m in PLANNER_MODES for m in cfg.modes) else None
    path = Path(scenario.path).resolve()
    tasks = tasks_for(cfg, path)
    out = Path(cfg.out)
    clear_outputs(out)  # --force: nothing of an earlier eval may mix with this one's
    bar = Progress(len(tasks), progress, every_s=progress_every_s)
    bar.start()
    try:
        done = run_tasks(tasks, cfg.jobs, bar.update, bar.tick)
    finally:
        bar.close()
    order = {m: k for k, m in enumerate(cfg.modes)}
    rows = sorted((r for r, _ in done), key=lambda r: (order[r["mode"]], r["trial"]))
    out.mkdir(parents=True, exist_ok=True)
    (out / "trials.csv").write_text(rows_to_csv(rows))
    for row, trace in done:
        if trace is not None:
            (out / "traces").mkdir(exist_ok=True)
            (out / "traces" / f"{row['mode']}-{row['trial']}.json").write_text(trace_json(trace))
    summary = summarize(rows, cfg.modes)
    summary["args"] = {"scenario": cfg.scenario, "scenario_name": scenario.name, "scenario_path": str(path),
                       "modes": list(cfg.modes), "trials": cfg.trials, "seed": cfg.seed,
                       "seeds": [cfg.seed, cfg.seed + cfg.trials - 1], "jobs": cfg.jobs,
                       "distributed": cfg.distributed, "engine": "distributed" if cfg.distributed else "in-process",
                       "occlusion": cfg.occlusion}
    summary["budget"] = {"planner": budget, "dt_s": scenario.sim.dt, "decision_period_s": scenario.sim.decision_period,
                         "max_time_s": scenario.sim.max_time}
    (out / "summary.json").write_text(json.dumps(finite_or_null(summary), indent=2, sort_keys=False) + "\n")
    return summary


EVAL_FILES = ("trials.csv", "summary.json", "fig6_boc_moc.png", "bytes_per_mode.png",
              "safety_progress.png")  # and fig5_*.png; cpod report's figures
EVAL_FOLDERS = ("traces", "runs")


def clear_outputs(out: Path) -> None:
    """Remove what an eval and its report write in ``out``; nothing else there is touched."""
    import shutil

    for name in EVAL_FILES:
        (out / name).unlink(missing_ok=True)
    for png in out.glob("fig5_*.png"):
        png.unlink()
    for name in EVAL_FOLDERS:
        shutil.rmtree(out / name, ignore_errors=True)


def trace_json(trace: dict) -> str:
    return json.dumps(trace, sort_keys=True, separators=(",", ":")) + "\n"


# ------------------------------------------------------------------------------------------ CSV
def fmt_cell(v) -> str:
    """A CSV cell: floats by ``repr``, NaN and None (an undefined flag) empty."""
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def rows_to_csv(rows: Iterable[dict], columns: tuple[str, ...] = CSV_COLUMNS) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([fmt_cell(r[c]) for c in columns])
    return buf.getvalue()


INT_COLUMNS = ("trial", "seed", "collisions", "v2v_bytes")


def typed_row(r: dict) -> dict:
    """A trials.csv row read as text, typed back (NaN for empty floats, None for an empty flag); KeyError or
    ValueError when it is not."""
    def typed(k, text):
        if k in TEXT_COLUMNS:
            return text
        if k in INT_COLUMNS:
            return int(text)
        if k in FLAG_COLUMNS:
            if text not in ("", "0", "1"):
                raise ValueError(f"{k}: expected 1, 0 or empty, got {text!r}")
            return None if text == "" else int(text)
        return float(text) if text != "" else math.nan

    return {k: typed(k, r[k]) for k in CSV_COLUMNS}


def read_csv(path: Path) -> list[dict]:
    """trials.csv back as rows of typed values (NaN for empty floats)."""
    with open(path, newline="") as f:
        return [typed_row(r) for r in csv.DictReader(f)]


# ------------------------------------------------------------------------------------------ statistics
def situation_summary(rows: list[dict]) -> dict:
    """The audit over a mode's trials: in how many the IOV saw the obstacle and had an event for it, and the
    information lead (the ego's own first sight minus the IOV's; "never" where the ego never saw it)."""
    leads = [r["info_lead_s"] for r in rows if not math.isnan(r.get("info_lead_s", math.nan))]

    def seconds(x):
        return "never" if x == math.inf else float(x)

    return {"iov_saw_obstacle": len(leads),
            "iov_event": sum(math.isfinite(r.get("iov_event_s", math.nan)) for r in rows),
            "iov_reacts_before_ego_sight": sum(r.get("iov_reacts_before_ego_sight") == 1 for r in rows),
            "info_lead_s_median": seconds(float(np.median(leads))) if leads else None,
            "info_lead_s_min": seconds(min(leads)) if leads else None,
            "info_lead_at_least_1_5_s": sum(x >= 1.5 for x in leads)}


def summarize(rows: list[dict], modes: Iterable[str]) -> dict:
    modes = list(modes)
    by = {m: sorted((r for r in rows if r["mode"] == m), key=lambda r: r["trial"]) for m in modes}
    per_mode = {}
    for m in modes:
        rs = by[m]
        entry = {"trials": len(rs)}
        for k in METRICS:
            entry[k] = bootstrap_mean(trial_value(r, k) for r in rs)
        entry["collision_trials"] = sum(r["collisions"] > 0 for r in rs)
        entry["collisions_total"] = sum(r["collisions"] for r in rs)
        entry["collision_share"] = wilson(entry["collision_trials"], len(rs))
        entry["ego_collision_trials"] = int(sum(trial_value(r, "ego_collision") for r in rs))
        entry["ego_collision_share"] = wilson(entry["ego_collision_trials"], len(rs))
        entry["v2v_bytes_total"] = sum(r["v2v_bytes"] for r in rs)
        entry["boc_defined"] = sum(math.isfinite(r["boc_m"]) for r in rs)
        entry["hazard_boc_defined"] = sum(math.isfinite(trial_value(r, "hazard_boc_m")) for r in rs)
        entry["reached_goal"] = sum(math.isfinite(r["time_to_goal_s"]) for r in rs)
        entry["goal_share"] = wilson(entry["reached_goal"], len(rs))
        reasons = [r.get("end_reason") or "unknown" for r in rs]
        entry["end_reasons"] = {why: reasons.count(why) for why in
                                [w for w in END_REASONS if w in reasons] + sorted(set(reasons) - set(END_REASONS))}
        entry["situation"] = situation_summary(rs)
        per_mode[m] = entry
    ref = "cpod" if "cpod" in modes else modes[0]
    paired = {m: compare_modes(by[m], by[ref], shares=())["difference"] for m in modes if m != ref}
    pairs = {f"{a}-{b}": {"first": a, "second": b, **compare_modes(by[a], by[b])}
             for a, b in PAIRS if a in by and b in by}
    return {"confidence": CONFIDENCE,
            "interval": f"BCa bootstrap of the mean ({BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}) over "
                        f"the trials where the metric is defined; shares of trials (collisions, goal): Wilson",
            "reference": ref, "difference": f"mode - {ref}, paired by trial", "modes": per_mode,
            "paired_vs_reference": paired,
            "pairs_note": "per pair first-second: the paired difference first - second of each metric, and the "
                          "first's mean as a share of the second's, over the trials where both are defined; "
                          "ego_collision is 1 for a trial in which the ego touched another road user",
            "pairs": pairs}


def default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))
