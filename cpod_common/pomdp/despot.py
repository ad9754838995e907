"""DESPOT online POMDP planner over batched numpy models.

Ye, Somani, Hsu, Lee, "DESPOT: Online POMDP Planning with Regularization",
JAIR 58 (2017), Algorithm 1 (BuildDESPOT) and its helpers; Somani et al.,
NIPS 2013.  Structure and defaults follow the reference C++ implementation
(github.com/AdaCompNUS/despot, ``src/solver/despot.cpp``):

* K scenarios: a particle sampled from the belief plus its own stream of
  uniforms, one per depth (``streams[k, depth]``);
* a sparse belief tree of :class:`VNode` (belief) and :class:`QNode`
  (action) nodes; every VNode keeps the int array of scenario ids that reach it
  and their states;
* trials descend by the action with the largest upper bound, then the
  observation child with the largest weighted excess uncertainty (WEU), and
  stop at depth D, at WEU <= 0 or when the node's gap is closed;
* bounds are backed up along the trial path; the regularisation constant
  lambda is charged per action node (Eq. 5 of the paper) and blocked
  sub-policies are pruned (``ExploitBlockers``);
* the root action is the one with the best (regularised) lower bound
  (``OptimalAction``);
* a model's :meth:`~BatchPOMDP.decision_reward` (a reward of the decision
  taken now, scored on the current belief) is added only where the root's
  action is chosen: the trial's first action and the returned action. The
  tree's bounds never include it.

Speed matters because the plan improves with trials: a node is expanded by one
batched ``model.step`` per action, the new children of all actions get their
bounds from one concatenated batch (one ``upper_bound`` call and one batched
rollout or ``lower_bound`` call), grouping uses array ops, and no Python loop
runs over particles.
"""

from __future__ import annotations

import time
from itertools import accumulate
from dataclasses import dataclass, field

import numpy as np

from .belief import ParticleBelief
from .model import BatchPOMDP

_NEG_INF = float("-inf")


@dataclass
class DespotConfig:
    """Solver parameters; defaults are those of the reference ``Config``.

    num_scenarios: K, sampled scenarios per search.
    search_depth: D, maximum tree depth (and length of each random stream).
    xi: target gap ratio in WEU (JAIR 2017 Eq. 6).
    pruning_constant: lambda, regularisation charged per policy-tree node.
    discount: per-step discount; ``None`` uses ``model.discount``.
    time_per_move: wall-clock budget per search in seconds (sampling included).
    max_trials: trial budget; when set it replaces the time budget and makes
        the search deterministic (same seed => same actions and trees).
    max_policy_sim_len: maximum rollout length of the default policy.
    seed: seed of the solver's ``numpy.random.Generator`` (scenario sampling
        and random streams).
    """

    num_scenarios: int = 500
    search_depth: int = 90
    xi: float = 0.95
    pruning_constant: float = 0.0
    discount: float | None = None
    time_per_move: float = 1.0
    max_trials: int | None = None
    max_policy_sim_len: int = 90
    seed: int = 0


@dataclass
class SearchResult:
    """Figures of one search.

    action: chosen action; trials: completed trials; wall_time: seconds spent
    in :meth:`Despot.search`; root_lower / root_upper: root bounds (discounted
    value, reward units); root_value: value of the chosen action's lower bound
    (or of the default move); vnodes / qnodes: tree size; extra: root bounds
    before the first trial and the seconds spent in trials.
    """

    action: int
    trials: int
    wall_time: float
    root_lower: float
    root_upper: float
    root_value: float
    vnodes: int
    qnodes: int
    extra: dict = field(default_factory=dict)


class VNode:
    """Belief node: the scenarios (``sid``) that share one action-observation history.

    Bounds are absolute discounted values as seen from the root
    (``sum_k w_k * discount**depth * V_k``), as in the reference.
    """

    __slots__ = (
        "states", "sid", "depth", "weight", "parent", "obs", "children",
        "lower", "upper", "util_upper", "default_value", "default_action",
    )

    def __init__(self, states, sid, depth, weight, parent, obs):
        self.states = states  # (n, d) particle states at this node
        self.sid = sid  # (n,) int64 scenario ids
        self.depth = depth
        self.weight = weight  # sum of scenario weights reaching this node
        self.parent = parent  # QNode or None at the root
        self.obs = obs  # observation key on the edge from the parent
        self.children = None  # list of QNode indexed by action, once expanded
        self.lower = 0.0
        self.upper = 0.0
        self.util_upper = 0.0  # upper bound without the lambda charge
        self.default_value = 0.0  # lower bound of the default policy
        self.default_action = 0


class QNode:
    """Action node below a :class:`VNode`; ``children`` maps obs key -> VNode (ascending keys)."""

    __slots__ = ("parent", "action", "step_reward", "children", "lower", "upper", "util_upper")

    def __init__(self, parent, action):
        self.parent = parent
        self.action = action
        self.step_reward = 0.0  # discounted weighted reward minus lambda
        self.children = {}
        self.lower = 0.0
        self.upper = 0.0
        self.util_upper = 0.0


def dense_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted unique ``keys`` and the inverse map, like ``np.unique(..., return_inverse=True)``.

    Fast paths for the common cases in trees: one distinct key (no sort) and a
    small key range (a presence table instead of a sort).
    """
    n = len(keys)
    lo = keys.min()
    hi = keys.max()
    if lo == hi:
        return keys[:1], np.zeros(n, dtype=np.int64)
    span = int(hi - lo)
    if span == 1:  # two keys, e.g. a binary sensor
        return np.array([lo, hi], dtype=keys.dtype), (keys - lo).astype(np.int64, copy=False)
    if span <= 4 * n + 64:
        shifted = (keys - lo).astype(np.int64, copy=False)
        counts = np.bincount(shifted, minlength=span + 1)
        present = np.flatnonzero(counts)
        if len(present) == span + 1:  # every key in the range occurs
            return present + lo, shifted
        remap = np.zeros(span + 1, dtype=np.int64)
        remap[present] = np.arange(len(present))
        return present + lo, remap[shifted]
    uniq, inv = np.unique(keys, return_inverse=True)
    return uniq, inv.astype(np.int64, copy=False)


class Despot:
    """DESPOT planner for a :class:`BatchPOMDP`.

    Use :meth:`search` with a :class:`ParticleBelief` (or :meth:`search_particles`
    with explicit scenario states) each real step; the last tree stays in
    :attr:`root` for inspection until the next search.
    """

    def __init__(self, model: BatchPOMDP, config: DespotConfig | None = None) -> None:
        self.model = model
        self.config = config or DespotConfig()
        c = self.config
        if c.num_scenarios < 1 or c.search_depth < 1:
            raise ValueError("num_scenarios and search_depth must be positive")
        self.rng = np.random.default_rng(c.seed)
        self.gamma = float(c.discount if c.discount is not None else model.discount)
        self._disc = [self.gamma**d for d in range(c.search_depth + 2)]  # discount ** depth
        self.root: VNode | None = None
        self._w = np.empty(0)
        self._streams = np.empty((0, 0))  # (D, K) uniforms
        self._vnodes = 0
        self._qnodes = 0
        self._decision_reward: np.ndarray | None = None  # per root action, see BatchPOMDP.decision_reward
        self._root_groups: list[list[int]] | None = None  # see BatchPOMDP.root_action_groups

    # ------------------------------------------------------------------ search
    def search(self, belief: ParticleBelief) -> SearchResult:
        """Plan one action from ``belief``: sample K scenarios, build the tree, pick the action."""
        start = time.perf_counter()
        states, weights = belief.sample(self.config.num_scenarios, self.rng)
        return self._build(states, weights, start)

    def search_particles(self, states: np.ndarray, weights: np.ndarray | None = None) -> SearchResult:
        """Plan from explicit scenario states ``(K, d)`` with weights ``(K,)`` (default uniform)."""
        start = time.perf_counter()
        k = len(states)
        w = np.full(k, 1.0 / k) if weights is None else np.asarray(weights, dtype=np.float64)
        return self._build(np.asarray(states), w / w.sum(), start)

    def _build(self, states: np.ndarray, weights: np.ndarray, start: float) -> SearchResult:
        """BuildDESPOT (JAIR 2017 Alg. 1) under the configured budget."""
        c = self.config
        k = len(states)
        self._w = weights
        # one uniform per scenario per depth; stored depth-major so a depth is one contiguous row
        self._streams = self.rng.random((c.search_depth, k))
        self._vnodes, self._qnodes = 1, 0
        bonus = self.model.decision_reward()
        self._decision_reward = None if bonus is None else np.asarray(bonus, dtype=np.float64)
        groups = self.model.root_action_groups()
        self._root_groups = None if groups is None else [list(g) for g in groups]
        root = VNode(states, np.arange(k, dtype=np.int64), 0, float(weights.sum()), None, None)
        self._init_children([root], states, root.sid, [k], 0)
        self.root = root
        initial = (root.lower, root.upper)

        trials = 0
        trial_time = 0.0
        while True:
            if c.max_trials is not None:
                if trials >= c.max_trials:
                    break
            else:
                elapsed = time.perf_counter() - start
                # stop when the next trial is predicted to overrun (reference ConstructTree)
                if trials and elapsed + trial_time / trials > c.time_per_move:
                    break
                if elapsed >= c.time_per_move:
                    break
            if root.upper - root.lower <= 1e-6:  # root gap closed
                break
            t0 = time.perf_counter()
            self._backup(self._trial(root, trials))  # Alg. 1, lines 3-6
            trial_time += time.perf_counter() - t0
            trials += 1

        action, value = self.optimal_action(root, self._decision_reward)
        return SearchResult(
            action=action, trials=trials, wall_time=time.perf_counter() - start,
            root_lower=root.lower, root_upper=root.upper, root_value=value,
            vnodes=self._vnodes, qnodes=self._qnodes,
            extra={"initial_lower": initial[0], "initial_upper": initial[1], "trial_seconds": trial_time},
        )

    # ------------------------------------------------------------------ trials
    def _trial(self, root: VNode, number: int = 0) -> VNode:
        """Explore one path (JAIR 2017 Alg. 1, procedure EXPLORE); returns the last node. With the model's
        root action groups, trial ``number`` starts in group ``number % len(groups)``."""
        depth_limit = self.config.search_depth
        xi = self.config.xi
        regularised = self.config.pruning_constant > 0
        cur = root
        while True:
            if regularised:
                self._exploit_blockers(cur)
            if cur.upper - cur.lower <= 0.0:
                break
            if cur.children is None:
                self._expand(cur)
            if cur is root and (self._decision_reward is not None or self._root_groups is not None):
                bonus = self._decision_reward  # a* = argmax_a U(b0, a) + R_now(a), within this trial's group
                first = cur.children if self._root_groups is None else [
                    cur.children[a] for a in self._root_groups[number % len(self._root_groups)]]
                qstar = max(first, key=lambda q: q.upper + (0.0 if bonus is None else bonus[q.action]))
            else:
                qstar = max(cur.children, key=_upper_of)  # a* = argmax_a U(b, a); first on ties
            root_gap = root.upper - root.lower
            best = None
            best_weu = _NEG_INF
            for child in qstar.children.values():
                # WEU(b') = gap(b') - xi * |Phi_b'| / K * gap(b0)  (JAIR 2017 Eq. 6)
                weu = child.upper - child.lower - xi * child.weight * root_gap
                if weu >= best_weu:
                    best_weu, best = weu, child
            if best is None:  # every scenario terminated under a*
                break
            cur = best
            if cur.depth >= depth_limit or best_weu <= 0.0:
                break
        return cur

    def _backup(self, vnode: VNode) -> None:
        """Propagate bounds from ``vnode`` to the root (Alg. 1, procedure BACKUP)."""
        while True:
            self._update_vnode(vnode)
            q = vnode.parent
            if q is None:
                return
            self._update_qnode(q)
            vnode = q.parent

    @staticmethod
    def _update_vnode(v: VNode) -> None:
        """Bellman backup of a belief node; bounds only ever tighten."""
        if v.children is None:
            return
        lower = upper = v.default_value
        util = _NEG_INF
        for q in v.children:
            if q.lower > lower:
                lower = q.lower
            if q.upper > upper:
                upper = q.upper
            if q.util_upper > util:
                util = q.util_upper
        if lower > v.lower:
            v.lower = lower
        if upper < v.upper:
            v.upper = upper
        if util < v.util_upper:
            v.util_upper = util

    def _update_qnode(self, q: QNode) -> None:
        """Sum of the step reward and the children's bounds; bounds only ever tighten."""
        lower = upper = q.step_reward
        util = q.step_reward + self.config.pruning_constant
        for v in q.children.values():
            lower += v.lower
            upper += v.upper
            util += v.util_upper
        if lower > q.lower:
            q.lower = lower
        if upper < q.upper:
            q.upper = upper
        if util < q.util_upper:
            q.util_upper = util

    # ------------------------------------------------------------ regularisation
    def _find_blocker(self, vnode: VNode) -> VNode | None:
        """Nearest ancestor whose subtree cannot beat its default policy after lambda charges."""
        lam = self.config.pruning_constant
        cur, count = vnode, 1
        while cur is not None:
            if cur.util_upper - count * lam <= cur.default_value:
                return cur
            count += 1
            cur = None if cur.parent is None else cur.parent.parent
        return None

    def _exploit_blockers(self, vnode: VNode) -> None:
        """Collapse blocked subtrees to their default policy (reference ``ExploitBlockers``)."""
        cur = vnode
        while cur is not None:
            blocker = self._find_blocker(cur)
            if blocker is None:
                return
            nodes = [cur] if (cur.parent is None or blocker is cur) else list(cur.parent.children.values())
            for node in nodes:
                node.lower = node.upper = node.util_upper = node.default_value
            self._backup(cur)
            cur = None if cur.parent is None else cur.parent.parent

    # --------------------------------------------------------------- expansion
    def _expand(self, v: VNode) -> None:
        """Create all action children of ``v`` and their observation children (Alg. 1, EXPAND).

        Every action steps in one :meth:`~BatchPOMDP.step_mixed` call over ``A`` copies of the node's
        particles, and one stable sort by ``(action, observation)`` lays every child's particles out
        contiguously, in ascending action and key order (what a loop over the actions would give).
        """
        model = self.model
        d = v.depth
        n = len(v.sid)
        num_actions = model.num_actions
        rn = self._streams[d].take(v.sid)  # scenario streams at this depth
        wv = self._w[v.sid]
        lam = self.config.pruning_constant
        disc = self._disc[d]
        actions = np.repeat(np.arange(num_actions, dtype=np.int64), n)
        nxt, rew, obs, term = model.step_mixed(np.concatenate((v.states,) * num_actions), actions,
                                               np.concatenate((rn,) * num_actions))
        qnodes = [QNode(v, a) for a in range(num_actions)]
        for a, q in enumerate(qnodes):
            q.step_reward = disc * float(np.dot(wv, rew[a * n:(a + 1) * n])) - lam
        v.children = qnodes
        self._qnodes += num_actions
        rows = np.flatnonzero(~term) if term.any() else None  # terminal scenarios leave the tree
        if rows is None:
            order = np.lexsort((obs, actions))
        elif len(rows):
            order = rows[np.lexsort((obs[rows], actions[rows]))]
        else:
            order = rows
        if len(order):
            act_o, obs_o = actions[order], obs[order]
            cut = np.flatnonzero((act_o[1:] != act_o[:-1]) | (obs_o[1:] != obs_o[:-1])) + 1
            starts = np.concatenate(([0], cut))
            counts = np.diff(np.append(starts, len(order))).tolist()
            children = []
            for a, k in zip(act_o[starts].tolist(), obs_o[starts].tolist()):
                child = VNode(None, None, d + 1, 0.0, qnodes[a], k)
                qnodes[a].children[k] = child
                children.append(child)
            sid = v.sid[order % n]  # row a * n + k holds particle k
            self._init_children(children, nxt[order], sid, counts, d + 1)
            self._vnodes += len(children)
        for q in qnodes:
            lower = upper = q.step_reward
            for child in q.children.values():
                lower += child.lower
                upper += child.upper
            q.lower, q.upper, q.util_upper = lower, upper, upper + lam

    def _init_children(self, nodes: list[VNode], states, sid, counts: list[int], depth: int) -> None:
        """InitBounds for a batch of sibling nodes whose particles are consecutive runs of ``counts``.

        One ``upper_bound`` call and one lower-bound batch (direct or rollout)
        for all of them; per-node weighted sums by ``np.add.reduceat``.
        """
        c = self.config
        ends = list(accumulate(counts))
        starts = [e - k for e, k in zip(ends, counts)]
        starts_arr = np.array(starts, dtype=np.int64)
        w = self._w[sid]
        disc = self._disc[depth]
        ub = np.add.reduceat(w * self.model.upper_bound(states), starts_arr) * disc
        direct = self.model.lower_bound(states)
        if direct is not None:
            lb_particle, acts = direct
            first_actions = np.asarray(acts)[starts_arr]
        else:
            lb_particle, first_actions = self._rollout(states, sid, counts, starts_arr, depth)
        lb = np.add.reduceat(w * lb_particle, starts_arr) * disc
        wsum = np.add.reduceat(w, starts_arr)
        lam = c.pruning_constant
        last_depth = c.search_depth - 1
        for node, s0, s1, lo, up, wt, act in zip(
            nodes, starts, ends, lb.tolist(), ub.tolist(), wsum.tolist(), first_actions.tolist(),
        ):
            node.states = states[s0:s1]
            node.sid = sid[s0:s1]
            node.weight = wt
            node.lower = node.default_value = lo
            node.default_action = act
            node.util_upper = up
            up -= lam
            # close the gap where no more search can happen (reference InitBounds)
            node.upper = lo if (up < lo or depth == last_depth) else up

    def _rollout(self, states, sid, counts, starts, depth: int) -> tuple[np.ndarray, np.ndarray]:
        """Batched default-policy rollouts of all particles of several nodes at once.

        Particles start grouped by node (consecutive runs of ``counts``);
        after every step groups are split by observation, so a group always
        shares one history (reference ``DefaultPolicy::RecursiveValue``).
        Rollouts stop at depth D, after ``max_policy_sim_len`` (or the model's
        ``max_rollout_steps``) steps, where ``tail_value`` closes them.  Returns per-particle discounted
        values relative to ``depth`` and each node's first action. A model's :meth:`~BatchPOMDP.rollout` hook,
        when it has one, does the whole loop in one call.
        """
        model = self.model
        gamma = self.gamma
        n = len(states)
        horizon = min(self.config.search_depth - depth, self.config.max_policy_sim_len,
                      model.max_rollout_steps or self.config.max_policy_sim_len)
        groups = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
        w = self._w[sid]
        # np.take keeps the rows C-ordered (fancy indexing the columns would give a Fortran-ordered copy)
        streams = np.take(self._streams[depth:depth + horizon], sid, axis=1) if horizon > 0 else np.empty((0, n))
        fused = model.rollout(states, groups, w, streams)
        if fused is not None:
            values, acts = fused
            return values, np.asarray(acts)[starts]
        values = np.zeros(n)
        first_actions = None
        idx = np.arange(n)
        disc = 1.0
        num_groups = len(counts)
        for t in range(horizon):
            acts = model.default_action(states, groups, w)
            if first_actions is None:
                first_actions = np.asarray(acts)[starts]
            nxt, rew, obs, term = model.step_mixed(states, acts, self._streams[depth + t].take(sid))
            values[idx] += disc * rew
            disc *= gamma
            if term.any():
                alive = np.flatnonzero(~term)
                if len(alive) == 0:
                    return values, first_actions
                idx, nxt, sid, w = idx[alive], nxt[alive], sid[alive], w[alive]
                groups, obs = groups[alive], obs[alive]
            states = nxt
            okeys, oinv = dense_keys(obs)
            if len(okeys) > 1:  # split groups by observation; dense ids stay below n
                if num_groups == 1:
                    groups = oinv
                    num_groups = len(okeys)
                else:
                    ukeys, groups = dense_keys(groups * len(okeys) + oinv)
                    num_groups = len(ukeys)
        if first_actions is None:  # no step left: use the model's default for the first action
            first_actions = np.asarray(model.default_action(states, groups, w))[starts]
        values[idx] += disc * model.tail_value(states)  # streams exhausted: trivial bound
        return values, first_actions

    # ------------------------------------------------------------------ action
    @staticmethod
    def optimal_action(v: VNode, decision_reward: np.ndarray | None = None) -> tuple[int, float]:
        """Action with the best lower bound at ``v``, or its default move (reference ``OptimalAction``);
        ``decision_reward`` (per action, at the root) is added to each action's value before comparing."""
        def now(a: int) -> float:
            return 0.0 if decision_reward is None else float(decision_reward[a])

        best_a, best_v = -1, _NEG_INF
        for q in v.children or ():
            value = q.lower + now(q.action)
            if value > best_v:
                best_a, best_v = q.action, value
        default = v.default_value + now(v.default_action)
        if default > best_v:
            best_a, best_v = v.default_action, default
        return best_a, best_v


def _upper_of(q: QNode) -> float:
    """Sort key: the action node's upper bound."""
    return q.upper


def tree_signature(v: VNode) -> tuple:
    """Hashable serialisation of a subtree: structure, scenario ids and exact bounds.

    Two searches with the same seed and trial budget must give equal signatures.
    """
    kids = ()
    if v.children is not None:
        kids = tuple(
            (q.action, q.step_reward, q.lower, q.upper,
             tuple((obs, tree_signature(c)) for obs, c in q.children.items()))
            for q in v.children
        )
    return (v.depth, v.obs, v.lower, v.upper, v.default_action, tuple(v.sid.tolist()), kids)


def tree_size(v: VNode) -> int:
    """Number of belief nodes in the subtree rooted at ``v``."""
    if v.children is None:
        return 1
    return 1 + sum(tree_size(c) for q in v.children for c in q.children.values())
