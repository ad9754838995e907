"""``cpod frontier``: register it on the ``cpod`` command with :func:`add_subcommand`.

    cpod frontier --scenario blind_junction --trials 10 --jobs 2 --seed 0 --out runs/frontier-bj
    cpod frontier ... --prices=0,-0.5,-2 --rule-thresholds 0.2,0.5,0.8 --periods 1,4,16
    cpod frontier ... --resume                     finish a frontier that was stopped: only the missing trials run
    cpod report runs/frontier-bj                   frontier.png

A list that starts with a minus sign needs ``=`` (``--prices=-0.1,-1``): argparse takes ``-0.1,-1`` for a flag.
Standalone, for testing: ``python -m cpod_common.runner.frontier_cli frontier ...``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..command_line import OneLineParser
from ..planning.planner_config import load_scenario
from ..world import scenarios
from .eval_cli import PROG, _int, _seconds

FRONTIER_DEFAULT_TRIALS = 10


def add_subcommand(subparsers) -> None:
    from .evaluation import PROGRESS_EVERY_S, default_jobs
    from .frontier import DEFAULT_PERIODS, DEFAULT_PRICES, DEFAULT_THRESHOLDS

    def listed(values) -> str:
        return ",".join(f"{v:g}" for v in values)

    fr = subparsers.add_parser("frontier", help="safety against V2V bytes of every sharing policy, on the same "
                                                "trials: frontier.csv",
                               description="Run cpod at each price of sharing, the rule at each NORMAL belief "
                                           "threshold, periodic at each period, and cpwo and cpw, on the same trials "
                                           "(trial i: seed S+i), and write DIR/frontier.json, DIR/frontier.csv and "
                                           "DIR/trials.csv; `cpod report DIR` draws frontier.png.")
    fr.add_argument("--scenario", default="t_junction", help="a scenario name (see `cpod scenarios`) or a TOML path")
    fr.add_argument("--trials", type=_int("a positive number of trials", 1), default=FRONTIER_DEFAULT_TRIALS,
                    help="paired trials per policy")
    fr.add_argument("--seed", type=_int("a non-negative integer", 0), default=0,
                    help="trial i uses seed SEED+i for every policy")
    fr.add_argument("--prices", default=listed(DEFAULT_PRICES), metavar="R,R,...",
                    help="cpod's prices of sharing, [planner.model] r_comm per ACTIVE step (0 or less; write "
                         "--prices=-0.1,-1 when the list starts with a minus sign)")
    fr.add_argument("--rule-thresholds", default=listed(DEFAULT_THRESHOLDS), metavar="P,P,...",
                    help="the rule's NORMAL belief thresholds, [planner] rule_normal_below (within [0, 1])")
    fr.add_argument("--periods", default=listed(DEFAULT_PERIODS), metavar="N,N,...",
                    help="periodic's periods, [planner] periodic_every (whole numbers of decisions, at least 1)")
    fr.add_argument("--jobs", type=_int("at least 1 job", 1), default=default_jobs(),
                    help="parallel worker processes on this machine (without --scheduler)")
    fr.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a Dask scheduler (tcp://HOST:8786) to send the trials to, instead of the local processes")
    fr.add_argument("--out", type=Path, default=None,
                    help="output folder (default runs/frontier-<scenario>-s<seed>-n<trials>)")
    fr.add_argument("--occlusion", default=None, help="the planner's occlusion model over the scenario's: paper or "
                                                      "hypotheses")
    fr.add_argument("--resume", action="store_true",
                    help="continue the frontier stopped in --out: the trials it finished are not run again")
    fr.add_argument("--force", action="store_true",
                    help="an --out folder that is not empty: replace the frontier's files")
    fr.add_argument("--quiet", action="store_true", help="no progress, no table")
    fr.add_argument("--progress-every-s", type=_seconds, default=PROGRESS_EVERY_S,
                    help="when stderr is not a terminal (a log, CI): a progress line this often [s]")
    fr.set_defaults(handler=cmd_frontier)


def _stat(r: dict, key: str, digits: int, scale: float = 1.0) -> str:
    m, lo, hi = (float(r[f"{key}{s}"]) / scale if r[f"{key}{s}"] != "" else math.nan for s in ("", "_lo", "_hi"))
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.{digits}f}" + (f" [{lo:.{digits}f}, {hi:.{digits}f}]" if math.isfinite(lo) else "")


def table_lines(rows: list[dict]) -> list[str]:
    """The printed table: one line per policy (frontier.csv's rows)."""
    from .frontier_report import label

    head = (f"{'policy':9s} {'setting':8s} {'n':>3s}  {'V2V [kB/trial]':22s} {'ACTIVE share':19s} "
            f"{'ego collisions':17s} {'hazard clearance [m]':22s} time to goal [s]")
    lines = [head]
    for r in rows:
        share = (f"{r['ego_collision_trials']}/{r['trials']} [{float(r['ego_collision_share_lo']):.2f}, "
                 f"{float(r['ego_collision_share_hi']):.2f}]")
        goal = _stat(r, "time_to_goal_s", 1) + (f" ({r['reached_goal']}/{r['trials']})"
                                                 if r["reached_goal"] != r["trials"] else "")
        lines.append(f"{r['policy']:9s} {label(r) or '-':8s} {int(r['trials']):3d}  "
                     f"{_stat(r, 'v2v_bytes', 1, 1000.0):22s} {_stat(r, 'active_share', 2):19s} {share:17s} "
                     f"{_stat(r, 'hazard_clearance_m', 2):22s} {goal}")
    return lines


def print_summary(out: Path, run) -> None:
    from .frontier_report import read_rows

    for line in table_lines(read_rows(out)):
        print(line)
    rate = run.trials_run / run.wall_s if run.wall_s > 0 else math.nan
    print("95% intervals: bytes, ACTIVE share, clearance and time to goal a BCa bootstrap of the mean; ego "
          "collisions Wilson")
    print(f"frontier: {run.policies} policies, {run.trials_total} trials ({run.trials_run} run now in "
          f"{run.wall_s:.1f} s: {rate:.2f} trials/s)")
    print(f"results: {out / 'frontier.csv'}, {out / 'frontier.json'}, {out / 'trials.csv'}; figure: cpod report {out}")


def cmd_frontier(args) -> int:
    from .evaluation import EvalError
    from .frontier import FrontierConfig, FrontierError, check_out, parse_values, plan, run_frontier
    from .service_agents import AgentUnavailable
    from .sweep_grid import SweepError

    try:
        name = load_scenario(args.scenario).name
    except scenarios.ScenarioError as e:
        print(f"{PROG}: error: --scenario: {e}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"frontier-{name}-s{args.seed}-n{args.trials}"
    try:
        cfg = FrontierConfig(args.scenario, parse_values(args.prices, "--prices"),
                             parse_values(args.rule_thresholds, "--rule-thresholds"),
                             parse_values(args.periods, "--periods"), args.trials, args.seed, args.jobs,
                             args.scheduler, out, args.occlusion, args.resume, args.force)
        check_out(plan(cfg))
    except (FrontierError, EvalError, SweepError, scenarios.ScenarioError) as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    announce = (lambda line: None) if args.quiet else (lambda line: print(f"frontier: {line}", file=sys.stderr))
    try:
        run = run_frontier(cfg, progress=not args.quiet, progress_every_s=args.progress_every_s, announce=announce)
    except (FrontierError, EvalError, SweepError, AgentUnavailable, scenarios.ScenarioError) as e:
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
    parser = OneLineParser(prog=PROG, description="cpod frontier (standalone entry, for testing).")
    sub = parser.add_subparsers(dest="command", required=True)
    add_subcommand(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
