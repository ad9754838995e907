"""The solver's budgets: the reference's CPU-time rule for the trial loop, and the figures a search reports."""

import numpy as np
import pytest

from cpod_common.planning.pomdp.belief import ParticleBelief
from cpod_common.planning.pomdp.despot import Despot, DespotConfig
from cpod_common.planning.pomdp.problems.rocksample import RockSample


def test_an_unknown_budget_clock_is_refused():
    with pytest.raises(ValueError, match="budget_clock"):
        Despot(RockSample(4, 4), DespotConfig(budget_clock="cpu"))


@pytest.mark.parametrize("clock", ["trial_cpu", "wall"])
def test_a_time_budget_stops_by_its_rule_and_reports_its_clocks(clock):
    model = RockSample(7, 8)
    belief = ParticleBelief.from_model(model, np.random.default_rng(0))
    budget = 0.05
    result = Despot(model, DespotConfig(time_per_move=budget, budget_clock=clock)).search(belief)
    n, cpu = result.trials, result.extra["trial_cpu_seconds"]
    assert n >= 1 and 0 < cpu <= result.cpu_time
    assert 0 < result.extra["trial_seconds"] <= result.wall_time
    if result.root_upper - result.root_lower > 1e-6 and clock == "trial_cpu":
        # the reference's ConstructTree: stop once the next trial is predicted to overrun
        assert cpu * (n + 1) / n >= budget
