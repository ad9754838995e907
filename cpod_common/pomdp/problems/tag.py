"""Tag (Pineau, Gordon, Thrun, IJCAI 2003), as in the reference DESPOT ``tag`` example.

A robot and an opponent move on a 29-cell floor: a 10 x 2 corridor (rows
y = 3, 4) with a 3 x 3 block on top of columns x = 5..7 (rows y = 0..2).
Actions: 0 north (+y), 1 east, 2 south, 3 west, 4 tag.  Every move costs -1
(moves into walls leave the robot in place); tagging earns +10 and ends the
episode when robot and opponent share a cell, otherwise -10.  The opponent
moves away from the robot's current cell: along each axis it steps away with
probability 0.4 (or 0.2 each way when aligned on that axis), and stays with
probability 0.2, so it moves away with total probability 0.8; a step into a
wall leaves it in place.  The robot observes its own cell, or a special
"same cell" observation when it shares the opponent's cell.  Both start
uniformly at random.  Discount 0.95.

State rows: ``(N, 2)`` int64 = (robot cell, opponent cell); cells are numbered
row by row (y = 0..4, then x = 0..9), as the reference ``Floor``.
Observation keys: robot cell 0..28, or 29 = same cell as the opponent.

Bounds as in the reference defaults: the upper bound is the shortest-path
bound ``-(1 - gamma**d) / (1 - gamma) + 10 * gamma**d`` (``TagSPParticleUpperBound``),
the default policy is the optimal MDP action of the group's most likely state
(``MODE-MDP``); the reference runs Tag with pruning constant lambda = 0.01.
Unlike the reference, rollouts stop after ``max_rollout_steps`` (15) steps
and continue with the exact expected value of a *patrol* policy -- tag when
the "same cell" observation arrives, otherwise follow a fixed route that
depends only on the (observed) robot cell.  That policy uses observations
only, so the value is still a valid lower bound; it is much tighter than the
reference's cut-off value -1 / (1 - gamma), and it makes rollouts six times
shorter, which buys many more trials in Python.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import scipy.sparse as sparse
import scipy.sparse.linalg as sparse_linalg

from ..despot import dense_keys
from ..model import BatchPOMDP, StepResult

NORTH, EAST, SOUTH, WEST, TAG = 0, 1, 2, 3, 4
_DIRECTIONS = ((0, 1), (1, 0), (0, -1), (-1, 0))
TAG_MAP = ("#####...##", "#####...##", "#####...##", "..........", "..........")  # rows y = 0..4
TAG_PRUNING_CONSTANT = 0.01  # reference tag/main.cpp InitializeDefaultParameters


class Tag(BatchPOMDP):
    """Laser-free Tag on the 29-cell map; see the module docstring."""

    def __init__(self, discount: float = 0.95, tag_reward: float = 10.0) -> None:
        self.num_actions = 5
        self.discount = discount
        self.state_dim = 2
        self.state_dtype = np.int64
        self.tag_reward = tag_reward
        self.cells = [(x, y) for y, row in enumerate(TAG_MAP) for x, ch in enumerate(row) if ch != "#"]
        self.num_cells = nc = len(self.cells)
        self.same_cell_obs = nc
        index = {c: i for i, c in enumerate(self.cells)}
        self._index = index
        self.move = np.empty((nc, 5), dtype=np.int64)  # robot cell after each action
        for i, (x, y) in enumerate(self.cells):
            for a, (dx, dy) in enumerate(_DIRECTIONS):
                self.move[i, a] = index.get((x + dx, y + dy), i)
            self.move[i, TAG] = i
        self._build_opponent_tables(index)
        self.distance = self._floor_distances()
        d = self.distance
        self._sp_value = -(1 - discount**d) / (1 - discount) + tag_reward * discount**d  # (rob, opp)
        self.policy = self._mdp_policy()  # (rob * nc + opp,) optimal fully observable action
        self.max_rollout_steps = 15
        self.patrol_route, self.patrol_value = _patrol_policy(self)  # route (nc,), value (nc * nc,)

    # ------------------------------------------------------------------ tables
    def _build_opponent_tables(self, index) -> None:
        """Cumulative opponent move distribution per (robot, opponent) (reference ``OppTransitionDistribution``)."""
        nc = self.num_cells
        self.opp_next = np.zeros((nc, nc, 5), dtype=np.int64)
        self.opp_cum = np.ones((nc, nc, 5))
        self.opp_prob = np.zeros((nc, nc, nc))  # full transition matrix for value iteration
        for r, (rx, ry) in enumerate(self.cells):
            for o, (ox, oy) in enumerate(self.cells):
                dist: dict[int, float] = {}

                def add(dx, dy, p):
                    """Add probability ``p`` to the cell at offset (dx, dy), or to staying if it is a wall."""
                    j = index.get((ox + dx, oy + dy), o)
                    dist[j] = dist.get(j, 0.0) + p

                if ox == rx:
                    add(1, 0, 0.2)
                    add(-1, 0, 0.2)
                else:
                    add(1 if ox > rx else -1, 0, 0.4)
                if oy == ry:
                    add(0, 1, 0.2)
                    add(0, -1, 0.2)
                else:
                    add(0, 1 if oy > ry else -1, 0.4)
                add(0, 0, 0.2)
                items = sorted(dist.items())  # the reference iterates a std::map
                cum = np.cumsum([p for _, p in items])
                k = len(items)
                self.opp_next[r, o, :k] = [j for j, _ in items]
                self.opp_next[r, o, k:] = items[-1][0]
                self.opp_cum[r, o, :k] = cum
                self.opp_cum[r, o, k - 1 :] = np.inf  # absorb rounding: the last entry catches u ~ 1
                for j, p in items:
                    self.opp_prob[r, o, j] = p
        # every move probability is a multiple of 0.2, so the first entry with cum >= u depends
        # only on the fifth of [0, 1) that u falls in: one lookup instead of five comparisons
        mid = (np.arange(5) + 0.5) / 5
        k = (self.opp_cum.reshape(nc * nc, 5)[:, None, :] < mid[None, :, None]).sum(axis=2)
        self._opp_by_fifth = np.take_along_axis(self.opp_next.reshape(nc * nc, 5), k, axis=1).ravel()
        rob, opp = np.divmod(np.arange(nc * nc), nc)
        caught = (rob == opp)[:, None]
        is_tag = (np.arange(5) == TAG)[None, :]
        self._next_rob_sa = self.move[rob].ravel()  # (state * 5 + action,) robot cell after the action
        self._reward_sa = np.where(is_tag, np.where(caught, self.tag_reward, -self.tag_reward), -1.0).ravel()
        self._terminal_sa = (is_tag & caught).ravel()

    def _floor_distances(self) -> np.ndarray:
        """All-pairs shortest-path distances on the floor (breadth-first search)."""
        nc = self.num_cells
        dist = np.full((nc, nc), np.inf)
        for s in range(nc):
            dist[s, s] = 0
            queue = deque([s])
            while queue:
                c = queue.popleft()
                for a in range(4):
                    n = self.move[c, a]
                    if dist[s, n] == np.inf:
                        dist[s, n] = dist[s, c] + 1
                        queue.append(n)
        return dist.astype(np.int64)

    def _mdp_policy(self) -> np.ndarray:
        """Optimal action of the fully observable problem by value iteration (reference ``MDP`` policy)."""
        nc, g = self.num_cells, self.discount
        value = np.zeros((nc, nc))
        same = np.eye(nc, dtype=bool)
        for _ in range(10_000):
            q = np.empty((5, nc, nc))
            for a in range(5):
                nrob = self.move[:, a]
                # E[V(nrob, opp')] with opp' ~ opp_prob[rob, opp, :]
                cont = np.einsum("roj,rj->ro", self.opp_prob, value[nrob])
                reward = -1.0 if a != TAG else np.where(same, self.tag_reward, -self.tag_reward)
                q[a] = reward + g * cont
            q[TAG][same] = self.tag_reward  # tagging ends the episode
            new = q.max(axis=0)
            if np.max(np.abs(new - value)) < 1e-9:
                value = new
                break
            value = new
        self.mdp_value = value
        return q.argmax(axis=0).ravel().astype(np.int64)

    # ---------------------------------------------------------------- dynamics
    def step(self, states, action, random_numbers):
        """Robot moves or tags; the opponent moves away from the robot's current cell."""
        return self.step_mixed(states, np.full(len(states), action, dtype=np.int64), random_numbers)

    def step_mixed(self, states, actions, random_numbers):
        """Vectorised step with one action per particle (table lookups only)."""
        sidx = states[:, 0] * self.num_cells + states[:, 1]
        sa = sidx * 5 + actions  # (state, action) row of the lookup tables
        nxt = np.empty_like(states)
        nxt[:, 0] = nrob = self._next_rob_sa.take(sa)
        fifth = np.minimum((random_numbers * 5).astype(np.int64), 4)
        nxt[:, 1] = nopp = self._opp_by_fifth.take(sidx * 5 + fifth)
        rewards = self._reward_sa.take(sa)
        terminal = self._terminal_sa.take(sa)
        obs = np.where(nrob == nopp, self.same_cell_obs, nrob)
        return StepResult(nxt, rewards, obs, terminal)

    def observation_likelihood(self, next_states, action, obs_key):
        """Deterministic sensor: 1 where the state produces ``obs_key``, else 0."""
        rob, opp = next_states[:, 0], next_states[:, 1]
        obs = np.where(rob == opp, self.same_cell_obs, rob)
        return (obs == obs_key).astype(np.float64)

    # ------------------------------------------------------------------ bounds
    def upper_bound(self, states):
        """Shortest-path bound: walk straight to the opponent as if it stood still, then tag."""
        return self._sp_value[states[:, 0], states[:, 1]]

    def default_action(self, states, groups, weights):
        """MODE-MDP: the MDP action of each group's most probable state, for all of the group."""
        nc2 = self.num_cells * self.num_cells
        sidx = states[:, 0] * self.num_cells + states[:, 1]
        num_groups = int(groups.max()) + 1
        if num_groups <= 64:  # one weighted histogram per group, rows = groups
            mass = np.bincount(groups * nc2 + sidx, weights=weights, minlength=num_groups * nc2)
            mode = mass.reshape(num_groups, nc2).argmax(axis=1)
            return self.policy[mode][groups]
        ukeys, inv = dense_keys(groups * nc2 + sidx)
        mass = np.bincount(inv, weights=weights)
        ugroup = ukeys // nc2
        order = np.lexsort((-mass, ugroup))  # heaviest state first within each group
        sorted_groups = ugroup[order]
        first = order[np.concatenate(([True], sorted_groups[1:] != sorted_groups[:-1]))]
        lut = np.zeros(num_groups, dtype=np.int64)
        lut[ugroup[first]] = self.policy[ukeys[first] % nc2]
        return lut[groups]

    def tail_value(self, states):
        """Expected value of the patrol policy from each state (a valid, observation-only policy)."""
        return self.patrol_value[states[:, 0] * self.num_cells + states[:, 1]]

    def evaluate_patrol(self, route: np.ndarray) -> np.ndarray:
        """Exact value ``(nc * nc,)`` of "tag on the same-cell observation, else move ``route[robot]``".

        Policy evaluation, ``(I - gamma P) V = R``, with a sparse solve.
        """
        nc = self.num_cells
        n = nc * nc
        rob, opp = np.divmod(np.arange(n), nc)
        same = rob == opp
        reward = np.where(same, self.tag_reward, -1.0)  # the same-cell observation triggers a tag
        next_rob = self.move[rob, route[rob]]
        prob = self.opp_prob[rob, opp].copy()
        prob[same] = 0.0  # tagging ends the episode
        i, j = np.nonzero(prob)
        trans = sparse.csr_matrix((prob[i, j], (i, next_rob[i] * nc + j)), shape=(n, n))
        system = (sparse.identity(n, format="csc") - self.discount * trans).tocsc()
        return sparse_linalg.spsolve(system, reward)

    # ----------------------------------------------------------------- beliefs
    def initial_belief(self, rng):
        """All (robot, opponent) cell pairs, uniformly weighted (reference ``ApproxPrior``)."""
        nc = self.num_cells
        rob, opp = np.divmod(np.arange(nc * nc, dtype=np.int64), nc)
        return np.column_stack([rob, opp]), np.full(nc * nc, 1.0 / (nc * nc))

    def sample_initial_state(self, rng):
        """Robot and opponent cells uniformly at random (reference ``CreateStartState``)."""
        s = int(rng.integers(self.num_cells * self.num_cells))
        return np.array(divmod(s, self.num_cells), dtype=np.int64)

    def recover_belief(self, action, obs_key, rng):
        """States consistent with the last observation: the robot cell is observed directly."""
        nc = self.num_cells
        if obs_key == self.same_cell_obs:
            cells = np.arange(nc, dtype=np.int64)
            return np.column_stack([cells, cells]), np.full(nc, 1.0 / nc)
        opp = np.array([c for c in range(nc) if c != obs_key], dtype=np.int64)
        return np.column_stack([np.full(len(opp), obs_key), opp]), np.full(len(opp), 1.0 / len(opp))


def _patrol_policy(model: Tag) -> tuple[np.ndarray, np.ndarray]:
    """Patrol route (one move per robot cell) and its exact value, cached per (discount, reward)."""
    key = (model.discount, model.tag_reward)
    if key not in _PATROL_CACHE:
        route = np.full(model.num_cells, EAST, dtype=np.int64)
        best = model.evaluate_patrol(route).mean()
        for _ in range(8):  # coordinate ascent over the cells' moves
            improved = False
            for cell in range(model.num_cells):
                for a in range(4):
                    if a == route[cell] or model.move[cell, a] == cell:
                        continue
                    old, route[cell] = route[cell], a
                    value = model.evaluate_patrol(route).mean()
                    if value > best + 1e-9:
                        best, improved = value, True
                    else:
                        route[cell] = old
            if not improved:
                break
        _PATROL_CACHE[key] = route
    route = _PATROL_CACHE[key]
    return route.copy(), model.evaluate_patrol(route)


_PATROL_CACHE: dict[tuple[float, float], np.ndarray] = {}
