"""The kernels' own bookkeeping: twin detection and group splitting (their physics is tested through the model)."""

import numpy as np

from cpod_common.planning import cpod_kernels as kernels


def test_twins_are_particles_with_the_same_bits_and_the_same_streams():
    states = np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.5], [1.0, 2.0], [1.0, 2.0], [-0.0, 2.0], [0.0, 2.0]])
    u = np.array([[0.1, 0.1, 0.1, 0.3, 0.1, 0.2, 0.2],
                  [0.4, 0.4, 0.4, 0.4, 0.5, 0.6, 0.6]])
    rep = kernels._twins(states, u)
    # 1 is 0's twin; 2 differs in state, 3 in its first stream, 4 in a later one; -0.0 is not 0.0 bit for bit
    assert rep.tolist() == [0, 0, 2, 3, 4, 5, 6]


def test_twins_point_to_the_lowest_numbered_copy():
    row = np.array([[3.0, 4.0]])
    states = np.vstack([np.array([[9.0, 9.0]]), row, row, row])
    u = np.full((2, 4), 0.25)
    assert kernels._twins(states, u).tolist() == [0, 1, 1, 1]


def test_split_groups_refines_by_observation_and_numbers_densely():
    groups = np.array([0, 0, 0, 1, 1, 2, 2], dtype=np.int64)
    obs = np.array([5, 7, 5, 5, 5, 9, 9], dtype=np.int64)
    alive = np.array([True, True, True, True, True, False, True])
    size = kernels._table_size(len(groups))
    slots = [np.full(size, 99, dtype=np.int64) for _ in range(3)]  # work arrays left dirty by an earlier call
    again = groups.copy()
    n = kernels._split_groups(groups, obs, alive, *slots)
    assert n == 4
    assert kernels._split_groups(again, obs, alive, *slots) == 4 and again.tolist() == groups.tolist()  # reused
    kept = groups[alive]
    assert sorted(set(kept.tolist())) == [0, 1, 2, 3]
    # the same (group, observation) shares a number, and nothing else does
    assert groups[0] == groups[2] != groups[1] and groups[3] == groups[4] != groups[0] and groups[6] not in groups[:5]
