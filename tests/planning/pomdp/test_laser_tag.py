"""LaserTag: the reference's map and laser model, a policy that reads only the history, compiled rollouts
equal to the generic ones, and closed-loop DESPOT well above a random walk."""

import numpy as np
import pytest

from benchmarks.despot import run_episode
from cpod_common.planning.pomdp.belief import ParticleBelief
from cpod_common.planning.pomdp.despot import DespotConfig
from cpod_common.planning.pomdp.model import BatchPOMDP
from cpod_common.planning.pomdp.problems.laser_tag import (BEAMS, COL_CLOCK, COL_LAST_ACTION, LASER_TAG_MAP,
                                                  LASER_TAG_PRUNING_CONSTANT, LaserTag)
from cpod_common.planning.pomdp.problems.tag_floor import EAST, NORTH, SOUTH, TAG, WEST

from .rollouts import hook_and_generic


@pytest.fixture(scope="module")
def model():
    return LaserTag()


def state(model, robot_xy, opponent_xy, last=-1, clock=0):
    f = model.floor
    return np.array([f.cell_at(*robot_xy), f.cell_at(*opponent_xy), last, clock, 0], dtype=np.int64)


def test_the_reference_map_and_its_readings(model):
    assert len(LASER_TAG_MAP) == 7 and {len(r) for r in LASER_TAG_MAP} == {11}
    assert model.num_cells == 7 * 11 - 8
    np.testing.assert_allclose(model.reading_prob.sum(axis=2), 1.0, atol=1e-12)
    s = state(model, (0, 0), (10, 6))  # the south-west corner: the wall at distance 1 south and west
    sidx = s[0] * model.num_cells + s[1]
    south, west, north = BEAMS.index((0, -1)), BEAMS.index((-1, 0)), BEAMS.index((0, 1))
    assert model.reading_count[sidx, south] == 1 and model.reading_prob[sidx, south, 0] == 1.0
    assert model.reading_count[sidx, west] == 1
    assert model.reading_count[sidx, north] == 1  # (0, 1) is an obstacle
    # east along y = 0: free up to the obstacle at x = 4, so the true range is 4 cells
    east = BEAMS.index((1, 0))
    assert model.reading_count[sidx, east] == 4
    p = model.reading_prob[sidx, east]
    assert p[3] > p[2] > p[1] > 0  # the half-normal noise only shortens a reading; reading 0 takes the tail


def test_sampled_readings_follow_the_reading_distributions(model):
    s = state(model, (5, 4), (9, 6))
    n = 40000
    res = model.step(np.tile(s, (n, 1)), TAG, np.random.default_rng(0).random(n))  # a missed tag: no move
    moved = res.next_states[:, 1] == s[1]  # the opponent stayed (probability 0.2): one state, one distribution
    sidx = s[0] * model.num_cells + s[1]
    for d in range(len(BEAMS)):
        reading = (res.obs_keys[moved] >> (7 * d)) & 127
        freq = np.bincount(reading, minlength=model.reading_prob.shape[2]) / moved.sum()
        np.testing.assert_allclose(freq, model.reading_prob[sidx, d], atol=0.02)
    assert (res.rewards == -10).all() and not res.terminal.any()


def test_observation_likelihoods_are_the_reading_probabilities(model):
    rng = np.random.default_rng(2)
    states, _ = model.initial_belief(rng)
    res = model.step_mixed(states, rng.integers(0, 5, len(states)), rng.random(len(states)))
    for i in rng.choice(len(states), 60, replace=False):
        lik = model.observation_likelihood(res.next_states[i:i + 1], 0, int(res.obs_keys[i]))[0]
        if res.terminal[i] or res.obs_keys[i] == model.same_cell_obs:
            assert res.next_states[i, 0] == res.next_states[i, 1] or res.terminal[i]
            continue
        sidx = res.next_states[i, 0] * model.num_cells + res.next_states[i, 1]
        readings = [(int(res.obs_keys[i]) >> (7 * d)) & 127 for d in range(len(BEAMS))]
        assert lik == pytest.approx(np.prod([model.reading_prob[sidx, d, r] for d, r in enumerate(readings)]))
        assert lik > 0
    same = res.next_states[:, 0] == res.next_states[:, 1]
    np.testing.assert_array_equal(model.observation_likelihood(res.next_states, 0, model.same_cell_obs), same)


def test_the_default_policy_reads_only_the_history(model):
    one = np.zeros(1, dtype=np.int64)
    w = np.ones(1)
    # after the "same cell" observation: tag
    assert model.default_action(state(model, (5, 4), (5, 4), EAST, 3)[None], one, w)[0] == TAG
    # in a corridor end, coming from the east: the only way on is back east
    corner = state(model, (0, 0), (10, 6), WEST, 3)  # (0, 0): north is an obstacle, south and west walls
    assert model.default_action(corner[None], one, w)[0] == EAST
    # in the open it never doubles back, whatever the clock
    for clock in range(40):
        a = model.default_action(state(model, (5, 4), (9, 6), NORTH, clock)[None], one, w)[0]
        assert a in (NORTH, EAST, WEST)
    # one action for a whole group: that of its most likely robot cell
    group = np.stack([state(model, (5, 4), (9, 6), NORTH, 7)] * 3 + [state(model, (1, 1), (9, 6), NORTH, 7)])
    acts = model.default_action(group, np.zeros(4, dtype=np.int64), np.array([0.3, 0.3, 0.3, 0.1]))
    assert len(set(acts.tolist())) == 1
    assert acts[0] == model.default_action(group[:1], one, w)[0]


def test_rollouts_of_different_nodes_walk_different_routes(model):
    """The reference draws the SHR move afresh at every node: rollouts from nodes that share the robot's cell,
    last action and clock, but not their particles, must not all walk one route (they did when the move was a
    hash of cell, action and clock only, and the lower bounds of sibling nodes were one walk)."""
    rng = np.random.default_rng(11)
    f = model.floor
    nodes = 40
    states = np.tile(state(model, (5, 4), (9, 6), NORTH, 3), (nodes, 1))
    states[:, 1] = rng.choice([f.cell_at(10, 6), f.cell_at(0, 6), f.cell_at(10, 0)], nodes)  # far, never tagged
    states[:, 4] = rng.integers(0, 2**62, nodes)  # the salts of particles stepped with different uniforms
    u = rng.random((30, nodes))
    routes = set()
    for i in range(nodes):  # each a node of one particle
        s = states[i:i + 1].copy()
        route = []
        for t in range(8):
            a = int(model.default_action(s, np.zeros(1, dtype=np.int64), np.ones(1))[0])
            route.append(a)
            s = model.step(s, a, u[t, i:i + 1]).next_states
        routes.add(tuple(route))
    assert len(routes) > nodes // 2
    # and the salt follows the uniforms: the same uniforms give the same salt, others another
    s = np.tile(state(model, (5, 4), (9, 6), NORTH, 3), (3, 1))
    nxt = model.step(s, EAST, np.array([0.25, 0.25, 0.75])).next_states
    assert nxt[0, 4] == nxt[1, 4] != nxt[2, 4] and (nxt[:, 4] >= 0).all()


@pytest.mark.parametrize("depth", [0, 3, 89, 90])
def test_the_compiled_rollout_equals_the_solvers_generic_rollout(model, depth):
    rng = np.random.default_rng(5)
    states, _ = model.initial_belief(rng)
    states = states[rng.choice(len(states), 300)]
    if depth:  # inside the tree: one last action and one clock for all
        states[:, COL_LAST_ACTION], states[:, COL_CLOCK] = SOUTH, depth
    hook, generic = hook_and_generic(model, states, depth)
    np.testing.assert_array_equal(hook[0], generic[0])
    np.testing.assert_array_equal(hook[1], generic[1])
    if depth < 89:
        assert len(np.unique(hook[0])) > 20


def test_the_mixed_step_is_one_step_per_action(model):
    rng = np.random.default_rng(6)
    states, _ = model.initial_belief(rng)
    states = states[rng.choice(len(states), 400)]
    actions = rng.integers(0, 5, 400)
    u = rng.random(400)
    mixed = model.step_mixed(states, actions, u)
    for a in range(5):
        sel = actions == a
        single = BatchPOMDP.step_mixed(model, states[sel], np.full(sel.sum(), a), u[sel])
        for x, y in zip(mixed, single):
            assert np.array_equal(x[sel], y)
    assert (mixed.next_states[:, COL_LAST_ACTION] == actions).all()


def test_despot_beats_a_random_walk(model):
    config = DespotConfig(num_scenarios=100, max_trials=30, pruning_constant=LASER_TAG_PRUNING_CONSTANT)
    despot = [run_episode(model, config, seed, 40)["discounted"] for seed in range(3)]
    rng = np.random.default_rng(0)
    walks = []
    for seed in range(30):
        s = model.sample_initial_state(np.random.default_rng([seed, 0]))[None]
        total = 0.0
        for t in range(40):
            s, r, _, term = model.step(s, int(rng.integers(5)), rng.random(1))
            total += model.discount**t * r[0]
            if term[0]:
                break
        walks.append(total)
    assert np.mean(despot) > np.mean(walks) + 5.0


def test_the_belief_localises_the_robot(model):
    """The robot learns its own cell from the readings (the initial belief spreads it over all 69)."""
    rng = np.random.default_rng(7)
    true = model.sample_initial_state(rng)[None]
    belief = ParticleBelief.from_model(model, rng)
    for a in (NORTH, EAST, SOUTH, WEST, NORTH, EAST):
        true, _, obs, term = model.step(true, a, rng.random(1))
        belief.update(a, int(obs[0]), rng)
    robot_mass = np.bincount(belief.states[:, 0], weights=belief.weights, minlength=model.num_cells)
    assert robot_mass[true[0, 0]] > 0.5
