"""LaserTag (Somani, Ye, Hsu, Lee, NIPS 2013; DESPOT's own benchmark), as in the reference ``laser_tag`` example.

Tag on a 7 x 11 grid with 8 obstacles (:mod:`.tag_floor`: the same moves, rewards, evading opponent and
discount 0.95), where the robot does not see the opponent's cell but, after every step, reads a laser
range finder with 8 beams (north, east, south, west, then the
diagonals NE, SE, SW, NW, the reference's ``Compass`` order). A beam's true range ``r`` is the distance
to the first obstacle, edge of the grid or the opponent (in cells, times sqrt(2) on a diagonal); its
reading is ``floor(r - |n|)`` with ``n`` normal, sigma 2.5 cells (the reference's half-normal
``reading_distributions_``). When robot and opponent share a cell the robot sees that instead (every
reading 101, the "same cell" observation). 4761 states, 5 actions, observations too many to enumerate.
Both start uniformly at random, and a game starts from the reference's ``InitialBelief``
(:meth:`LaserTag.initial_belief`): particles over every (robot, opponent) pair, so that the robot must also
find itself from the readings; as its moves are deterministic, it keeps knowing its cell once it has.

The reference draws the 8 obstacles at random from its root seed (``RandomMap(7, 11, 8)``); :data:`LASER_TAG_MAP`
is the map it draws with seed 0 (``despot_laser_tag -r 0``), so that both can play the same games.

State rows: ``(N, 5)`` int64 = (robot cell, opponent cell, last action or -1, steps since the start, salt).
The last action and the clock are the history the default policy reads (every particle of a belief holds
the same); the salt is its source of randomness, per particle (0 at the start, then a hash of the uniforms
the particle was stepped with). None of the three changes the dynamics.
Observation keys: reading ``d`` in bits ``7 d .. 7 d + 6`` (the reference's ``SetReading``).

Bounds as in the reference defaults: the upper bound is the shortest-path bound of Tag
(``TagSPParticleUpperBound``); the default policy is its smart history-based rollout (``TagSHRPolicy``):
tag after the "same cell" observation, else move from the most likely robot cell in a direction that
neither doubles back nor runs into an obstacle, chosen at random; at the first step, any of the four moves.
The reference draws that choice from its global generator, afresh at every node and observation branch of a
rollout; here it is a hash of that cell, the last action, the clock and the group's first particle's salt,
a hash of the uniforms that particle has been stepped with (so searches stay deterministic under a trial
budget). The salt matters: with a hash of cell, action and clock only, every rollout below one action path
(once the robot knows its cell, the same for all) walked the same open-loop route whatever the readings, the
lower bounds of sibling nodes were one shared walk instead of many independent ones, and the root's choice
followed lucky walks (same 10 games, 1000 trials a step: -14.85 +- 1.02 without the salt, -10.31 +- 1.32
with it, games 38.7 and 25.1 steps long). Rollouts run to the search depth, closed by ``-1 / (1 - gamma)``.
The reference runs LaserTag with pruning constant lambda = 0.01. Whole rollouts run in one compiled call.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.special import ndtr

from ..model import BatchPOMDP, StepResult
from ..rollout_kernels import discounts, group_segments, heaviest, push_split
from .tag_floor import TAG, TagFloor

# rows y = 0 .. 6: the reference's RandomMap(7, 11, 8) under root seed 0 (it prints them y = 6 first)
LASER_TAG_MAP = ("....#......", "#..........", "#.#......#.", "......#....", "...........", "...#....#..",
                 "...........")
LASER_TAG_PRUNING_CONSTANT = 0.01  # reference laser_tag/main.cpp InitializeDefaultParameters
BEAMS = ((0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, -1), (-1, 1))  # reference Compass order
BITS_PER_READING = 7
SAME_CELL_READING = 101
NOISE_SIGMA = 2.5  # [cells]
COL_ROBOT, COL_OPPONENT, COL_LAST_ACTION, COL_CLOCK, COL_SALT = range(5)


class LaserTag(BatchPOMDP):
    """LaserTag on :data:`LASER_TAG_MAP` (or another map of free cells); see the module docstring."""

    def __init__(self, rows: tuple[str, ...] = LASER_TAG_MAP, discount: float = 0.95, tag_reward: float = 10.0,
                 noise_sigma: float = NOISE_SIGMA) -> None:
        self.num_actions = 5
        self.discount = discount
        self.state_dim = 5
        self.state_dtype = np.int64
        self.tag_reward = tag_reward
        self.floor = floor = TagFloor(rows, tag_reward)
        self.num_cells = nc = floor.num_cells
        self.same_cell_obs = sum(SAME_CELL_READING << (BITS_PER_READING * d) for d in range(len(BEAMS)))
        self._sp_value = floor.shortest_path_value(discount, tag_reward).ravel()  # (rob * nc + opp,)
        self._tail = -1.0 / (1.0 - discount)  # TrivialParticleLowerBound: -1 a step for ever
        ranges = self._laser_ranges()  # (nc * nc, 8)
        self.reading_prob, self.reading_count = _reading_distributions(ranges, noise_sigma)
        cum = np.cumsum(self.reading_prob, axis=2)
        cum[np.arange(nc * nc)[:, None], np.arange(len(BEAMS))[None, :], self.reading_count - 1] = np.inf
        self._reading_cum = np.ascontiguousarray(cum)  # inverse-CDF table; the last reading catches rounding

    def _laser_ranges(self) -> np.ndarray:
        """True range of every beam from every state (reference ``LaserRange``): to the first blocked cell
        or the opponent, in cells, times sqrt(2) on a diagonal."""
        f = self.floor
        nc = f.num_cells
        out = np.empty((nc * nc, len(BEAMS)))
        for rob, (rx, ry) in enumerate(f.cells):
            for opp in range(nc):
                for d, (dx, dy) in enumerate(BEAMS):
                    k = 1
                    while (rx + dx * k, ry + dy * k) in f.index and f.index[(rx + dx * k, ry + dy * k)] != opp:
                        k += 1
                    out[rob * nc + opp, d] = k * math.hypot(dx, dy)
        return out

    # ---------------------------------------------------------------- dynamics
    def step(self, states, action, random_numbers):
        return self.step_mixed(states, np.full(len(states), action, dtype=np.int64), random_numbers)

    def step_mixed(self, states, actions, random_numbers):
        """Robot moves or tags, the opponent evades, then the laser reads the new state (one compiled pass)."""
        f = self.floor
        return StepResult(*_step_rows(np.ascontiguousarray(states, dtype=np.int64),
                                      np.ascontiguousarray(actions, dtype=np.int64),
                                      np.ascontiguousarray(random_numbers, dtype=np.float64), self.num_cells,
                                      f.next_rob_sa, f.opp_by_fifth, f.reward_sa, f.terminal_sa,
                                      self._reading_cum, self.reading_count, self.same_cell_obs))

    def observation_likelihood(self, next_states, action, obs_key):
        """Product of the 8 readings' probabilities (0 beyond a beam's range); the "same cell" observation
        exactly where robot and opponent share a cell (reference ``ObsProb``)."""
        nc = self.num_cells
        sidx = next_states[:, COL_ROBOT] * nc + next_states[:, COL_OPPONENT]
        same = next_states[:, COL_ROBOT] == next_states[:, COL_OPPONENT]
        if obs_key == self.same_cell_obs:
            return same.astype(np.float64)
        lik = np.ones(len(next_states))
        width = self.reading_prob.shape[2]
        for d in range(len(BEAMS)):
            reading = (obs_key >> (BITS_PER_READING * d)) & ((1 << BITS_PER_READING) - 1)
            if reading >= width:
                return np.zeros(len(next_states))
            lik *= np.where(reading < self.reading_count[sidx, d], self.reading_prob[sidx, d, reading], 0.0)
        return np.where(same, 0.0, lik)

    # ------------------------------------------------------------------ bounds
    def upper_bound(self, states):
        """Shortest-path bound: walk straight to the opponent as if it stood still, then tag."""
        return self._sp_value[states[:, COL_ROBOT] * self.num_cells + states[:, COL_OPPONENT]]

    def default_action(self, states, groups, weights):
        """The smart history-based rollout policy (see the module docstring), one action a group."""
        return _shr_actions(np.ascontiguousarray(states, dtype=np.int64), np.ascontiguousarray(groups, dtype=np.int64),
                            np.ascontiguousarray(weights, dtype=np.float64), self.num_cells, self.floor.move)

    def rollout(self, states, groups, weights, random_numbers):
        """:meth:`default_action` rolled out for ``len(random_numbers)`` steps and closed by :meth:`tail_value`,
        in one compiled call (the solver's hook; the generic loop's values and first actions to the last bit)."""
        f = self.floor
        return _shr_rollouts(np.ascontiguousarray(states, dtype=np.int64), np.ascontiguousarray(groups, dtype=np.int64),
                             np.ascontiguousarray(weights, dtype=np.float64),
                             np.ascontiguousarray(random_numbers, dtype=np.float64), self.discount, self.num_cells,
                             f.move, f.next_rob_sa, f.opp_by_fifth, f.reward_sa, f.terminal_sa, self._reading_cum,
                             self.reading_count, self.same_cell_obs, self._tail)

    def tail_value(self, states):
        """The best worst case, -1 a step for ever (reference ``TrivialParticleLowerBound``)."""
        return np.full(len(states), self._tail)

    # ----------------------------------------------------------------- beliefs
    def initial_belief(self, rng):
        """Every (robot, opponent) pair, uniformly weighted, before any action (reference ``InitialBelief``)."""
        nc = self.num_cells
        rob, opp = np.divmod(np.arange(nc * nc, dtype=np.int64), nc)
        states = np.column_stack([rob, opp, np.full(nc * nc, -1), np.zeros((nc * nc, 2), dtype=np.int64)])
        return states, np.full(nc * nc, 1.0 / (nc * nc))

    def sample_initial_state(self, rng):
        """Robot and opponent cells uniformly at random (reference ``CreateStartState``)."""
        rob, opp = divmod(int(rng.integers(self.num_cells**2)), self.num_cells)
        return self.start_state(rob, opp)

    def start_state(self, robot_cell: int, opponent_cell: int) -> np.ndarray:
        """The state row of a game that starts with the robot and the opponent in these cells."""
        return np.array([robot_cell, opponent_cell, -1, 0, 0], dtype=np.int64)


def _reading_distributions(ranges: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """P(reading = r) for r < range (reference ``LaserTag::Init``): the reading is ``floor(range - |n|)``,
    n ~ N(0, sigma^2), so reading r has mass ``2 (Phi(min(range, r + 1) - range) - Phi(r - range))``,
    the lowest reading taking all of the tail. Returns ``(probabilities (S, 8, R), counts (S, 8))``."""
    counts = np.ceil(ranges - 1e-9).astype(np.int64)
    width = int(counts.max())
    r = np.arange(width, dtype=np.float64)[None, None, :]
    rng = ranges[:, :, None]
    upper = ndtr((np.minimum(rng, r + 1.0) - rng) / sigma)  # the normal CDF
    lower = np.where(r > 0, ndtr((r - rng) / sigma), 0.0)
    prob = np.where(r < counts[:, :, None], 2.0 * (upper - lower), 0.0)
    return np.ascontiguousarray(prob), counts


_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_TWO53 = 9007199254740992.0  # 2**53


@njit(cache=True, inline="always")
def _mix(x):
    """splitmix64's finaliser."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@njit(cache=True, inline="always")
def _next_salt(salt, u):
    """The salt after a step drawn with uniform ``u``: a hash of the old salt and ``u`` (63 bits, non-negative)."""
    return np.int64(_mix(np.uint64(salt) * _GOLDEN + np.uint64(u * _TWO53) + np.uint64(0x632BE59BD9B4E019))
                    >> np.uint64(1))


@njit(cache=True, inline="always")
def _observe(sidx, u, reading_cum, reading_count):
    """The 8 readings of state ``sidx``, each drawn by its own uniform derived from the scenario's ``u``."""
    x = np.uint64(u * _TWO53)
    key = 0
    for d in range(reading_count.shape[1]):
        ud = (_mix(x + np.uint64(d + 1) * _GOLDEN) >> np.uint64(11)) * (1.0 / _TWO53)
        r = 0
        while ud >= reading_cum[sidx, d, r]:
            r += 1
        key |= r << (BITS_PER_READING * d)
    return key


@njit(cache=True, inline="always")
def _move_one(rob, opp, a, u, nc, next_rob_sa, opp_by_fifth, reward_sa, terminal_sa):
    """One particle's move, without its readings: ``(next robot, next opponent, reward, terminal)``."""
    st = rob * nc + opp
    sa = st * 5 + a
    return next_rob_sa[sa], opp_by_fifth[st * 5 + min(int(u * 5.0), 4)], reward_sa[sa], terminal_sa[sa]


@njit(cache=True, inline="always")
def _step_one(rob, opp, a, u, nc, next_rob_sa, opp_by_fifth, reward_sa, terminal_sa, reading_cum, reading_count,
              same_obs):
    """One particle's step: ``(next robot, next opponent, reward, observation, terminal)``."""
    nrob, nopp, reward, terminal = _move_one(rob, opp, a, u, nc, next_rob_sa, opp_by_fifth, reward_sa, terminal_sa)
    if terminal or nrob == nopp:
        obs = same_obs
    else:
        obs = _observe(nrob * nc + nopp, u, reading_cum, reading_count)
    return nrob, nopp, reward, obs, terminal


@njit(cache=True)
def _step_rows(states, actions, u, nc, next_rob_sa, opp_by_fifth, reward_sa, terminal_sa, reading_cum, reading_count,
               same_obs):
    n = states.shape[0]
    nxt = np.empty_like(states)
    rewards = np.empty(n)
    obs = np.empty(n, dtype=np.int64)
    terminal = np.empty(n, dtype=np.bool_)
    for i in range(n):
        a = actions[i]
        nrob, nopp, reward, key, ends = _step_one(states[i, COL_ROBOT], states[i, COL_OPPONENT], a, u[i], nc,
                                                  next_rob_sa, opp_by_fifth, reward_sa, terminal_sa, reading_cum,
                                                  reading_count, same_obs)
        rewards[i], obs[i], terminal[i] = reward, key, ends
        nxt[i, COL_ROBOT], nxt[i, COL_OPPONENT] = nrob, nopp
        nxt[i, COL_LAST_ACTION], nxt[i, COL_CLOCK] = a, states[i, COL_CLOCK] + 1
        nxt[i, COL_SALT] = _next_salt(states[i, COL_SALT], u[i])
    return nxt, rewards, obs, terminal


@njit(cache=True, inline="always")
def _shr_action(rob, opp, last, clock, salt, work, s, e, weights, mass, seen, move):
    """The SHR action of the group ``work[s:e]`` (``rob``... are per-particle arrays; see the module docstring)."""
    i0 = work[s]
    if last[i0] < 0:
        candidates = np.arange(4)
        count = 4
        cell = 0
    elif rob[i0] == opp[i0]:  # the "same cell" observation: tag
        return TAG
    else:
        cell = heaviest(rob, work, s, e, weights, mass, seen)
        candidates = np.empty(4, dtype=np.int64)
        count = 0
        for d in range(4):  # neither into an obstacle nor back where it came from
            if move[cell, d] != cell and (last[i0] >= 4 or d != (last[i0] + 2) % 4):
                candidates[count] = d
                count += 1
        if count == 0:  # a dead end: doubling back is allowed
            for d in range(4):
                if move[cell, d] != cell:
                    candidates[count] = d
                    count += 1
        if count == 0:  # walled in
            return 0
    h = _mix(np.uint64(cell) * _GOLDEN + np.uint64(last[i0] + 1) * np.uint64(0xD1B54A32D192ED03)
             + np.uint64(clock[i0]) * np.uint64(0x8CB92BA72F3D8DD7) + np.uint64(salt[i0]))
    return candidates[h % np.uint64(count)]


@njit(cache=True)
def _shr_actions(states, groups, weights, nc, move):
    n = states.shape[0]
    out = np.empty(n, dtype=np.int64)
    rob, opp = states[:, COL_ROBOT].copy(), states[:, COL_OPPONENT].copy()
    last, clock = states[:, COL_LAST_ACTION].copy(), states[:, COL_CLOCK].copy()
    salt = states[:, COL_SALT].copy()
    work, seg_start, seg_end, _, count = group_segments(groups)
    mass = np.zeros(nc)
    seen = np.empty(n, dtype=np.int64)
    for g in range(count):
        a = _shr_action(rob, opp, last, clock, salt, work, seg_start[g], seg_end[g], weights, mass, seen, move)
        for j in range(seg_start[g], seg_end[g]):
            out[work[j]] = a
    return out


@njit(cache=True)
def _shr_rollouts(states, groups, weights, u, gamma, nc, move, next_rob_sa, opp_by_fifth, reward_sa, terminal_sa,
                  reading_cum, reading_count, same_obs, tail):
    """Every group's SHR rollout, group by group as in Tag's ``_mode_mdp_rollouts``: act, step, split by
    observation, each subgroup on its own; the particles of a group stay in input order."""
    n = states.shape[0]
    horizon = u.shape[0]
    disc = discounts(gamma, horizon)
    values = np.zeros(n)
    first = np.zeros(n, dtype=np.int64)
    rob, opp = states[:, COL_ROBOT].copy(), states[:, COL_OPPONENT].copy()
    last, clock = states[:, COL_LAST_ACTION].copy(), states[:, COL_CLOCK].copy()
    salt = states[:, COL_SALT].copy()
    work, seg_start, seg_end, seg_t, top = group_segments(groups)
    mass = np.zeros(nc)
    seen = np.empty(n, dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    scratch = np.empty(n, dtype=np.int64)
    while top:
        top -= 1
        s, e, t = seg_start[top], seg_end[top], seg_t[top]
        if t < horizon or t == 0:  # a group acts (at depth D only to name its first action)
            a = _shr_action(rob, opp, last, clock, salt, work, s, e, weights, mass, seen, move)
            if t == 0:
                for j in range(s, e):
                    first[work[j]] = a
        if t == horizon:
            for j in range(s, e):
                values[work[j]] += disc[t] * tail
            continue
        if e - s == 1:  # a group of one never splits again: no readings to draw, no segments to keep
            i = work[s]
            while True:
                nrob, nopp, reward, terminal = _move_one(rob[i], opp[i], a, u[t, i], nc, next_rob_sa, opp_by_fifth,
                                                         reward_sa, terminal_sa)
                values[i] += disc[t] * reward
                if terminal:
                    break
                rob[i], opp[i], last[i], clock[i] = nrob, nopp, a, clock[i] + 1
                salt[i] = _next_salt(salt[i], u[t, i])
                t += 1
                if t == horizon:
                    values[i] += disc[t] * tail
                    break
                a = _shr_action(rob, opp, last, clock, salt, work, s, e, weights, mass, seen, move)
            continue
        alive = s
        for j in range(s, e):
            i = work[j]
            nrob, nopp, reward, obs, terminal = _step_one(rob[i], opp[i], a, u[t, i], nc, next_rob_sa, opp_by_fifth,
                                                          reward_sa, terminal_sa, reading_cum, reading_count, same_obs)
            values[i] += disc[t] * reward
            if terminal:
                continue
            rob[i], opp[i], last[i], clock[i] = nrob, nopp, a, clock[i] + 1
            salt[i] = _next_salt(salt[i], u[t, i])
            keys[alive - s] = obs
            work[alive] = i
            alive += 1
        top = push_split(work, keys, scratch, s, alive - s, t + 1, seg_start, seg_end, seg_t, top)
    return values, first
