"""A model's compiled rollout hook against the solver's generic rollout loop, on the same batch."""

import numpy as np

from cpod_common.planning.pomdp.despot import Despot, DespotConfig


def hook_and_generic(model, states, depth, seed=0, search_depth=90):
    """``(hook, generic)`` rollouts ``(values, first actions)`` of ``states`` split into groups of 1 to 40
    consecutive scenarios (shuffled ids), as a node's children are, from ``depth``."""
    n = len(states)
    solver = Despot(model, DespotConfig(num_scenarios=n, search_depth=search_depth, max_trials=0, seed=seed))
    solver.search_particles(states)  # sets up the scenario streams and weights
    rng = np.random.default_rng(seed)
    counts = []
    while sum(counts) < n:
        counts.append(int(min(n - sum(counts), rng.choice([1, 1, 2, 5, 40]))))
    starts = np.concatenate(([0], np.cumsum(counts)[:-1]))
    sid = rng.permutation(n)
    hook = solver._rollout(states[sid], sid, counts, starts, depth)
    model.rollout = lambda *args: None  # the protocol's default: the solver rolls out step by step
    try:
        generic = solver._rollout(states[sid], sid, counts, starts, depth)
    finally:
        del model.rollout
    return hook, generic
