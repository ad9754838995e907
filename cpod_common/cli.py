"""The ``cpod`` console command.

    cpod scenarios                       list the scenarios available by name
    cpod run --scenario t_junction       run one trial and write DIR/results.json

``cpod run`` runs the in-process lockstep world; every vehicle, the ego included, is on the driver model
until the ego's planner and the distributed services land.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from . import scenarios
from .simulation import Simulation


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {v}")
    return v


def _finite_or_null(d: dict) -> dict:
    """JSON has no NaN: a metric that is undefined for the run (say, no time to goal) is written as null."""
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in d.items()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cpod", description="Cooperative perception on demand.")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="list the scenarios available by name")
    run = sub.add_parser("run", help="run one trial of a scenario")
    run.add_argument("--scenario", default="t_junction", help="a scenario name (see `cpod scenarios`) or a TOML path")
    run.add_argument("--seed", type=_nonneg_int, default=0, help="selects the trial and seeds all noise")
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/<scenario>-<seed>-<time>)")
    run.add_argument("--quiet", action="store_true", help="print only the summary")
    return parser


def cmd_scenarios(_args) -> int:
    for name, path in sorted(scenarios.available().items()):
        sc = scenarios.load(path)
        print(f"{name:14s} {sc.description}  ({path})")
    return 0


def cmd_run(args) -> int:
    scenario = scenarios.load(args.scenario)
    sim = Simulation(scenario, args.seed)
    per_second = round(1.0 / scenario.sim.dt)
    ids = sim.world.ids
    if not args.quiet:
        print(f"scenario {scenario.name}, seed {args.seed}: in-process lockstep world, every vehicle on the driver model")
        print("   t[s]  " + "  ".join(f"{v:>16s}" for v in ids) + "   ego-iov gap[m]")

    def report(s: Simulation, _controls):
        w = s.world
        if not args.quiet and w.tick % per_second == 0:
            cells = "  ".join(f"s={w.s[v]:6.1f} v={w.states[v].speed:4.1f}" for v in ids)
            gap = w.clearance(s.ego, s.iov) if s.iov else math.nan
            print(f"  {w.t:5.1f}  {cells}   {gap:6.1f}")

    wall = time.perf_counter()
    result = sim.run(report)
    wall = time.perf_counter() - wall
    out = args.out or Path("runs") / f"{scenario.name}-{args.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    summary = {**result.as_dict(), "engine": "in-process", "ego_agent": "driver_model", "wall_s": round(wall, 3)}
    (out / "results.json").write_text(json.dumps(_finite_or_null(summary), indent=2) + "\n")
    print(f"summary: {result.ticks} ticks ({result.ticks * scenario.sim.dt:.1f} s simulated in {wall:.2f} s wall), "
          f"collisions {summary['collisions']}, MOC {summary['moc_m']:.2f} m, BOC {summary['boc_m']:.2f} m, "
          f"time to goal {summary['time_to_goal_s']:.1f} s")
    print(f"results: {out / 'results.json'}")
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return {"scenarios": cmd_scenarios, "run": cmd_run}[args.command](args)
    except scenarios.ScenarioError as e:
        print(f"cpod: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
