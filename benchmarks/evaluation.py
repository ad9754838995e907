"""Benchmark of ``cpod eval`` (not a test): ``python -m benchmarks.evaluation [--trials 4] [--jobs 2]``.

The wall time of N paired trials × the modes (default the four planner modes) of a scenario at its own planner
budget (the T-junction's default: a trial budget, so the results do not depend on the machine), and the
extrapolation to the paper's 100 trials × 4 modes. The project's goal is 100 × 4 in at most 10 minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from cpod_common.world import scenarios
from cpod_common.runner.evaluation import DEFAULT_MODES, EvalConfig, evaluate, parse_modes, planner_budget

GOAL_S = 600.0  # 100 trials × 4 modes [s]
GOAL_TRIALS = 100 * 4


def _cpu() -> float:
    """CPU seconds of this process and its reaped children (the spawned workers, the services)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.evaluation", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="t_junction")
    p.add_argument("--modes", default=",".join(DEFAULT_MODES))
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--distributed", action="store_true", help="through the Zenoh services, one run per trial")
    p.add_argument("--out", type=Path, default=None, help="keep the eval folder here (default: a temporary one)")
    args = p.parse_args(argv)
    modes = parse_modes(args.modes)
    sc = scenarios.load(args.scenario)
    budget = planner_budget(sc)
    print(f"cpod eval benchmark: {sc.name}, {args.trials} trials × {len(modes)} modes ({','.join(modes)}), "
          f"{args.jobs} jobs on {os.cpu_count()} cores, {'distributed' if args.distributed else 'in-process'}; "
          f"planner max_trials={budget['max_trials']} num_scenarios={budget['num_scenarios']} "
          f"search_depth={budget['search_depth']}", flush=True)
    with tempfile.TemporaryDirectory(prefix="cpod-eval-bench-") as tmp:
        out = args.out or Path(tmp) / "eval"
        cfg = EvalConfig(args.scenario, modes, args.trials, args.seed, args.jobs, args.distributed, out)
        t0, cpu0 = time.perf_counter(), _cpu()
        summary = evaluate(cfg, progress=sys.stderr.isatty())
        wall, cpu = time.perf_counter() - t0, _cpu() - cpu0
        n = args.trials * len(modes)
        traces = list((out / "traces").glob("*.json")) if (out / "traces").is_dir() else []
        decisions = sum(len(json.loads(t.read_text())["decisions"]) for t in traces)
    per_trial = wall / n
    extrapolated = per_trial * GOAL_TRIALS
    print(f"wall {wall:.1f} s for {n} trials: {per_trial:.2f} s per trial (wall, {args.jobs} jobs)"
          + (f", {wall * args.jobs / decisions * 1000:.0f} ms per decision per job ({decisions} decisions)"
             if decisions else ""))
    for m, e in summary["modes"].items():
        boc, moc = e["boc_m"]["mean"], e["moc_m"]["mean"]
        print(f"  {m:5s} BOC {boc if boc is not None else float('nan'):6.2f} m  "
              f"MOC {moc if moc is not None else float('nan'):6.2f} m  collisions {e['collision_trials']}")
    cpu_per_trial = cpu / n
    ideal = cpu_per_trial * GOAL_TRIALS / args.jobs
    print(f"CPU {cpu:.1f} s ({cpu_per_trial:.2f} s per trial; the workers used {cpu / wall:.2f} of {args.jobs} cores; "
          f"other load on the machine lowers that): with {args.jobs} cores all to itself, 100 × 4 would take "
          f"{ideal:.0f} s ({ideal / 60:.1f} min)")
    verdict = "meets" if extrapolated <= GOAL_S else "misses"
    print(f"extrapolated to 100 trials × 4 modes: {extrapolated:.0f} s ({extrapolated / 60:.1f} min) with "
          f"{args.jobs} jobs; goal ≤ {GOAL_S / 60:.0f} min: {verdict} it by a factor {extrapolated / GOAL_S:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
