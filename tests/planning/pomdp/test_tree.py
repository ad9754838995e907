"""The array-backed belief tree: its node views tell one consistent tree, and recycled arrays leave no trace."""

import numpy as np

from cpod_common.planning.pomdp import tree
from cpod_common.planning.pomdp.belief import ParticleBelief
from cpod_common.planning.pomdp.despot import Despot, DespotConfig, tree_signature
from cpod_common.planning.pomdp.problems.rocksample import RockSample
from cpod_common.planning.pomdp.problems.tag import TAG_PRUNING_CONSTANT, Tag


def search(model, trials=40, seed=3, lam=0.0):
    belief = ParticleBelief.from_model(model, np.random.default_rng(1))
    solver = Despot(model, DespotConfig(num_scenarios=200, max_trials=trials, seed=seed, pruning_constant=lam))
    return solver, solver.search(belief)


def expanded_nodes(v):
    if v.children is None:
        return []
    out = [v]
    for q in v.children:
        for c in q.children.values():
            out += expanded_nodes(c)
    return out


def test_every_action_splits_its_nodes_scenarios_by_observation():
    model = Tag()
    solver, result = search(model, lam=TAG_PRUNING_CONSTANT)
    w = np.full(200, 1.0 / 200)
    nodes = expanded_nodes(solver.root)
    assert len(nodes) > 10
    for v in nodes:
        assert [q.action for q in v.children] == list(range(model.num_actions))
        parent_sid = set(v.sid.tolist())
        assert abs(v.weight - w[v.sid].sum()) < 1e-12
        for q in v.children:
            assert q.parent == v
            keys = list(q.children)
            assert keys == sorted(keys)
            seen = set()
            for obs, c in q.children.items():
                assert c.parent.index == q.index and c.obs == obs and c.depth == v.depth + 1
                sid = set(c.sid.tolist())
                assert sid <= parent_sid and not (sid & seen)
                seen |= sid
                # the child's states are its scenarios' states after the action, and they give its key
                mine = np.isin(v.sid, c.sid)
                step = model.step(v.states[mine], q.action, solver._streams[v.depth][v.sid[mine]])
                assert (step.obs_keys == obs).all()
            if q.action != 4:  # a move never ends the game: every scenario goes on
                assert seen == parent_sid
    assert result.vnodes == sum(1 + sum(len(q.children) for q in v.children) for v in nodes) - len(nodes) + 1


def test_a_tree_on_recycled_arrays_is_the_tree_on_fresh_ones():
    tree._SPARE.clear()
    model = RockSample(5, 5)
    solver, _ = search(model, trials=60)
    fresh = tree_signature(solver.root)
    big, _ = search(RockSample(5, 5), trials=400, seed=9)  # arrays full of another tree, left behind below
    del solver, big
    assert tree._SPARE  # the next tree of this shape starts on those arrays
    again, _ = search(model, trials=60)
    assert tree_signature(again.root) == fresh


def test_a_root_that_is_still_referenced_keeps_its_tree():
    model = RockSample(5, 5)
    solver, _ = search(model, trials=30)
    root = solver.root
    before = tree_signature(root)
    del solver
    search(model, trials=30, seed=8)  # another search: it must not take the referenced tree's arrays
    assert tree_signature(root) == before
