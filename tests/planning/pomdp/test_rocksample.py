"""RockSample model sanity and closed-loop DESPOT far above a random policy."""

import numpy as np
import pytest

from benchmarks.despot import run_episode
from cpod_common.planning.pomdp.despot import DespotConfig
from cpod_common.planning.pomdp.model import BatchPOMDP
from cpod_common.planning.pomdp.problems.rocksample import EAST, LAYOUTS, RockSample


def test_reference_layout_and_bounds():
    model = RockSample(7, 8)
    assert model.start_cell == 3 * 7 + 0
    assert [tuple(r) for r in model.rock_xy] == list(LAYOUTS[(7, 8)][1])
    # all states: MDP upper bound >= "move east" lower bound, and all rocks good is the best case
    cells, masks = np.meshgrid(np.arange(49), np.arange(256), indexing="ij")
    states = np.column_stack([cells.ravel(), masks.ravel()])
    lb, acts = model.lower_bound(states)
    assert np.all(model.upper_bound(states) >= lb - 1e-12) and np.all(acts == EAST)
    start = np.array([[model.start_cell, 255], [model.start_cell, 0]])
    ub = model.upper_bound(start)
    assert ub[0] > ub[1]
    assert ub[1] == pytest.approx(lb[1])  # with no good rock the MDP just drives east


def test_mixed_step_matches_per_action_step():
    model = RockSample(5, 5)
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.integers(0, 25, 200), rng.integers(0, 32, 200)])
    actions = rng.integers(0, model.num_actions, 200)
    u = rng.random(200)
    mixed = model.step_mixed(states, actions, u)
    for a in range(model.num_actions):
        sel = actions == a
        single = BatchPOMDP.step_mixed(model, states[sel], np.full(sel.sum(), a), u[sel])
        for x, y in zip(mixed, single):
            assert np.array_equal(x[sel], y)


def random_policy_return(model, seed, max_steps=90):
    rng = np.random.default_rng(seed)
    state = model.sample_initial_state(rng)[None, :]
    total = 0.0
    for t in range(max_steps):
        state, r, _, term = model.step(state, int(rng.integers(model.num_actions)), rng.random(1))
        total += model.discount**t * r[0]
        if term[0]:
            break
    return total


def test_despot_beats_random_policy():
    model = RockSample(5, 5)
    config = DespotConfig(num_scenarios=200, max_trials=15)
    despot = [run_episode(model, config, seed, 40)["discounted"] for seed in range(3)]
    random = [random_policy_return(model, seed) for seed in range(30)]
    assert min(despot) > 0.0  # never crashes into walls or samples bad rocks on balance
    assert np.mean(despot) > np.mean(random) + 20.0
