"""Root bounds bracket the exact optimal value of a tiny POMDP solvable by hand."""

import numpy as np
import pytest

from cpod_common.planning.pomdp.despot import Despot, DespotConfig
from cpod_common.planning.pomdp.model import BatchPOMDP, StepResult

OPEN_LEFT, OPEN_RIGHT, PEEK = 0, 1, 2


class PeekOrOpen(BatchPOMDP):
    """Treasure behind door 0 or 1 (1/2 each).  Peek: -1, reveals the door exactly.
    Open: +10 for the treasure door, -100 otherwise; ends the episode.  The
    episode also ends after the second step.  Hand solution from the uniform
    belief: peek, then open the revealed door: V* = -1 + gamma * 10."""

    horizon = 2

    def __init__(self, discount=0.95):
        self.num_actions, self.discount, self.state_dim, self.state_dtype = 3, discount, 2, np.int64

    def step(self, states, action, random_numbers):
        side, t = states[:, 0], states[:, 1]
        n = len(states)
        nxt = np.column_stack([side, t + 1])
        if action == PEEK:
            return StepResult(nxt, np.full(n, -1.0), side.copy(), t + 1 >= self.horizon)
        reward = np.where(side == action, 10.0, -100.0)
        return StepResult(nxt, reward, np.full(n, 2, dtype=np.int64), np.ones(n, dtype=bool))

    def observation_likelihood(self, next_states, action, obs_key):
        return (next_states[:, 0] == obs_key).astype(float) if action == PEEK else np.ones(len(next_states))

    def upper_bound(self, states):
        return np.full(len(states), 10.0)  # no return exceeds one treasure

    def default_action(self, states, groups, weights):
        return np.full(len(states), PEEK, dtype=np.int64)  # rollouts: peek until the end

    def tail_value(self, states):
        return np.full(len(states), -1.0 / (1.0 - self.discount))

    def initial_belief(self, rng):
        return np.array([[0, 0], [1, 0]], dtype=np.int64), np.array([0.5, 0.5])

    def sample_initial_state(self, rng):
        return np.array([rng.integers(2), 0], dtype=np.int64)


def exact_value(model):
    return -1.0 + model.discount * 10.0


@pytest.mark.parametrize("trials", [0, 1, 3, 200])
def test_root_bounds_bracket_exact_value(trials):
    model = PeekOrOpen()
    states, weights = model.initial_belief(None)
    solver = Despot(model, DespotConfig(num_scenarios=500, max_trials=trials, seed=7))
    # equal weights: systematic sampling puts exactly 250 scenarios behind each door
    from cpod_common.planning.pomdp.belief import ParticleBelief

    result = solver.search(ParticleBelief(model, states, weights))
    assert np.bincount(solver.root.states[:, 0]).tolist() == [250, 250]
    assert result.root_lower <= exact_value(model) + 1e-9 <= result.root_upper + 2e-9
    if trials == 0:  # initial bounds: rollout of "peek" (-1 - gamma) and the trivial upper bound
        assert result.root_lower == pytest.approx(-1.0 - model.discount)
        assert result.root_upper == pytest.approx(10.0)
    if trials >= 200:  # the search closes the gap onto the exact value and peeks first
        assert result.root_lower == pytest.approx(exact_value(model))
        assert result.root_upper == pytest.approx(exact_value(model))
        assert result.action == PEEK


def test_regularisation_prefers_the_default_policy():
    """With a pruning constant larger than any gain the root collapses to its default move."""
    model = PeekOrOpen()
    states, weights = model.initial_belief(None)
    from cpod_common.planning.pomdp.belief import ParticleBelief

    solver = Despot(model, DespotConfig(max_trials=50, pruning_constant=50.0, seed=1))
    result = solver.search(ParticleBelief(model, states, weights))
    assert result.action == PEEK
    assert result.root_value == pytest.approx(-1.0 - model.discount)
