"""Benchmark: the CPoD planner's time per decision, and decision quality against its wall budget.

    python -m benchmarks.planner                       # timing at the default K, D and trial budget
    python -m benchmarks.planner --sweep --trials 20   # wall budgets 0.05 … 0.4 s: BOC, MOC, collisions

Timing runs whole in-process trials (fixed seeds) and records every decision's planning time. The sweep
runs each budget on the same drawn situations (seeds 0 … trials-1), in cpod mode. Speed is shared-machine
wall time: quote medians and ratios from one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from cpod_common import scenarios
from cpod_common.ego_agent import EgoAgent, PlannerConfig
from cpod_common.road_context import RoadContext
from cpod_common.simulation import Simulation, default_agents

BUDGETS = (0.05, 0.1, 0.2, 0.4)  # [s]


def run_trial(name: str, seed: int, planner: PlannerConfig | None, mode: str = "cpod"):
    scenario = scenarios.load(name)
    trial = scenario.draw(seed)
    agents = default_agents(scenario, trial)
    ctx = RoadContext.build(scenario)
    agents["ego"] = EgoAgent(scenario, trial.vehicles["ego"], mode=mode, seed=seed, planner=planner,
                             road_context=ctx)
    result = Simulation(scenario, seed, agents=agents, trial=trial).run()
    return result.metrics, [d.planner.time_s for d in result.decisions], [d.planner.trials for d in result.decisions]


def timing(names, seeds, jobs):
    for name in names:
        with ProcessPoolExecutor(jobs) as pool:
            out = list(pool.map(run_trial, [name] * len(seeds), seeds, [None] * len(seeds)))
        times = np.concatenate([t for _, t, _ in out]) * 1e3
        cfg = PlannerConfig.from_table(scenarios.load(name).planner)
        print(f"{name:12s} K={cfg.num_scenarios} D={cfg.search_depth} trials={cfg.max_trials}: "
              f"{len(times)} decisions, p50 {np.percentile(times, 50):6.1f} ms, p95 {np.percentile(times, 95):6.1f} ms")


def sweep(names, trials, jobs):
    for name in names:
        base = PlannerConfig.from_table(scenarios.load(name).planner)
        rows = {}
        for budget in BUDGETS:
            cfg = dataclasses.replace(base, max_trials=None, time_per_move=budget)
            with ProcessPoolExecutor(jobs) as pool:
                out = list(pool.map(run_trial, [name] * trials, range(trials), [cfg] * trials))
            boc = np.array([m["boc_m"] for m, _, _ in out], dtype=float)
            moc = np.array([m["moc_m"] for m, _, _ in out], dtype=float)
            coll = sum(m["collisions"] for m, _, _ in out)
            tr = np.concatenate([t for _, _, t in out])
            rows[budget] = (np.nanmean(boc), np.nanmean(moc), coll, np.median(tr))
            print(f"{name:12s} budget {budget:4.2f} s: BOC {rows[budget][0]:5.2f} m, MOC {rows[budget][1]:5.2f} m, "
                  f"collisions {coll}, median trials {rows[budget][3]:.0f} ({trials} trials)", flush=True)
        ref = rows[BUDGETS[-1]][0]
        for budget, (boc, *_rest) in rows.items():
            print(f"{name:12s} budget {budget:4.2f} s: BOC {100 * (boc - ref) / ref:+5.1f}% against {BUDGETS[-1]} s")


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m benchmarks.planner", description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", default="t_junction,single_lane")
    p.add_argument("--seeds", type=int, default=4, help="trials for the timing run")
    p.add_argument("--sweep", action="store_true", help="also sweep the wall budgets")
    p.add_argument("--trials", type=int, default=20, help="trials per budget in the sweep")
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args(argv)
    if a.seeds < 1 or a.trials < 1 or a.jobs < 1:
        p.error("--seeds, --trials and --jobs must be positive")
    names = a.scenarios.split(",")
    t0 = time.perf_counter()
    timing(names, list(range(a.seeds)), a.jobs)
    if a.sweep:
        sweep(names, a.trials, a.jobs)
    print(f"wall {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
