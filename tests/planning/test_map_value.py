"""The map's value to the model (cpod_common.planning.map_value): above its price where the search buys the IOV's
map, nothing where the map cannot show what matters, and no value for a model that does not decide to share."""

import numpy as np
import pytest

from cpod_common.planning.cpod_model import CpodConfig, CpodModel
from cpod_common.planning.map_value import SearchInputs, value_of_the_map
from cpod_common.planning.pomdp.despot import DespotConfig
from tests.planning.test_occlusion_hypotheses import crossing, model  # noqa: F401  (the blind crossing fixture)


def search_of(m, k=100, trials=40, seed=0):
    config = DespotConfig(num_scenarios=k, search_depth=20, max_trials=trials, max_policy_sim_len=20, seed=seed)
    return SearchInputs(m, m.initial_particles(k, np.random.default_rng(seed + 1)), None, config)


def test_the_map_is_worth_more_than_its_price_where_the_search_buys_it(crossing):
    price = -CpodConfig().r_comm
    assert value_of_the_map(search_of(model(crossing, 105.0, 130.0))) > price  # 20-45 m from the crossing
    # 130-150 m away, the main-road vehicle cannot reach the crossing in the horizon: the map shows nothing
    assert value_of_the_map(search_of(model(crossing, 0.0, 20.0))) == pytest.approx(0.0, abs=1e-6)


def test_a_larger_budget_is_searched_on_the_same_particles(crossing):
    search = search_of(model(crossing, 105.0, 130.0))
    assert value_of_the_map(search, trials=40) == value_of_the_map(search)  # the decision's own budget is 40
    assert value_of_the_map(search, trials=200) > -CpodConfig().r_comm


def test_a_pinned_model_has_no_map_to_value(crossing):
    m = model(crossing, 105.0, 130.0)
    pinned = CpodModel(m.ctx, m.tables, m.cfg, m.discount, pinned_cpod=1)
    with pytest.raises(ValueError, match="pinned"):
        value_of_the_map(search_of(pinned))


def test_nothing_left_to_decide_is_worth_nothing(crossing):
    goal = crossing[2]
    search = search_of(model(crossing, 105.0, 130.0, ego_s=goal - 3.0))  # a step from its goal: bounds meet at once
    assert value_of_the_map(search) == 0.0
