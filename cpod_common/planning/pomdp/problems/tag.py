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

Rollouts, two ways (``rollout_cut``):

* ``None`` (default), the reference's: the default policy rolls out to the
  search depth D (at most ``max_policy_sim_len`` steps), and the trivial bound
  ``-1 / (1 - gamma)`` (``TrivialParticleLowerBound``: the best worst-case
  reward, -1 a move, for ever) closes what is left;
* a number of steps, e.g. 15: rollouts stop there and continue with the exact
  expected value of a *patrol* policy -- tag when the "same cell" observation
  arrives, otherwise follow a fixed route that depends only on the (observed)
  robot cell. That policy uses observations only, so the value is still a
  valid lower bound; it is much tighter than the trivial one, and rollouts
  six times shorter buy more trials.

Whole rollouts run in one compiled call (:meth:`Tag.rollout`), with the values
of the solver's generic loop to the last bit.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse
import scipy.sparse.linalg as sparse_linalg
from numba import njit

from ..despot import dense_keys
from ..model import BatchPOMDP, StepResult
from ..rollout_kernels import discounts, group_segments, heaviest, push_split
from .tag_floor import EAST, NORTH, SOUTH, TAG, WEST, TagFloor  # noqa: F401 (the actions, re-exported)

TAG_MAP = ("#####...##", "#####...##", "#####...##", "..........", "..........")  # rows y = 0..4
TAG_PRUNING_CONSTANT = 0.01  # reference tag/main.cpp InitializeDefaultParameters
PATROL_ROLLOUT_CUT = 15  # steps, where rollouts stop for the patrol policy's value when the cut is on


class Tag(BatchPOMDP):
    """Laser-free Tag on the 29-cell map; see the module docstring."""

    def __init__(self, discount: float = 0.95, tag_reward: float = 10.0, rollout_cut: int | None = None) -> None:
        if rollout_cut is not None and rollout_cut < 1:
            raise ValueError("rollout_cut must be a positive number of steps, or None")
        self.num_actions = 5
        self.discount = discount
        self.state_dim = 2
        self.state_dtype = np.int64
        self.tag_reward = tag_reward
        self.floor = floor = TagFloor(TAG_MAP, tag_reward)
        self.num_cells = floor.num_cells
        self.same_cell_obs = floor.num_cells
        self.move, self.opp_prob = floor.move, floor.opp_prob
        self._sp_value = floor.shortest_path_value(discount, tag_reward)  # (rob, opp)
        self.policy = self._mdp_policy()  # (rob * nc + opp,) optimal fully observable action
        self.max_rollout_steps = rollout_cut
        if rollout_cut is None:  # the reference: -1 a step for ever
            self._tail = np.full(self.num_cells**2, -1.0 / (1.0 - discount))
        else:
            _, self._tail = _patrol_policy(self)  # the patrol's value (nc * nc,), by (rob, opp)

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
        f = self.floor
        sidx = states[:, 0] * self.num_cells + states[:, 1]
        sa = sidx * 5 + actions  # (state, action) row of the lookup tables
        nxt = np.empty_like(states)
        nxt[:, 0] = nrob = f.next_rob_sa.take(sa)
        fifth = np.minimum((random_numbers * 5).astype(np.int64), 4)
        nxt[:, 1] = nopp = f.opp_by_fifth.take(sidx * 5 + fifth)
        rewards = f.reward_sa.take(sa)
        terminal = f.terminal_sa.take(sa)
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
        """Where a rollout stops: the patrol policy's expected value with the cut, else ``-1 / (1 - gamma)``."""
        return self._tail[states[:, 0] * self.num_cells + states[:, 1]]

    def rollout(self, states, groups, weights, random_numbers):
        """MODE-MDP rolled out for ``len(random_numbers)`` steps and closed by :meth:`tail_value`, in one
        compiled call (the solver's hook; the generic loop's values and first actions to the last bit)."""
        f = self.floor
        return _mode_mdp_rollouts(np.ascontiguousarray(states, dtype=np.int64),
                                  np.ascontiguousarray(groups, dtype=np.int64),
                                  np.ascontiguousarray(weights, dtype=np.float64),
                                  np.ascontiguousarray(random_numbers, dtype=np.float64), self.discount,
                                  self.num_cells, self.policy, f.next_rob_sa, f.opp_by_fifth, f.reward_sa,
                                  f.terminal_sa, self._tail)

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


@njit(cache=True)
def _mode_mdp_rollouts(states, groups, weights, u, gamma, nc, policy, next_rob_sa, opp_by_fifth, reward_sa,
                       terminal_sa, tail):
    """Every group's MODE-MDP rollout (reference ``DefaultPolicy::RecursiveValue``), group by group.

    A group takes the MDP action of its heaviest state (the lowest state index on ties, as ``argmax`` of the
    generic code's weighted histogram), steps, and splits by observation; each subgroup carries on alone. The
    particles of a group stay in their input order, so every sum runs in the generic loop's order.
    """
    n = states.shape[0]
    horizon = u.shape[0]
    disc = discounts(gamma, horizon)
    values = np.zeros(n)
    first = np.zeros(n, dtype=np.int64)
    sidx = states[:, 0] * nc + states[:, 1]
    work, seg_start, seg_end, seg_t, top = group_segments(groups)
    mass = np.zeros(nc * nc)
    seen = np.empty(n, dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    scratch = np.empty(n, dtype=np.int64)
    while top:
        top -= 1
        s, e, t = seg_start[top], seg_end[top], seg_t[top]
        if t < horizon or t == 0:  # a group acts (at depth D only to name its first action)
            a = policy[heaviest(sidx, work, s, e, weights, mass, seen)]
            if t == 0:
                for j in range(s, e):
                    first[work[j]] = a
        if t == horizon:
            for j in range(s, e):
                values[work[j]] += disc[t] * tail[sidx[work[j]]]
            continue
        alive = s
        for j in range(s, e):
            i = work[j]
            sa = sidx[i] * 5 + a
            nrob = next_rob_sa[sa]
            nopp = opp_by_fifth[sidx[i] * 5 + min(int(u[t, i] * 5.0), 4)]
            values[i] += disc[t] * reward_sa[sa]
            if terminal_sa[sa]:
                continue
            sidx[i] = nrob * nc + nopp
            keys[alive - s] = nc if nrob == nopp else nrob
            work[alive] = i
            alive += 1
        top = push_split(work, keys, scratch, s, alive - s, t + 1, seg_start, seg_end, seg_t, top)
    return values, first
