"""Tag model: the reference map and dynamics, bounds that bracket the MDP value, and its compiled rollouts."""

import numpy as np
import pytest

from cpod_common.planning.pomdp.model import BatchPOMDP
from cpod_common.planning.pomdp.problems.tag import PATROL_ROLLOUT_CUT, TAG, Tag

from .rollouts import hook_and_generic


def test_map_and_opponent_dynamics():
    model = Tag()
    assert model.num_cells == 29
    assert np.allclose(model.opp_prob.sum(axis=2), 1.0)
    # away from the robot, the opponent stays put with probability 0.2 (plus wall bounces)
    assert np.all(model.opp_prob[:, np.arange(29), np.arange(29)] >= 0.2 - 1e-12)


def test_bounds_bracket_the_fully_observable_value():
    model = Tag(rollout_cut=PATROL_ROLLOUT_CUT)
    mdp = model.mdp_value.ravel()
    states = np.column_stack(np.divmod(np.arange(29 * 29), 29))
    assert np.all(model.upper_bound(states) >= mdp - 1e-9)  # shortest path ignores the escape
    assert np.all(model.tail_value(states) <= mdp + 1e-9)  # an observation-only policy
    assert model.tail_value(states).mean() > -1.0 / (1.0 - model.discount) + 5.0  # far above trivial
    assert model.max_rollout_steps == PATROL_ROLLOUT_CUT


def test_by_default_rollouts_run_to_the_depth_and_end_on_the_trivial_bound():
    model = Tag()  # the reference's
    states = np.column_stack(np.divmod(np.arange(29 * 29), 29))
    assert model.max_rollout_steps is None
    assert np.all(model.tail_value(states) == -1.0 / (1.0 - model.discount))


@pytest.mark.parametrize("cut", [None, PATROL_ROLLOUT_CUT])
@pytest.mark.parametrize("depth", [0, 84, 90])
def test_the_compiled_rollout_equals_the_solvers_generic_rollout(cut, depth):
    """Values and first actions to the last bit, tags (terminal stops) and observation splits included; at
    depth 90 no step is left and the tail closes every rollout at once."""
    model = Tag(rollout_cut=cut)
    rng = np.random.default_rng(4)
    states = rng.integers(0, 29, (300, 2))
    states[:40, 1] = states[:40, 0]  # robot on the opponent: its group's mode may tag at once
    hook, generic = hook_and_generic(model, states, depth)
    np.testing.assert_array_equal(hook[0], generic[0])
    np.testing.assert_array_equal(hook[1], generic[1])
    if depth == 0:
        assert (hook[1] == TAG).any() and (hook[1] != TAG).any()
        assert len(np.unique(hook[0])) > 10  # the rollouts went different ways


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
