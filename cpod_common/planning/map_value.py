"""What the IOV's map is worth to the model at one decision: the value of information that DESPOT weighs against
R_comm.

``value_of_information`` searches the decision's own particles with R_comm = 0 twice per search seed: once with
the root restricted to the three ACTIVE actions, once to the three DEACTIVE ones (every trial spent on that
choice; deeper nodes choose freely), and takes the difference of the two roots' lower bounds, over several search
seeds (the scenarios' random streams), with its standard error. Free information is worth at least nothing, so the
mean is >= 0 up to its error; it is above the price ``-r_comm`` where the map shows what changes the decisions
that follow. ``python -m cpod_common.runner.map_value`` prints it at every decision of a trial.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .cpod_model import ACTIVE, DEACTIVE, CpodModel, action_of
from .pomdp.despot import Despot, DespotConfig

BOUND = "lower"  # which of the root's bounds value_of_information compares (see its docstring)


class SearchInputs(NamedTuple):
    """What one decision's search started from (``EgoAgent.last_search``)."""
    model: CpodModel
    particles: np.ndarray
    weights: np.ndarray | None
    config: DespotConfig


@dataclasses.dataclass(frozen=True)
class MapValue:
    """The map's value at one decision: per search seed, the ACTIVE and the DEACTIVE root's value (discounted
    reward, R_comm = 0) and their difference; over the seeds, the difference's mean and standard error."""
    seeds: tuple[int, ...]
    active: tuple[float, ...]
    deactive: tuple[float, ...]
    trials: int | None  # each search's budget (None: the decision's wall-time budget)
    bound: str = BOUND

    @property
    def differences(self) -> tuple[float, ...]:
        return tuple(a - d for a, d in zip(self.active, self.deactive))

    @property
    def mean(self) -> float:
        return float(np.mean(self.differences))

    @property
    def se(self) -> float:
        """Standard error of the mean over the search seeds (nan with one seed)."""
        n = len(self.seeds)
        return float(np.std(self.differences, ddof=1) / math.sqrt(n)) if n > 1 else math.nan


def search_config(config: DespotConfig, trials: int | None, seed: int) -> DespotConfig:
    """The decision's search configuration with ``trials`` trials (None: its own) and ``seed``; its rollout-work
    budget scaled by ``trials`` over its own trial budget, the same work a trial, so that more trials search
    more (unscaled, the decision's 150,000 particle-steps would end a search of many more trials early)."""
    budget = config.max_trials if trials is None else trials
    work = config.max_rollout_work
    if work is not None and config.max_trials and budget != config.max_trials:
        work = max(1, round(work * budget / config.max_trials))
    return dataclasses.replace(config, max_trials=budget, max_rollout_work=work, seed=seed)


def value_of_information(search: SearchInputs, trials: int | None = None, seeds: int | Sequence[int] = 6
                         ) -> MapValue:
    """The IOV's map's value to the model at one decision: the best ACTIVE root action's value less the best
    DEACTIVE one's, R_comm = 0, each from a search of the decision's own particles whose root may only take
    that group of actions (``Despot(root_actions=...)``: all ``trials`` on it, else the decision's own budget;
    below the root every action is free). Its rollout-work budget (``max_rollout_work``) is the decision's,
    scaled by ``trials`` over the decision's own trial budget, so that more trials are more search.

    ``seeds``: the search seeds (``DespotConfig.seed``, which draws the scenarios' random streams), or their
    number N: the decision's own seed and the N - 1 after it. Both searches of a seed share its streams, so
    their difference has what the streams do to both taken out (common random numbers); what is left, the
    search's noise, is the spread over the seeds, reported as the mean's standard error.

    The bound is the lower one (``MapValue.bound``): a root's lower bound is the value, on its scenarios, of the
    best policy the tree has found (the tree's actions, the default policy below its leaves), so the difference
    is what a policy that buys the map earns over one that does not. The upper bound is an optimistic heuristic
    (what is left unexplored, not what is earned), and the mean of the two is neither. Each lower bound falls
    short of the best policy by what its search has not found, so the difference is unbiased only where both
    searches find as much; the ACTIVE tree branches on more observations and is the one left shorter, by tenths
    at many single-lane decisions and at times by several units, which the standard error does not measure
    (docs/occlusion.md).

    Not counted: the decision's own R_intention and R_TTC (``CpodModel.decision_reward``; none under
    occlusion "hypotheses"): this is what the tree finds the map worth. Where the root's bounds meet before
    any trial (nothing is left to decide) every seed gives 0. A pinned model (cpwo, cpw, rule, or cpod with
    no IOV to ask) decides no sharing: an error."""
    m = search.model
    if m.pinned is not None:
        raise ValueError("value_of_information: the model's a_cpod is pinned, so the search never weighs the map")
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ValueError(f"value_of_information: seeds must be a positive number or a list, not {seeds}")
        seeds = [search.config.seed + i for i in range(int(seeds))]
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("value_of_information: no search seed")
    free = CpodModel(m.ctx, m.tables, dataclasses.replace(m.cfg, r_comm=0.0), m.discount, pinned_cpod=None)
    active, deactive = [], []
    for seed in seeds:
        config = search_config(search.config, trials, seed)
        values = []
        for cpod in (ACTIVE, DEACTIVE):
            solver = Despot(free, config, root_actions=[action_of(cpod, a) for a in range(3)])
            result = solver.search_particles(search.particles, search.weights)
            if result.extra["initial_upper"] - result.extra["initial_lower"] <= 1e-6:
                values.append(result.extra["initial_lower"])  # nothing left to decide: the same for either group
            else:
                values.append(max(q.lower for q in solver.root.children))  # the group's best (the others: -inf)
        active.append(values[0])
        deactive.append(values[1])
    return MapValue(seeds, tuple(active), tuple(deactive), config.max_trials)
