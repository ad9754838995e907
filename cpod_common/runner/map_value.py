"""``python -m cpod_common.runner.map_value``: what the IOV's map is worth to cpod's model at every decision of
in-process trials (``cpod_common.planning.map_value.value_of_information``), beside its price -R_comm.

    python -m cpod_common.runner.map_value --scenario single_lane --seeds 0-4 --trials 400 --search-seeds 6

Per decision: its time, its action, the map's value (R_comm = 0; the mean over the search seeds of the ACTIVE
root's lower bound less the DEACTIVE one's, each search with ``--trials`` trials on its own root group) with its
standard error, each seed's value, the price, and ``ABOVE`` where the mean exceeds the price by more than two
standard errors. Per trial: the largest mean and when it came, how many decisions were above, and the seconds a
decision's estimate took. The trial itself runs as ``cpod eval``'s cpod mode does (same seed, same decisions): the
value is searched beside it, never in its place.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import NamedTuple

from ..command_line import OneLineParser
from ..planning.map_value import MapValue, value_of_information
from ..planning.planner_config import PlannerConfig
from ..world import scenarios
from .eval_cli import _int
from .evaluation import EvalError, check_occlusion, with_occlusion
from .service_agents import make_agents
from .simulation import Simulation


class DecisionValue(NamedTuple):
    """One cpod decision of a trial and the map's value at it (None: a pinned model, no IOV to ask)."""
    t: float
    a_acc: str
    a_cpod: str
    value: MapValue | None
    seconds: float  # what the value's searches took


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


def above_price(value: MapValue, price: float) -> bool:
    """The mean exceeds the price by more than two standard errors."""
    return value.mean - price > 2.0 * value.se


def trial_values(scenario: "scenarios.Scenario", seed: int, trials: int, search_seeds: int) -> list[DecisionValue]:
    """Per cpod decision of one trial, the map's value from ``search_seeds`` search seeds of ``trials`` trials."""
    drawn = scenario.draw(seed)
    agents = make_agents(scenario, drawn, "cpod", seed)  # as cpod eval's in-process trials
    ego = agents[scenario.ego.id]
    rows = []

    def on_tick(sim, controls):
        d = ego.last_decision
        if d is None or d.tick != sim.world.tick - 1:
            return
        if ego.last_search.model.pinned is not None:  # no IOV to ask: on-board perception only
            rows.append(DecisionValue(d.t, d.a_acc, d.a_cpod, None, 0.0))
            return
        start = time.perf_counter()
        value = value_of_information(ego.last_search, trials, search_seeds)
        rows.append(DecisionValue(d.t, d.a_acc, d.a_cpod, value, time.perf_counter() - start))

    Simulation(scenario, seed, agents=agents, trial=drawn).run(on_tick)
    return rows


def decision_line(seed: int, row: DecisionValue, price: float) -> str:
    head = f"seed {seed} t={row.t:5.1f} {row.a_acc:<10} {row.a_cpod:<8}"
    v = row.value
    if v is None:
        return f"{head} no IOV to ask"
    seeds = " ".join(f"{d:+.3f}" for d in v.differences)
    flag = "  ABOVE" if above_price(v, price) else ""
    return f"{head} value {v.mean:+.3f} ± {v.se:.3f} (seeds {seeds}) price {price:g}{flag}"


def trial_line(seed: int, rows: list[DecisionValue], price: float) -> str:
    valued = [r for r in rows if r.value is not None]
    if not valued:
        return f"seed {seed}: no decision had an IOV to ask ({len(rows)} decisions)"
    best = max(valued, key=lambda r: r.value.mean)
    above = sum(above_price(r.value, price) for r in valued)
    seconds = sum(r.seconds for r in valued) / len(valued)
    return (f"seed {seed}: largest {best.value.mean:+.3f} ± {best.value.se:.3f} at t={best.t:.1f} s; {above} of "
            f"{len(valued)} decisions with an IOV above the price by 2 SE ({len(rows)} decisions); "
            f"{seconds:.2f} s a decision")


def main(argv: list[str] | None = None) -> int:
    p = OneLineParser(prog="python -m cpod_common.runner.map_value", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="single_lane", help="a scenario name or a TOML path")
    p.add_argument("--seeds", type=seed_range, default=range(1), help="N or N-M, inclusive (default: 0)")
    p.add_argument("--trials", type=_int("a positive number of trials", 1), default=400,
                   help="each search's trial budget")
    p.add_argument("--search-seeds", type=_int("a number of search seeds of at least 2", 2), default=6,
                   help="search seeds a decision's value is averaged over (its standard error needs two)")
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
    print(f"{scenario.name}: the IOV's map's value to the model (R_comm = 0, root lower bounds, {args.trials} "
          f"trials a search, {args.search_seeds} search seeds), against its price {price:g}")
    for seed in args.seeds:
        rows = trial_values(scenario, seed, args.trials, args.search_seeds)
        for row in rows:
            print(decision_line(seed, row, price))
        print(trial_line(seed, rows, price))
    return 0


if __name__ == "__main__":
    sys.exit(main())
