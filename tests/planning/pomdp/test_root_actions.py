"""``Despot(..., root_actions=...)``: a root restricted to some of its actions. Every trial starts among them, the
root's bounds and the chosen action are theirs alone, and deeper nodes still choose among every action."""

import dataclasses
import math

import numpy as np
import pytest

from cpod_common.planning.pomdp.despot import Despot, DespotConfig, tree_signature
from cpod_common.planning.pomdp.problems.tiger import LISTEN, OPEN_LEFT, OPEN_RIGHT, Tiger

UNIFORM = np.array([[0]] * 50 + [[1]] * 50, dtype=np.int64)  # the tiger behind either door, 50 scenarios each


def search(root_actions=None, trials=60, depth=10, seed=3):
    solver = Despot(Tiger(), DespotConfig(num_scenarios=100, search_depth=depth, max_trials=trials, seed=seed),
                    root_actions=root_actions)
    return solver.search_particles(UNIFORM), solver.root


def searched(root):
    """The root actions below which a trial expanded a node."""
    return {q.action for q in root.children if any(c.children is not None for c in q.children.values())}


def test_every_action_in_order_is_the_search_without_a_restriction():
    plain, plain_root = search()
    every, every_root = search([OPEN_LEFT, OPEN_RIGHT, LISTEN])
    assert tree_signature(every_root) == tree_signature(plain_root)
    assert (every.action, every.root_value, every.root_lower) == (plain.action, plain.root_value, plain.root_lower)


def test_a_restricted_root_searches_and_chooses_among_its_actions_only():
    result, root = search([OPEN_LEFT])
    assert searched(root) == {OPEN_LEFT}  # every trial starts by opening left, never by listening
    q = {c.action: c for c in root.children}
    assert result.action == OPEN_LEFT and result.root_value == q[OPEN_LEFT].lower == root.lower
    # the other actions count for nothing at the root: not its bounds, not its choice (listening, the default
    # move and the better action, would win without the restriction)
    assert q[LISTEN].lower == q[OPEN_RIGHT].lower == -math.inf and root.default_value == -math.inf
    assert root.upper >= root.lower and search()[0].root_value > result.root_value


def test_below_the_root_every_action_is_chosen_freely():
    _, root = search([LISTEN], trials=200)
    below = {q.action for c in root.children[LISTEN].children.values() if c.children is not None
             for q in c.children if any(g.children is not None for g in q.children.values())}
    assert OPEN_LEFT in below or OPEN_RIGHT in below  # after hearing, a trial goes on to open a door


def test_the_restricted_root_is_expanded_even_when_its_bounds_meet_at_once():
    plain, plain_root = search(depth=1)  # depth 1: the root's bounds meet before any trial
    assert plain.trials == 0 and plain_root.children is None and plain.action == LISTEN  # its default move
    result, root = search([OPEN_RIGHT], depth=1)
    assert result.trials == 0 and root.children is not None and result.action == OPEN_RIGHT


def test_bad_root_actions_are_named():
    for bad in ([], [3], [-1], [LISTEN, LISTEN]):
        with pytest.raises(ValueError, match="root_actions must be distinct actions of 0..2"):
            Despot(Tiger(), DespotConfig(num_scenarios=10), root_actions=bad)


def test_a_rollout_work_budget_stops_the_search_early_and_deterministically():
    """max_rollout_work bounds a search's cost in particle-steps of its rollouts, on top of its trial budget."""
    from cpod_common.planning.pomdp.despot import Despot, DespotConfig
    from cpod_common.planning.pomdp.problems.tag import Tag

    model = Tag()  # rolls out its default policy (RockSample bounds its leaves without rollouts)
    rng = np.random.default_rng(0)
    states, w = model.initial_belief(rng)
    base = DespotConfig(num_scenarios=100, search_depth=30, max_trials=200, max_policy_sim_len=30, seed=3)
    free = Despot(model, base).search_particles(states, w)
    cheap = dataclasses.replace(base, max_rollout_work=20_000)
    a, b = (Despot(model, cheap).search_particles(states, w) for _ in range(2))
    assert a.trials == b.trials < free.trials and a.action == b.action and a.root_lower == b.root_lower
