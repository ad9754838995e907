"""``cpod sweep``: register it on the ``cpod`` command with :func:`add_subcommand`.

    cpod sweep --scenario t_junction --vary buildings.corner_sw.setback_m=0:6:4 --vary vehicles.hidden.speed_mps=8:12:3 \\
        --modes cpod,cpwo,cpw --trials 20 --seed 0 --jobs 2 --out runs/sweep
    cpod sweep ... --scheduler tcp://HOST:8786     the trials on a Dask cluster (pip install 'cpod[dask]')
    cpod sweep ... --resume                        finish a sweep that was stopped: only the missing trials run

Standalone, for testing: ``python -m cpod_common.runner.sweep_cli sweep ...``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..planning.planner_config import load_scenario

from ..world import scenarios
from ..command_line import OneLineParser
from .eval_cli import PROG, _int, _seconds

SWEEP_DEFAULT_TRIALS = 10


def add_subcommand(subparsers) -> None:
    from .evaluation import PROGRESS_EVERY_S, default_jobs
    from .sweep import SWEEP_MODES

    sw = subparsers.add_parser("sweep", help="a paired eval at every point of a grid of scenario values: points.csv",
                               description="Evaluate the modes, paired by seed (trial i: seed S+i at every point), at "
                                           "every point of a grid of scenario overrides, and write DIR/sweep.json, "
                                           "DIR/trials.csv, DIR/points.csv and DIR/pairs.csv; `cpod report DIR` "
                                           "draws the heat maps.")
    sw.add_argument("--scenario", default="t_junction", help="a scenario name (see `cpod scenarios`) or a TOML path")
    sw.add_argument("--vary", action="append", default=[], metavar="KEY=LO:HI:N", required=True,
                    help="an axis: N values from LO to HI of a dotted scenario key (vehicles.hidden.speed_mps, "
                         "buildings.corner_sw.setback_m, v2v.range_m, ...); KEY1,KEY2=LO:HI:N ties keys to "
                         "one axis; repeat for more axes")
    sw.add_argument("--modes", default=",".join(SWEEP_MODES), help="comma-separated ego modes")
    sw.add_argument("--trials", type=_int("a positive number of trials", 1), default=SWEEP_DEFAULT_TRIALS,
                    help="paired trials per mode and point")
    sw.add_argument("--seed", type=_int("a non-negative integer", 0), default=0,
                    help="trial i uses seed SEED+i at every point")
    sw.add_argument("--jobs", type=_int("at least 1 job", 1), default=default_jobs(),
                    help="parallel worker processes on this machine (without --scheduler)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a Dask scheduler (tcp://HOST:8786) to send the trials to, instead of the local processes")
    sw.add_argument("--out", type=Path, default=None, help="output folder (default runs/sweep-<scenario>-s<seed>-n<trials>)")
    sw.add_argument("--occlusion", default=None, help="the planner's occlusion model over the scenario's: paper or "
                                                      "hypotheses")
    sw.add_argument("--resume", action="store_true",
                    help="continue the sweep stopped in --out: the trials it finished are not run again")
    sw.add_argument("--force", action="store_true", help="an --out folder that is not empty: replace the sweep's files")
    sw.add_argument("--quiet", action="store_true", help="no progress, no summary")
    sw.add_argument("--progress-every-s", type=_seconds, default=PROGRESS_EVERY_S,
                    help="when stderr is not a terminal (a log, CI): a progress line this often [s]")
    sw.set_defaults(handler=cmd_sweep)


def _diff(text: str) -> str:
    return "n/a" if text == "" else f"{float(text):+.2f}"


def print_summary(out: Path, run) -> None:
    import csv

    from .sweep import PAIR_COLUMNS

    with open(out / "pairs.csv", newline="") as f:
        pairs = list(csv.DictReader(f))
    for r in pairs:
        keys = [k for k in r if k != "point" and k not in PAIR_COLUMNS]  # the point's settings
        where = ", ".join(f"{k.rsplit('.', 1)[-1] if len(keys) > 2 else k}={float(r[k]):g}" for k in keys)
        print(f"point {r['point']:>3s} {where}: {r['pair']:9s} BOC {_diff(r['boc_m_diff'])} m "
              f"[{_diff(r['boc_m_diff_lo'])}, {_diff(r['boc_m_diff_hi'])}], MOC {_diff(r['moc_m_diff'])} m, "
              f"hazard clearance {_diff(r['hazard_clearance_m_diff'])} m, time to goal {_diff(r['time_to_goal_s_diff'])} s")
    rate = run.trials_run / run.wall_s if run.wall_s > 0 else math.nan
    print(f"sweep: {run.points} points, {run.trials_total} trials ({run.trials_run} run now in {run.wall_s:.1f} s: "
          f"{rate:.2f} trials/s)")
    print(f"results: {out / 'points.csv'}, {out / 'pairs.csv'}, {out / 'trials.csv'}; figures: cpod report {out}")


def cmd_sweep(args) -> int:
    from .evaluation import EvalError, parse_modes
    from .service_agents import AgentUnavailable
    from .sweep import SweepConfig, check_out, plan, run_sweep
    from .sweep_grid import SweepError

    try:
        name = load_scenario(args.scenario).name
    except scenarios.ScenarioError as e:
        print(f"{PROG}: error: --scenario: {e}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"sweep-{name}-s{args.seed}-n{args.trials}"
    cfg = SweepConfig(args.scenario, tuple(args.vary), parse_modes(args.modes), args.trials, args.seed, args.jobs,
                      args.scheduler, out, args.occlusion, args.resume, args.force)
    try:
        check_out(plan(cfg))
    except (EvalError, SweepError, scenarios.ScenarioError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    announce = (lambda line: None) if args.quiet else (lambda line: print(f"sweep: {line}", file=sys.stderr))
    try:
        run = run_sweep(cfg, progress=not args.quiet, progress_every_s=args.progress_every_s, announce=announce)
    except (EvalError, SweepError, AgentUnavailable, scenarios.ScenarioError) as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: error: interrupted: the finished trials are in {out / 'journal.csv'}; the same command with "
              f"--resume runs the rest", file=sys.stderr)
        return 130
    if not args.quiet:
        print_summary(out, run)
    return 0


def build_parser():
    parser = OneLineParser(prog=PROG, description="cpod sweep (standalone entry, for testing).")
    sub = parser.add_subparsers(dest="command", required=True)
    add_subcommand(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
