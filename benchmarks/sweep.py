"""Benchmark of ``cpod sweep`` (not a test): ``python -m benchmarks.sweep [--trials 4] [--jobs 2]``.

The same sweep (a 2 × 2 grid of the T-junction at its own planner budget, the modes cpod, cpwo and cpw) run
twice: on the local process pool (``--jobs``) and on a ``dask.distributed.LocalCluster`` of as many worker
processes of one thread each. For each: trials per second, and the overhead per task, ``(wall × workers − Σ
trial time) / trials``, where a trial's time is measured inside the worker (run_sweep_trial); it holds the
start-up of the workers, the scheduling, the transfer of the results, the journal and an idle worker at the
end. The Dask path's own overhead is its excess over the pool's, as a share of a trial's time (goal: under
5 %). Also the round trip of a no-op task through the cluster, the cost of a task with nothing to do.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import tempfile
import time
from pathlib import Path

from cpod_common.runner.sweep import SweepConfig, run_sweep

VARIES = ("vehicles.hidden.speed_mps=9:10:2", "buildings.corner_sw.setback_m=0:2:2")
GOAL_SHARE = 0.05
CSVS = ("trials.csv", "points.csv", "pairs.csv")


def _noop(x):
    return x


def measure(name: str, cfg: SweepConfig, workers: int) -> dict:
    run = run_sweep(cfg)
    n, wall = run.trials_run, run.wall_s
    trial = statistics.fmean(run.trial_s)
    overhead = (wall * workers - sum(run.trial_s)) / n
    print(f"   {name:28s} {n} trials in {wall:6.1f} s: {n / wall:5.2f} trials/s; a trial {trial:5.2f} s "
          f"(median {statistics.median(run.trial_s):5.2f} s) on its worker; overhead {overhead * 1e3:6.0f} ms per "
          f"task ({overhead / trial:6.1%} of a trial)", flush=True)
    return {"wall": wall, "trial": trial, "overhead": overhead, "rate": n / wall}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.sweep", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="t_junction")
    p.add_argument("--trials", type=int, default=4, help="paired trials per mode and point")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="local jobs = Dask workers")
    p.add_argument("--noop-tasks", type=int, default=200)
    args = p.parse_args(argv)
    try:
        import distributed
    except ImportError:
        raise SystemExit("benchmarks.sweep needs cpod[dask]: pip install 'cpod[dask]'")
    print(f"cpod sweep benchmark: {args.scenario}, {' '.join(VARIES)}, cpod,cpwo,cpw × {args.trials} trials = "
          f"{4 * 3 * args.trials} trials per engine, {args.jobs} workers on {os.cpu_count()} cores; load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())} before", flush=True)
    with tempfile.TemporaryDirectory(prefix="cpod-sweep-bench-") as tmp:
        base = SweepConfig(args.scenario, VARIES, trials=args.trials, jobs=args.jobs)
        local = measure(f"local pool, --jobs {args.jobs}", dataclasses.replace(base, out=Path(tmp) / "local"), args.jobs)
        t0 = time.perf_counter()
        with distributed.LocalCluster(n_workers=args.jobs, threads_per_worker=1, processes=True,
                                      dashboard_address=None) as cluster, distributed.Client(cluster) as client:
            started = time.perf_counter() - t0
            dask = measure(f"LocalCluster, {args.jobs} workers", dataclasses.replace(base, out=Path(tmp) / "dask",
                                                                     scheduler=cluster.scheduler_address), args.jobs)
            client.submit(_noop, -1).result()
            t0 = time.perf_counter()
            futures = client.map(_noop, range(args.noop_tasks), pure=False)
            for f in distributed.as_completed(futures):
                f.result()
            noop = (time.perf_counter() - t0) / args.noop_tasks
        same = all((Path(tmp) / "local" / f).read_bytes() == (Path(tmp) / "dask" / f).read_bytes() for f in CSVS)
    extra = dask["overhead"] - local["overhead"]
    share = extra / local["trial"]
    print(f"   the cluster started in {started:.1f} s (not counted above: a --scheduler's cluster is already up)")
    print(f"   a no-op task's round trip through the cluster: {noop * 1e3:.2f} ms ({noop / local['trial']:.2%} of a trial)")
    print(f"   Dask's overhead over the local pool: {extra * 1e3:+.0f} ms per task = {share:+.1%} of a trial "
          f"(goal < {GOAL_SHARE:.0%}: {'met' if share < GOAL_SHARE else 'NOT met'}); trials/s Dask / local "
          f"{dask['rate'] / local['rate']:.2f}; CSVs byte-identical: {'yes' if same else 'NO'}")
    print(f"   load average after: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
