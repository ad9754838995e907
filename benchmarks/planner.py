"""Benchmark: the CPoD planner's time per decision, and decision quality against its wall budget.

    python -m benchmarks.planner                       # timing and trials/s at the default K, D and trial budget
    python -m benchmarks.planner --occlusion paper,hypotheses   # ... for each model of what the ego cannot see
    python -m benchmarks.planner --sweep --trials 20   # wall budgets 0.05 … 0.4 s and the default trial budget

Timing runs whole in-process trials (fixed seeds) and records every decision's time: the ego's whole
``decide`` (map merge, beliefs, occluded-traffic hypotheses and the DESPOT search), not the search alone. The sweep
runs each budget, and the scenario's own trial budget, on the same drawn situations (seeds 0 … trials-1), in
cpod mode, and sets each one's BOC against the largest budget's, seed by seed. Speed is shared-machine
wall time: quote medians and ratios from one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from cpod_common.world import scenarios
from cpod_common.planning.ego_agent import EgoAgent
from cpod_common.planning.planner_config import OCCLUSION, PlannerConfig
from cpod_common.runner.evaluation import mean_ci
from cpod_common.planning.road_context import RoadContext
from cpod_common.runner.simulation import Simulation, default_agents

BUDGETS = (0.05, 0.1, 0.2, 0.4)  # [s]


def run_trial(name: str, seed: int, planner: PlannerConfig | None, mode: str = "cpod"):
    scenario = scenarios.load(name)
    trial = scenario.draw(seed)
    agents = default_agents(scenario, trial)
    ctx = RoadContext.build(scenario)
    ego = EgoAgent(scenario, trial.vehicles["ego"], mode=mode, seed=seed, planner=planner, road_context=ctx)
    whole = []  # the whole decision: map merge, beliefs, occluded-traffic hypotheses and the search

    def timed_decide(frame, _decide=ego.decide):
        t0 = time.perf_counter()
        d = _decide(frame)
        whole.append(time.perf_counter() - t0)
        return d

    ego.decide = timed_decide
    agents["ego"] = ego
    result = Simulation(scenario, seed, agents=agents, trial=trial).run()
    return result.metrics, whole, [d.planner.trials for d in result.decisions]


def timing(names, seeds, jobs, occlusions=(None,)):
    """Every decision's planning time over whole trials; per ``[planner] occlusion`` given (None: the
    scenario's own)."""
    for name in names:
        for occlusion in occlusions:
            cfg = PlannerConfig.from_table(scenarios.load(name).planner)
            if occlusion is not None:
                cfg = dataclasses.replace(cfg, occlusion=occlusion)
            with ProcessPoolExecutor(jobs) as pool:
                out = list(pool.map(run_trial, [name] * len(seeds), seeds, [cfg] * len(seeds)))
            times = np.concatenate([t for _, t, _ in out]) * 1e3
            trials = np.concatenate([n for _, _, n in out])
            print(f"{name:12s} occlusion={cfg.occlusion:10s} K={cfg.num_scenarios} D={cfg.search_depth} "
                  f"trials={cfg.max_trials}: {len(times)} decisions, p50 {np.percentile(times, 50):6.1f} ms, "
                  f"p95 {np.percentile(times, 95):6.1f} ms, {trials.sum() / (times.sum() / 1e3):6.0f} trials per "
                  f"second of planning", flush=True)


def sweep(names, trials, jobs, budgets=BUDGETS, trial_budgets=()):
    """Each wall budget, and each trial budget (the scenario's own when none is given), on the same seeds; BOC
    against the largest wall budget as a paired difference per seed."""
    for name in names:
        base = PlannerConfig.from_table(scenarios.load(name).planner)
        settings = {f"{b:.2f} s": dataclasses.replace(base, max_trials=None, time_per_move=b) for b in budgets}
        for n in trial_budgets or (base.max_trials,):
            settings[f"{n} trials"] = dataclasses.replace(base, max_trials=n)
        rows = {}
        for label, cfg in settings.items():
            with ProcessPoolExecutor(jobs) as pool:
                out = list(pool.map(run_trial, [name] * trials, range(trials), [cfg] * trials))
            boc = np.array([m["boc_m"] for m, _, _ in out], dtype=float)
            moc = np.array([m["moc_m"] for m, _, _ in out], dtype=float)
            coll = sum(m["collisions"] for m, _, _ in out)
            times = np.concatenate([t for _, t, _ in out]) * 1e3
            tr = np.concatenate([t for _, _, t in out])
            rows[label] = boc
            print(f"{name:12s} {label:>10s}: BOC {np.nanmean(boc):5.2f} m, MOC {np.nanmean(moc):5.2f} m, "
                  f"collisions {coll}, median trials {np.median(tr):.0f}, decision p50 {np.percentile(times, 50):5.1f} "
                  f"ms p95 {np.percentile(times, 95):5.1f} ms ({trials} trials)", flush=True)
        ref_label = f"{max(budgets):.2f} s"
        ref = rows[ref_label]
        for label, boc in rows.items():
            if label == ref_label:
                continue
            d = mean_ci((boc - ref).tolist())
            mean, (lo, hi) = d["mean"], d["ci"]
            pct = 100 * mean / np.nanmean(ref)
            print(f"{name:12s} {label:>10s}: BOC {pct:+5.1f}% against {ref_label} "
                  f"(paired {mean:+.2f} m [{lo:+.2f}, {hi:+.2f}])")


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m benchmarks.planner", description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", default="t_junction,single_lane")
    p.add_argument("--seeds", type=int, default=4, help="trials for the timing run")
    p.add_argument("--sweep", action="store_true", help="also sweep the wall budgets")
    p.add_argument("--trials", type=int, default=20, help="trials per budget in the sweep")
    p.add_argument("--budgets", default=",".join(map(str, BUDGETS)), help="wall budgets of the sweep [s]")
    p.add_argument("--trial-budgets", default="", help="trial budgets of the sweep (default: the scenario's)")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--occlusion", default="", help="planner occlusion models to time, comma-separated "
                                                   "(paper, hypotheses; default: the scenario's)")
    a = p.parse_args(argv)
    if a.seeds < 1 or a.trials < 1 or a.jobs < 1:
        p.error("--seeds, --trials and --jobs must be positive")
    try:
        budgets = tuple(float(b) for b in a.budgets.split(","))
        trial_budgets = tuple(int(n) for n in a.trial_budgets.split(",")) if a.trial_budgets else ()
    except ValueError as e:
        p.error(f"--budgets / --trial-budgets: {e}")
    if not budgets or min(budgets) <= 0 or any(n < 1 for n in trial_budgets):
        p.error("--budgets and --trial-budgets must be positive")
    names = a.scenarios.split(",")
    occlusions = tuple(a.occlusion.split(",")) if a.occlusion else (None,)
    for o in occlusions:
        if o is not None and o not in OCCLUSION:
            p.error(f"--occlusion: {o!r} is not one of {', '.join(OCCLUSION)}")
    t0 = time.perf_counter()
    timing(names, list(range(a.seeds)), a.jobs, occlusions)
    if a.sweep:
        sweep(names, a.trials, a.jobs, budgets, trial_budgets)
    print(f"wall {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
