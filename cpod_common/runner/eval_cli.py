"""``cpod eval`` and ``cpod report``: register them on the ``cpod`` command with :func:`add_subcommands`.

    cpod eval --scenario t_junction --modes cpod,cpwo,cpw,rule --trials 100 --jobs 2 --seed 0 --out runs/eval
    cpod report runs/eval [--trial 0 --mode cpod]

Wiring (in ``cpod_common/runner/cli.py``): ``eval_cli.add_subcommands(sub)`` in ``build_parser``; the handlers set
``args.handler``, so ``main`` can dispatch with ``args.handler(args)`` for these two commands. Standalone,
for testing: ``python -m cpod_common.runner.eval_cli eval ...``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..planning.planner_config import load_scenario

from ..world import scenarios
from ..command_line import OneLineParser

PROG = "cpod"


def _int(kind: str, lo: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected {kind}, got {v}")
        return v
    parse.__name__ = kind
    return parse


def add_subcommands(subparsers) -> None:
    """Add ``eval`` and ``report`` to the ``cpod`` command's subparsers; each sets ``handler``."""
    from .evaluation import DEFAULT_MODES, PROGRESS_EVERY_S, default_jobs
    from .service_agents import EGO_MODES

    ev = subparsers.add_parser("eval", help="many trials per ego mode, paired by seed: trials.csv, summary.json",
                               description="Run N paired trials of a scenario per ego mode (trial i: seed S+i) "
                                           "and write DIR/trials.csv, DIR/summary.json and DIR/traces/.")
    ev.add_argument("--scenario", default="t_junction", help="a scenario name (see `cpod scenarios`) or a TOML path")
    ev.add_argument("--modes", default=",".join(DEFAULT_MODES),
                    help=f"comma-separated ego modes, of {', '.join(EGO_MODES)}")
    ev.add_argument("--trials", type=_int("a positive number of trials", 1), default=4, help="trials per mode")
    ev.add_argument("--jobs", type=_int("at least 1 job", 1), default=default_jobs(),
                    help="parallel worker processes")
    ev.add_argument("--seed", type=_int("a non-negative integer", 0), default=0, help="trial i uses seed SEED+i")
    ev.add_argument("--distributed", action="store_true",
                    help="run each trial through the real Zenoh services in lockstep (one run id and ports each)")
    ev.add_argument("--out", type=Path, default=None, help="output folder (default runs/eval-<scenario>-s<seed>-n<trials>)")
    ev.add_argument("--no-traces", action="store_true", help="do not write DIR/traces/<mode>-<trial>.json")
    ev.add_argument("--occlusion", default=None, help="the planner's model of what the ego does not see, over the "
                                                      "scenario's [planner] occlusion: paper or hypotheses")
    ev.add_argument("--force", action="store_true",
                    help="an --out folder that is not empty: replace the eval's files there (else it is refused)")
    ev.add_argument("--quiet", action="store_true", help="no progress, no summary table")
    ev.add_argument("--progress-every-s", type=_seconds, default=PROGRESS_EVERY_S,
                    help="when stderr is not a terminal (a log, CI): a progress line this often [s]")
    ev.set_defaults(handler=cmd_eval)

    rep = subparsers.add_parser("report", help="figures (PNG) of a `cpod eval`, `cpod sweep` or `cpod frontier` folder; "
                                               "needs cpod[plots]",
                                description="Draw the paper's Fig. 6 (BOC vs MOC, means with CIs), bytes per mode, "
                                            "safety against progress (hazard clearance vs time to goal) and Fig. 5 "
                                            "(one trial's time series) next to an eval's data; the heat maps of a "
                                            "sweep next to its data; a frontier's safety against bytes.")
    rep.add_argument("dir", type=Path, help="a folder written by `cpod eval`, `cpod sweep` or `cpod frontier`")
    rep.add_argument("--trial", type=_int("a non-negative integer", 0), default=0, help="the trial of Fig. 5")
    rep.add_argument("--mode", default="cpod", help="the mode of Fig. 5")
    rep.set_defaults(handler=cmd_report)


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not 0.0 <= v < math.inf:
        raise argparse.ArgumentTypeError(f"expected a non-negative number of seconds, got {text!r}")
    return v


def _fmt(stat: dict, digits: int = 2, scale: float = 1.0, sign: str = "") -> str:
    """``mean [low, high]`` of a statistic, each divided by ``scale`` (bytes to kB: 1000)."""
    m, (lo, hi) = stat["mean"], stat["ci"]
    if m is None:
        return "n/a"
    if lo is None:
        return f"{m / scale:{sign}.{digits}f}"
    return f"{m / scale:{sign}.{digits}f} [{lo / scale:{sign}.{digits}f}, {hi / scale:{sign}.{digits}f}]"


def _share(stat: dict) -> str:
    """``k/n [low, high]`` of a share of trials, the Wilson interval in the share's own terms."""
    if not stat["n"]:
        return "n/a"
    return f"{stat['k']}/{stat['n']} [{stat['ci'][0]:.2f}, {stat['ci'][1]:.2f}]"


KB = 1000.0  # V2V bytes are shown in kB, in the table and in the paired lines alike


# the columns of the pairs' tables: (metric, label, (digits, scale))
PAIR_SAFETY = (("boc_m", "BOC [m]", (2, 1.0)), ("moc_m", "MOC [m]", (2, 1.0)),
               ("hazard_clearance_m", "hazard clearance [m]", (2, 1.0)), ("hazard_boc_m", "hazard BOC [m]", (2, 1.0)),
               ("ego_collision", "ego collision (share)", (2, 1.0)))
PAIR_PROGRESS = (("time_to_goal_s", "time to goal [s]", (1, 1.0)), ("mean_speed_mps", "mean speed [m/s]", (2, 1.0)),
                 ("distance_m", "distance [m]", (1, 1.0)), ("v2v_bytes", "V2V [kB/trial]", (1, KB)))


def _pct(share) -> str:
    return "" if share is None else f" ({100 * share:.0f}%)"


def print_summary(summary: dict, out: Path) -> None:
    """The per-mode tables (safety and bytes; the hazard and progress), the end reasons and the paired lines."""
    modes = summary["modes"]
    w = max([6] + [len(m) for m in modes])  # "periodic" is wider than the paper's modes
    print(f"{'mode':{w}s} {'n':>4s}  {'BOC [m]':20s} {'MOC [m]':20s} {'collisions':18s} {'ACTIVE share':18s} "
          f"{'V2V [kB/trial]':22s} reached goal")
    for m, e in modes.items():
        print(f"{m:{w}s} {e['trials']:4d}  {_fmt(e['boc_m']):20s} {_fmt(e['moc_m']):20s} {_share(e['collision_share']):18s} "
              f"{_fmt(e['active_share']):18s} {_fmt(e['v2v_bytes'], 1, KB):22s} {e['reached_goal']}/{e['trials']}")
    print(f"{'mode':{w}s} {'n':>4s}  {'hazard clearance [m]':22s} {'hazard BOC [m]':22s} {'time to goal [s]':22s} "
          f"{'mean speed [m/s]':22s} {'distance [m]':22s} ego collisions")
    for m, e in modes.items():
        print(f"{m:{w}s} {e['trials']:4d}  {_fmt(e['hazard_clearance_m']):22s} {_fmt(e['hazard_boc_m']):22s} "
              f"{_fmt(e['time_to_goal_s'], 1):22s} {_fmt(e['mean_speed_mps']):22s} {_fmt(e['distance_m'], 1):22s} "
              f"{_share(e['ego_collision_share'])}")
    print(f"95% intervals: {summary['interval']}")
    for m, e in modes.items():
        others = {why: n for why, n in e["end_reasons"].items() if why != "goal"}
        if others:
            print(f"{m}: {e['reached_goal']} of {e['trials']} trials reached the goal; the others ended by "
                  + ", ".join(f"{why} ({n})" for why, n in others.items()))
    ref = summary["reference"]
    for m, e in summary["paired_vs_reference"].items():
        print(f"{m} - {ref} (paired): BOC {_fmt(e['boc_m'], sign='+')} m, MOC {_fmt(e['moc_m'], sign='+')} m, "
              f"V2V {_fmt(e['v2v_bytes'], 1, KB, '+')} kB/trial")
    pairs = summary.get("pairs", {})
    if pairs:
        print("pairs, first - second paired by trial (the first's mean as a share of the second's):")
        pw = max([10] + [len(name) for name in pairs])
        for columns in (PAIR_SAFETY, PAIR_PROGRESS):
            print(f"{'pair':{pw}s}  " + " ".join(f"{label:28s}" for _, label, _ in columns).rstrip())
            for name, p in pairs.items():
                cells = [f"{_fmt(p['difference'][k], digits, scale, '+')}{_pct(p['share'].get(k))}"
                         for k, _, (digits, scale) in columns]
                print(f"{name:{pw}s}  " + " ".join(f"{c:28s}" for c in cells).rstrip())
    print(f"results: {out / 'trials.csv'}, {out / 'summary.json'}")


def cmd_eval(args) -> int:
    from .evaluation import EvalConfig, EvalError, evaluate, parse_modes
    from .service_agents import AgentUnavailable

    modes = parse_modes(args.modes)
    try:
        name = load_scenario(args.scenario).name
    except scenarios.ScenarioError as e:
        print(f"{PROG}: error: --scenario: {e}", file=sys.stderr)
        return 2
    out = args.out or Path("runs") / f"eval-{name}-s{args.seed}-n{args.trials}"
    cfg = EvalConfig(args.scenario, modes, args.trials, args.seed, args.jobs, args.distributed, out,
                     traces=not args.no_traces, occlusion=args.occlusion, force=args.force)
    try:
        cfg.validate()
    except (EvalError, scenarios.ScenarioError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    try:
        summary = evaluate(cfg, progress=not args.quiet, progress_every_s=args.progress_every_s)
    except (EvalError, AgentUnavailable, scenarios.ScenarioError) as e:
        print(f"{PROG}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"{PROG}: error: interrupted", file=sys.stderr)
        return 130
    if not args.quiet:
        print_summary(summary, out)
    return 0


def cmd_report(args) -> int:
    from .frontier_report import is_frontier, report as frontier_report
    from .report import ReportError, report
    from .sweep_report import is_sweep, report as sweep_report

    try:
        if is_frontier(args.dir):
            paths = frontier_report(args.dir)
        elif is_sweep(args.dir):
            paths = sweep_report(args.dir)
        else:
            paths = report(args.dir, trial=args.trial, mode=args.mode)
    except ReportError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    for p in paths:
        print(p)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog=PROG, description="cpod eval and report (standalone entry, for testing).")
    sub = parser.add_subparsers(dest="command", required=True)
    add_subcommands(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
