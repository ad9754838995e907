"""Same seed and trial budget => identical actions and identical trees."""

import numpy as np

from cpod_common.planning.pomdp.belief import ParticleBelief
from cpod_common.planning.pomdp.despot import Despot, DespotConfig, tree_signature, tree_size
from cpod_common.planning.pomdp.problems.rocksample import RockSample
from cpod_common.planning.pomdp.problems.tag import TAG_PRUNING_CONSTANT, Tag


def searches(model, seed, trials, lam=0.0, steps=2):
    """Run a few closed-loop steps; return (actions, signatures of every tree)."""
    rng = np.random.default_rng(123)
    belief = ParticleBelief.from_model(model, rng)
    solver = Despot(model, DespotConfig(max_trials=trials, seed=seed, pruning_constant=lam))
    state = model.sample_initial_state(rng)[None, :]
    actions, trees = [], []
    for _ in range(steps):
        result = solver.search(belief)
        actions.append(result.action)
        trees.append(tree_signature(solver.root))
        assert result.vnodes == tree_size(solver.root)
        state, _, obs, terminal = model.step(state, result.action, rng.random(1))
        if terminal[0]:
            break
        belief.update(result.action, int(obs[0]), rng)
    return actions, trees


def test_rocksample_same_seed_same_trees():
    model = RockSample(5, 5)
    a1, t1 = searches(model, seed=5, trials=25)
    a2, t2 = searches(model, seed=5, trials=25)
    assert a1 == a2 and t1 == t2
    _, t3 = searches(model, seed=6, trials=25)
    assert t3 != t1  # the signature does see the scenarios


def test_tag_same_seed_same_trees_with_rollouts_and_pruning():
    model = Tag()
    a1, t1 = searches(model, seed=9, trials=8, lam=TAG_PRUNING_CONSTANT)
    a2, t2 = searches(model, seed=9, trials=8, lam=TAG_PRUNING_CONSTANT)
    assert a1 == a2 and t1 == t2
