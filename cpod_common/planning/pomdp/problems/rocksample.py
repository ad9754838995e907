"""RockSample(n, k) (Smith & Simmons, UAI 2004), as in the reference DESPOT example.

A rover on an n x n grid knows its position and the positions of k rocks,
but not which rocks are good (each good with probability 1/2).
Actions: 0 north, 1 east, 2 south, 3 west, 4 sample, 5 + i check rock i.
Sampling the rock under the rover earns +10 if it is good, -10 if bad, and
turns it bad; sampling where there is no rock costs -100.  Moving off the
east edge earns +10 and ends the episode; bumping into another edge costs
-100 and leaves the rover in place.  Checking rock i reports its state
correctly with efficiency ``(1 + 2 ** (-dist / 20)) / 2`` (Euclidean distance
in cells, half-efficiency distance 20 as in the reference ``RockSample``).
Discount 0.95.  The fixed layouts for (4,4), (5,5), (5,7), (7,8) and (11,11)
are those of the reference code (``BaseRockSample::Init_7_8`` etc.); other
sizes place rocks at random from a seed, start at (0, n // 2).

State rows: ``(N, 2)`` int64 = (cell ``y * n + x``, bitmask of good rocks).
Observation keys: 0 = bad, 1 = good, 2 = none (after a non-check action).

Bounds as in the reference defaults: the upper bound is the value of the
fully observable MDP (value iteration over position x rock mask,
``RockSampleMDPParticleUpperBound``); the lower bound is "move east to the
exit", ``10 * gamma ** (n - x - 1)`` (``RockSampleEastScenarioLowerBound``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model import BatchPOMDP, StepResult

NORTH, EAST, SOUTH, WEST, SAMPLE = 0, 1, 2, 3, 4
OBS_BAD, OBS_GOOD, OBS_NONE = 0, 1, 2
_DIRECTIONS = ((0, 1), (1, 0), (0, -1), (-1, 0))  # reference Compass order: N, E, S, W

# (start x, start y), rock (x, y) -- reference BaseRockSample::Init_n_k
LAYOUTS = {
    (4, 4): ((0, 2), ((3, 1), (2, 1), (1, 3), (1, 0))),
    (5, 5): ((0, 2), ((2, 4), (0, 4), (3, 3), (2, 2), (4, 1))),
    (5, 7): ((0, 2), ((1, 0), (2, 1), (1, 2), (2, 2), (4, 2), (0, 3), (3, 4))),
    (7, 8): ((0, 3), ((2, 0), (0, 1), (3, 1), (6, 3), (2, 4), (3, 4), (5, 5), (1, 6))),
    (11, 11): ((0, 5), ((0, 3), (0, 7), (1, 8), (2, 4), (3, 3), (3, 8), (4, 3), (5, 8), (6, 1),
                        (9, 3), (9, 9))),
}


class RockSample(BatchPOMDP):
    """RockSample(size, num_rocks); see the module docstring."""

    def __init__(self, size: int = 7, num_rocks: int = 8, discount: float = 0.95,
                 half_efficiency_distance: float = 20.0, layout_seed: int = 0) -> None:
        if size < 1 or num_rocks < 0 or num_rocks > size * size or num_rocks > 20:
            raise ValueError(f"invalid RockSample({size}, {num_rocks})")
        self.size = size
        self.num_rocks = num_rocks
        self.num_actions = 5 + num_rocks
        self.discount = discount
        self.state_dim = 2
        self.state_dtype = np.int64
        if (size, num_rocks) in LAYOUTS:
            start, rocks = LAYOUTS[(size, num_rocks)]
        else:  # reference InitGeneral: random distinct cells
            rng = np.random.default_rng(layout_seed)
            cells = rng.choice(size * size, num_rocks, replace=False)
            start, rocks = (0, size // 2), tuple((int(c % size), int(c // size)) for c in cells)
        self.start_cell = start[1] * size + start[0]
        self.rock_xy = np.array(rocks, dtype=np.int64).reshape(num_rocks, 2)
        self._build_tables(half_efficiency_distance)
        self._mdp_value = self._solve_mdp()  # (cells * 2**k,) optimal fully observable values

    # ------------------------------------------------------------------ tables
    def _build_tables(self, half_dist: float) -> None:
        """Per-cell lookup tables: moves, rewards, exits, rock index, sensor efficiency, east value."""
        n = self.size
        cells = np.arange(n * n)
        x, y = cells % n, cells // n
        self.cell_x = x
        self.move_cell = np.empty((n * n, 4), dtype=np.int64)  # next cell per move
        self.move_reward = np.zeros((n * n, 4))
        self.move_exit = np.zeros((n * n, 4), dtype=bool)  # east edge: +10, terminal
        for a, (dx, dy) in enumerate(_DIRECTIONS):
            nx, ny = x + dx, y + dy
            inside = (nx >= 0) & (nx < n) & (ny >= 0) & (ny < n)
            self.move_cell[:, a] = np.where(inside, ny * n + nx, cells)
            exit_ = nx == n
            self.move_exit[:, a] = exit_
            self.move_reward[:, a] = np.where(inside, 0.0, np.where(exit_, 10.0, -100.0))
        self.rock_at = np.full(n * n, -1, dtype=np.int64)
        for i, (rx, ry) in enumerate(self.rock_xy):
            self.rock_at[ry * n + rx] = i
        dist = np.hypot(x[:, None] - self.rock_xy[None, :, 0], y[:, None] - self.rock_xy[None, :, 1])
        self.efficiency = (1.0 + np.power(2.0, -dist / half_dist)) * 0.5  # (cells, rocks)
        self._east_value = 10.0 * np.power(self.discount, n - x - 1)  # value of "move east" per cell
        # action-major copies: one contiguous row per action / rock for fast 1-D lookups
        self._move_cell_by_action = np.ascontiguousarray(self.move_cell.T)
        self._move_reward_by_action = np.ascontiguousarray(self.move_reward.T)
        self._move_exit_by_action = np.ascontiguousarray(self.move_exit.T)
        self._efficiency_by_rock = np.ascontiguousarray(self.efficiency.T)

    def _solve_mdp(self) -> np.ndarray:
        """Value iteration of the fully observable problem (reference ``ComputeOptimalSamplingPolicy``)."""
        n, k, g = self.size, self.num_rocks, self.discount
        masks = np.arange(1 << k)
        value = np.zeros((n * n, 1 << k))
        rock = self.rock_at
        has_rock = rock >= 0
        bit = np.where(has_rock, 1 << np.maximum(rock, 0), 0)
        good = (masks[None, :] & bit[:, None]) != 0
        sample_reward = np.where(has_rock[:, None], np.where(good, 10.0, -10.0), -100.0)
        sampled_mask = masks[None, :] & ~bit[:, None]  # (cells, masks) mask after sampling
        cell_idx = np.arange(n * n)[:, None]
        for _ in range(10_000):
            q = [sample_reward + g * value[cell_idx, sampled_mask]]
            for a in range(4):
                cont = np.where(self.move_exit[:, a, None], 0.0, value[self.move_cell[:, a]])
                q.append(self.move_reward[:, a, None] + g * cont)
            new = np.max(q, axis=0)
            if np.max(np.abs(new - value)) < 1e-10:
                value = new
                break
            value = new
        return value.ravel()

    # ---------------------------------------------------------------- dynamics
    def step(self, states, action, random_numbers):
        """Move / sample / check for all particles (reference ``RockSample::Step``)."""
        cell, mask = states[:, 0], states[:, 1]
        n = len(cell)
        if action < SAMPLE:
            nxt = np.empty_like(states)
            nxt[:, 0] = self._move_cell_by_action[action].take(cell)
            nxt[:, 1] = mask
            return StepResult(nxt, self._move_reward_by_action[action].take(cell),
                              np.full(n, OBS_NONE, dtype=np.int64), self._move_exit_by_action[action].take(cell))
        if action == SAMPLE:
            rock = self.rock_at[cell]
            bit = np.where(rock >= 0, np.left_shift(1, np.maximum(rock, 0)), 0)
            good = (mask & bit) != 0
            rewards = np.where(rock >= 0, np.where(good, 10.0, -10.0), -100.0)
            nxt = np.empty_like(states)
            nxt[:, 0] = cell
            nxt[:, 1] = mask & ~bit
            return StepResult(nxt, rewards, np.full(n, OBS_NONE, dtype=np.int64), np.zeros(n, dtype=bool))
        rock = action - SAMPLE - 1
        good = (mask >> rock) & 1
        correct = random_numbers < self._efficiency_by_rock[rock].take(cell)
        obs = np.where(correct, good, 1 - good)
        return StepResult(states, np.zeros(n), obs, np.zeros(n, dtype=bool))

    def step_mixed(self, states, actions, random_numbers):
        """One action per particle in one compiled pass over the same tables as :meth:`step` (the solver
        expands a node by stepping all 5 + k actions at once)."""
        return StepResult(*_step_rows(np.ascontiguousarray(states, dtype=np.int64),
                                      np.ascontiguousarray(actions, dtype=np.int64),
                                      np.ascontiguousarray(random_numbers, dtype=np.float64),
                                      self.move_cell, self.move_reward, self.move_exit, self.rock_at, self.efficiency))

    def observation_likelihood(self, next_states, action, obs_key):
        """Sensor model: efficiency if the report matches the rock, else 1 - efficiency."""
        n = len(next_states)
        if action <= SAMPLE:
            return np.full(n, 1.0 if obs_key == OBS_NONE else 0.0)
        if obs_key not in (OBS_BAD, OBS_GOOD):
            return np.zeros(n)
        rock = action - SAMPLE - 1
        cell, mask = next_states[:, 0], next_states[:, 1]
        eff = self.efficiency[cell, rock]
        return np.where(((mask >> rock) & 1) == obs_key, eff, 1.0 - eff)

    # ------------------------------------------------------------------ bounds
    def upper_bound(self, states):
        """Fully observable MDP value of each particle."""
        return self._mdp_value[(states[:, 0] << self.num_rocks) | states[:, 1]]

    def lower_bound(self, states):
        """Move east to the exit: ``10 * gamma ** (n - x - 1)``; first action east."""
        return self._east_value[states[:, 0]], np.full(len(states), EAST, dtype=np.int64)

    def default_action(self, states, groups, weights):
        """Rollout policy matching the lower bound: always east."""
        return np.full(len(states), EAST, dtype=np.int64)

    def tail_value(self, states):
        """Checking forever earns 0, the best worst case (reference ``GetBestAction``)."""
        return np.zeros(len(states))

    # ----------------------------------------------------------------- beliefs
    def initial_belief(self, rng):
        """All 2**k rock configurations at the start cell, uniformly weighted."""
        m = 1 << self.num_rocks
        states = np.column_stack([np.full(m, self.start_cell, dtype=np.int64), np.arange(m, dtype=np.int64)])
        return states, np.full(m, 1.0 / m)

    def sample_initial_state(self, rng):
        """Start cell, each rock good with probability 1/2."""
        bits = rng.integers(0, 2, self.num_rocks)
        return np.array([self.start_cell, int(np.dot(bits, 1 << np.arange(self.num_rocks)))], dtype=np.int64)


@njit(cache=True)
def _step_rows(states, actions, u, move_cell, move_reward, move_exit, rock_at, efficiency):
    """:meth:`RockSample.step` row by row, each row with its own action."""
    n = states.shape[0]
    nxt = np.empty_like(states)
    rewards = np.zeros(n)
    obs = np.full(n, OBS_NONE, dtype=np.int64)
    terminal = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        cell, mask, a = states[i, 0], states[i, 1], actions[i]
        nxt[i, 0], nxt[i, 1] = cell, mask
        if a < SAMPLE:
            nxt[i, 0] = move_cell[cell, a]
            rewards[i] = move_reward[cell, a]
            terminal[i] = move_exit[cell, a]
        elif a == SAMPLE:
            rock = rock_at[cell]
            if rock < 0:
                rewards[i] = -100.0
            else:
                bit = np.int64(1) << rock
                rewards[i] = 10.0 if mask & bit else -10.0
                nxt[i, 1] = mask & ~bit
        else:
            rock = a - SAMPLE - 1
            good = (mask >> rock) & 1
            obs[i] = good if u[i] < efficiency[cell, rock] else 1 - good
    return nxt, rewards, obs, terminal
