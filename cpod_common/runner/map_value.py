"""``python -m cpod_common.runner.map_value``: what the IOV's map is worth to cpod's model at every decision of
in-process trials (``cpod_common.planning.map_value``), beside its price -R_comm.

    python -m cpod_common.runner.map_value --scenario single_lane --seeds 0-4 --trials 400

Per decision: its time, its action, and the map's value (R_comm = 0) at the decision's own trial budget and at
``--trials``; per trial, the largest of the latter and when it came. The trial itself runs as ``cpod eval``'s
cpod mode does (same seed, same decisions): the value is searched beside it, never in its place.
"""

from __future__ import annotations

import argparse
import sys

from ..command_line import OneLineParser
from ..planning.map_value import value_of_the_map
from ..planning.planner_config import PlannerConfig
from ..world import scenarios
from .eval_cli import _int
from .evaluation import EvalError, check_occlusion, with_occlusion
from .service_agents import make_agents
from .simulation import Simulation


def seed_range(text: str) -> range:
    """``"0-4"`` or ``"7"``: the seeds, inclusive (an argparse ``type=``; a bad text is named)."""
    lo, _, hi = text.partition("-")
    try:
        first, last = int(lo), int(hi or lo)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or N-M, got {text!r}") from None
    if last < first:
        raise argparse.ArgumentTypeError(f"{text!r} is empty")
    return range(first, last + 1)


def trial_values(scenario: "scenarios.Scenario", seed: int, trials: int):
    """Per cpod decision of one trial: (t, a_acc, a_cpod, value at its own budget, value at ``trials``)."""
    drawn = scenario.draw(seed)
    agents = make_agents(scenario, drawn, "cpod", seed)  # as cpod eval's in-process trials
    ego = agents[scenario.ego.id]
    rows = []

    def on_tick(sim, controls):
        d = ego.last_decision
        if d is None or d.tick != sim.world.tick - 1:
            return
        if ego.last_search.model.pinned is not None:  # no IOV to ask: on-board perception only
            rows.append((d.t, d.a_acc, d.a_cpod, None, None))
        else:
            rows.append((d.t, d.a_acc, d.a_cpod, value_of_the_map(ego.last_search),
                         value_of_the_map(ego.last_search, trials)))

    Simulation(scenario, seed, agents=agents, trial=drawn).run(on_tick)
    return rows


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m cpod_common.runner.map_value", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="single_lane", help="a scenario name or a TOML path")
    p.add_argument("--seeds", type=seed_range, default=range(1), help="N or N-M, inclusive (default: 0)")
    p.add_argument("--trials", type=_int("a positive number of trials", 1), default=400,
                   help="the larger search's trial budget")
    p.add_argument("--occlusion", default=None, help="paper or hypotheses, over the scenario's [planner] occlusion")
    args = p.parse_args(argv)
    try:
        scenario = scenarios.load(args.scenario)
        if args.occlusion is not None:
            check_occlusion(args.occlusion)
            scenario = with_occlusion(scenario, args.occlusion)
        price = -PlannerConfig.from_table(scenario.planner).model.r_comm
    except (ValueError, OSError, EvalError) as e:
        p.error(str(e))  # one line, exit 2
    print(f"{scenario.name}: the IOV's map's value to the model (R_comm = 0), against its price {price:g}")
    for seed in args.seeds:
        rows = trial_values(scenario, seed, args.trials)
        for t, acc, cpod, own, more in rows:
            value = ("no IOV to ask" if own is None
                     else f"value {own:+.3f} (own budget) {more:+.3f} ({args.trials} trials)")
            print(f"seed {seed} t={t:5.1f} {acc:<10} {cpod:<8} {value}")
        valued = [r for r in rows if r[4] is not None]
        if not valued:
            print(f"seed {seed}: no decision had an IOV to ask")
            continue
        t, *_, best = max(valued, key=lambda r: r[4])
        print(f"seed {seed}: largest {best:+.3f} at t={t:.1f} s; {sum(r[4] > price for r in valued)} of "
              f"{len(valued)} decisions with an IOV above the price ({len(rows)} decisions)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
