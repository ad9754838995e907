"""Tag model: the reference map and dynamics, and bounds that bracket the MDP value."""

import numpy as np

from cpod_common.pomdp.model import BatchPOMDP
from cpod_common.pomdp.problems.tag import TAG, Tag


def test_map_and_opponent_dynamics():
    model = Tag()
    assert model.num_cells == 29
    assert np.allclose(model.opp_prob.sum(axis=2), 1.0)
    # away from the robot, the opponent stays put with probability 0.2 (plus wall bounces)
    assert np.all(model.opp_prob[:, np.arange(29), np.arange(29)] >= 0.2 - 1e-12)


def test_bounds_bracket_the_fully_observable_value():
    model = Tag()
    mdp = model.mdp_value.ravel()
    states = np.column_stack(np.divmod(np.arange(29 * 29), 29))
    assert np.all(model.upper_bound(states) >= mdp - 1e-9)  # shortest path ignores the escape
    assert np.all(model.tail_value(states) <= mdp + 1e-9)  # an observation-only policy
    assert model.tail_value(states).mean() > -1.0 / (1.0 - model.discount) + 5.0  # far above trivial


def test_vectorised_mixed_step_matches_generic():
    model = Tag()
    rng = np.random.default_rng(0)
    states = rng.integers(0, 29, (300, 2))
    states[:50, 1] = states[:50, 0]  # some on the opponent, to exercise a successful tag
    actions = rng.integers(0, 5, 300)
    actions[:25] = TAG
    u = rng.random(300)
    fast = model.step_mixed(states, actions, u)
    generic = BatchPOMDP.step_mixed(model, states, actions, u)
    for x, y in zip(fast, generic):
        assert np.array_equal(x, y)
    assert fast.terminal[:25].all() and (fast.rewards[:25] == 10).all()
