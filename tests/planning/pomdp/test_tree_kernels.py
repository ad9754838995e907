"""The tree kernels' stable sort and children grouping against numpy's, on keys of every kind of span."""

import numpy as np
import pytest

from cpod_common.planning.pomdp import tree_kernels as k


@pytest.mark.parametrize("span", [1, 3, 60, 5000, 2**40, 2**62])
def test_stable_order_is_a_stable_argsort(span):
    rng = np.random.default_rng(span % 1000)
    for size in (0, 1, 2, 7, 31, 33, 100, 700):
        keys = rng.integers(0, span, size + 3, dtype=np.int64)
        np.testing.assert_array_equal(k.stable_order(keys, size), np.argsort(keys[:size], kind="stable"))


def test_children_are_the_lexsort_of_action_and_observation_without_terminal_rows():
    rng = np.random.default_rng(1)
    n, actions = 40, 6
    obs = rng.integers(0, 5, n * actions).astype(np.int64)
    terminal = rng.random(n * actions) < 0.2
    terminal[2 * n:3 * n] = True  # one action ends every scenario: it has no child
    sid = rng.permutation(100)[:n].astype(np.int64)
    order, child_sid, start, action, key = k.group_children(obs, terminal, sid, n, actions)
    rows = np.flatnonzero(~terminal)
    act = rows // n
    np.testing.assert_array_equal(order, rows[np.lexsort((obs[rows], act))])
    np.testing.assert_array_equal(child_sid, sid[order % n])
    assert 2 not in action
    for j in range(len(action)):  # each child is one (action, key) run, in ascending order
        run = order[start[j]:start[j + 1]]
        assert (run // n == action[j]).all() and (obs[run] == key[j]).all()
    pairs = list(zip(action.tolist(), key.tolist()))
    assert pairs == sorted(set(pairs))
