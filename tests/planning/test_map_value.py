"""The map's value to the model (cpod_common.planning.map_value.value_of_information): free information is worth
at least nothing within its error at real decisions, well above its price just before a hazard only the IOV can
see, exactly nothing where nothing is left to decide, and no value for a model that does not decide to share."""

import dataclasses
import functools
import math

import numpy as np
import pytest

from cpod_common.planning.cpod_model import CpodConfig, CpodModel
from cpod_common.planning.map_value import MapValue, SearchInputs, search_config, value_of_information
from cpod_common.planning.pomdp.despot import DespotConfig
from cpod_common.runner.service_agents import make_agents
from cpod_common.runner.simulation import Simulation
from cpod_common.world import scenarios
from tests.planning.test_occlusion_hypotheses import crossing, model  # noqa: F401  (the blind crossing fixture)

PRICE = -CpodConfig().r_comm
# Decisions of real trials (development seeds) where the former estimate (one search whose two root groups took
# turns) read lowest: t_junction seed 0 -0.24, -0.59, -0.03; cut_out seed 2 -4.94, -0.01, -0.06
REAL_DECISIONS = [("t_junction", 0, 6.0), ("t_junction", 0, 6.5), ("t_junction", 0, 7.5),
                  ("cut_out", 2, 3.5), ("cut_out", 2, 4.0), ("cut_out", 2, 4.5)]


@functools.lru_cache(maxsize=None)
def searches_of(name: str, seed: int, until_s: float) -> dict:
    """The cpod decisions' search inputs of a trial as ``cpod eval`` runs it, up to ``until_s``, by time."""
    sc = scenarios.load(name)
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, max_time=until_s + 0.1))
    drawn = sc.draw(seed)
    agents = make_agents(sc, drawn, "cpod", seed)
    ego = agents[sc.ego.id]
    got = {}

    def on_tick(sim, controls):
        d = ego.last_decision
        if d is not None and d.tick == sim.world.tick - 1:
            got[round(d.t, 1)] = ego.last_search

    Simulation(sc, seed, agents=agents, trial=drawn).run(on_tick)
    return got


def search_at(name: str, seed: int, t: float) -> SearchInputs:
    until = max(u for n, s, u in REAL_DECISIONS if (n, s) == (name, seed))
    return searches_of(name, seed, until)[t]


def search_of(m, k=100, trials=40, seed=0):
    config = DespotConfig(num_scenarios=k, search_depth=20, max_trials=trials, max_policy_sim_len=20, seed=seed)
    return SearchInputs(m, m.initial_particles(k, np.random.default_rng(seed + 1)), None, config)


def test_just_before_a_hazard_only_the_iov_sees_the_map_is_worth_well_over_its_price(crossing):
    # the ego 28 m before the blind crossing at 10 m/s; a main-road car 30-55 m west of it, there or not (half
    # the particles): only the IOV, past the crossing, can see it
    v = value_of_information(search_of(model(crossing, 95.0, 120.0)), trials=400, seeds=6)
    assert v.mean - 2.0 * v.se > PRICE, v
    assert v.bound == "lower" and v.trials == 400 and len(v.differences) == 6


def test_where_nothing_is_left_to_decide_the_map_is_worth_nothing(crossing):
    goal = crossing[2]
    # a step from its goal: the root's bounds meet before any trial
    near_goal = value_of_information(search_of(model(crossing, 105.0, 130.0, ego_s=goal - 3.0)), trials=400, seeds=3)
    assert near_goal.differences == (0.0, 0.0, 0.0) and near_goal.se == 0.0
    # 130-150 m away, the main-road car cannot reach the crossing before the ego has cleared it: the map shows
    # nothing that changes what the ego does
    far = value_of_information(search_of(model(crossing, 0.0, 20.0)), trials=400, seeds=3)
    assert max(abs(d) for d in far.differences) < 1e-6


def test_the_seeds_are_the_decision_s_own_and_those_after_it_and_the_same_inputs_give_the_same_value(crossing):
    search = search_of(model(crossing, 95.0, 120.0), seed=7)
    v = value_of_information(search, trials=60, seeds=3)
    assert v.seeds == (7, 8, 9)
    assert value_of_information(search, trials=60, seeds=[7, 8, 9]) == v
    assert value_of_information(search, seeds=2).trials == 40  # the decision's own budget


def test_the_mean_and_its_standard_error():
    v = MapValue(seeds=(0, 1, 2), active=(3.0, 2.0, 4.0), deactive=(2.0, 2.0, 2.0), trials=10)
    assert v.differences == (1.0, 0.0, 2.0) and v.mean == 1.0 and v.se == pytest.approx(1.0 / math.sqrt(3.0))
    assert math.isnan(MapValue((0,), (1.0,), (0.0,), 10).se)  # one seed: no spread to measure


@pytest.mark.parametrize("name, seed, t", REAL_DECISIONS)
def test_free_information_is_worth_at_least_nothing_within_its_error_at_real_decisions(name, seed, t):
    v = value_of_information(search_at(name, seed, t), trials=400, seeds=6)
    assert v.mean + 3.0 * v.se >= 0.0, v


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="the ACTIVE tree's lower bound stays at its rollouts in most of its observation branches: "
                   "the trials after the first go down one branch whose gap never closes")
def test_known_bias_the_single_lane_s_early_decision_reads_below_nothing():
    """Single lane, seed 1, t = 1.5 s: -0.33 +- 0.02 at 400 trials (the same at 1600). DEACTIVE's one observation
    branch holds 98% of the weight and its first trial improves it; ACTIVE splits the scenarios by what the IOV
    sees, and its trials all go to the branch with a stopped car ahead (12% of the weight), whose upper bound
    (the ego alone) never comes down. When the search explores ACTIVE's other branches, this passes."""
    v = value_of_information(searches_of("single_lane", 1, 1.5)[1.5], trials=400, seeds=6)
    assert v.mean + 3.0 * v.se >= 0.0, v


def test_a_pinned_model_has_no_map_to_value(crossing):
    m = model(crossing, 105.0, 130.0)
    pinned = CpodModel(m.ctx, m.tables, m.cfg, m.discount, pinned_cpod=1)
    with pytest.raises(ValueError, match="pinned"):
        value_of_information(search_of(pinned))
    with pytest.raises(ValueError, match="seeds must be a positive number"):
        value_of_information(search_of(m), seeds=0)


def test_more_trials_get_the_same_rollout_work_a_trial():
    """The decision's rollout-work budget would end a search of many trials where the decision's own ends: it is
    scaled with the trials, so that ``trials`` means more search (and left alone at the decision's own budget)."""
    own = DespotConfig(max_trials=40, max_rollout_work=150_000, seed=3)
    assert search_config(own, None, 7) == dataclasses.replace(own, seed=7)
    assert search_config(own, 40, 7).max_rollout_work == 150_000
    more = search_config(own, 400, 7)
    assert (more.max_trials, more.max_rollout_work, more.seed) == (400, 1_500_000, 7)
    assert search_config(own, 4, 0).max_rollout_work == 15_000
    unbounded = dataclasses.replace(own, max_rollout_work=None)
    assert search_config(unbounded, 400, 0).max_rollout_work is None
