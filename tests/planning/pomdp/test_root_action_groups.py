"""A model's root action groups: the trials take turns to start in each group, and the action is still the one
with the best lower bound over all of them."""

import numpy as np

from cpod_common.planning.pomdp.despot import Despot, DespotConfig, tree_signature
from cpod_common.planning.pomdp.problems.tiger import LISTEN, OPEN_LEFT, OPEN_RIGHT, Tiger


class TigerGroups(Tiger):
    """Tiger with fixed root action groups (and optionally a decision reward)."""

    def __init__(self, groups, now=None):
        super().__init__()
        self.groups = groups
        self.now = None if now is None else np.asarray(now, dtype=float)

    def root_action_groups(self):
        return self.groups

    def decision_reward(self):
        return self.now


def search(groups, now=None, trials=60):
    model = TigerGroups(groups, now)
    states = np.array([[0]] * 50 + [[1]] * 50, dtype=np.int64)  # the uniform belief
    solver = Despot(model, DespotConfig(num_scenarios=100, search_depth=10, max_trials=trials, seed=3))
    return solver.search_particles(states), solver.root


def searched(root):
    """The root actions below which a trial expanded a node."""
    return {q.action for q in root.children if any(c.children is not None for c in q.children.values())}


def test_one_group_of_every_action_in_order_is_the_search_without_groups():
    for now in (None, [0.0, 3.0, -1.0]):
        plain, plain_root = search(None, now)
        grouped, grouped_root = search([[OPEN_LEFT, OPEN_RIGHT, LISTEN]], now)
        assert tree_signature(grouped_root) == tree_signature(plain_root)
        assert (grouped.action, grouped.root_value) == (plain.action, plain.root_value)


def test_the_trials_take_turns_between_the_groups_and_never_start_outside_them():
    _, root = search(None)
    assert searched(root) == {LISTEN}  # from the uniform belief every trial starts by listening
    _, root = search([[LISTEN], [OPEN_LEFT]])
    assert searched(root) == {LISTEN, OPEN_LEFT}  # opening left gets its turns; opening right none
    _, root = search([[OPEN_RIGHT]])
    assert searched(root) == {OPEN_RIGHT}


def test_the_action_is_still_chosen_by_the_lower_bounds_of_all_root_actions():
    result, root = search([[OPEN_LEFT]])  # no trial ever starts by listening
    assert LISTEN not in searched(root)
    assert result.action == LISTEN  # listening's initial lower bound still beats opening blind
    bounds = {q.action: q.lower for q in root.children}
    assert bounds[LISTEN] > bounds[OPEN_LEFT] and result.root_value >= bounds[LISTEN]
