"""A model's decision reward (scored on the current belief) steers only the root's choice, never the tree."""

import numpy as np

from cpod_common.planning.pomdp.despot import Despot, DespotConfig, tree_signature
from cpod_common.planning.pomdp.problems.tiger import LISTEN, OPEN_LEFT, Tiger


class TigerNow(Tiger):
    """Tiger with a fixed reward per root action for the decision taken now."""

    def __init__(self, now):
        super().__init__()
        self.now = None if now is None else np.asarray(now, dtype=float)

    def decision_reward(self):
        return self.now


def search(now, trials=60):
    model = TigerNow(now)
    states = np.array([[0]] * 50 + [[1]] * 50, dtype=np.int64)  # the uniform belief
    solver = Despot(model, DespotConfig(num_scenarios=100, search_depth=10, max_trials=trials, seed=3))
    result = solver.search_particles(states)
    return result, tree_signature(solver.root)


def test_the_same_reward_for_every_action_leaves_the_search_as_it_was():
    base, tree = search(None)
    assert base.action == LISTEN  # from the uniform belief, Tiger listens
    for c in (-7.0, 0.5, 40.0):
        shifted, shifted_tree = search([c, c, c])
        assert shifted_tree == tree
        assert shifted.action == base.action
        assert shifted.root_value == base.root_value + c


def test_a_reward_for_one_action_now_changes_the_choice_but_not_the_tree_below():
    base, _ = search(None)
    pushed, _ = search([200.0, 0.0, 0.0])  # opening left is paid now, whatever the tiger does
    assert pushed.action == OPEN_LEFT
    # the bonus is added once, at the root: the value of opening left is its tree value plus the bonus
    assert pushed.root_value > 100.0
    assert pushed.root_lower < 100.0  # the tree's own bounds never include it
