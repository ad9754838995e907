"""DESPOT online POMDP planner over batched numpy models.

Ye, Somani, Hsu, Lee, "DESPOT: Online POMDP Planning with Regularization",
JAIR 58 (2017), Algorithm 1 (BuildDESPOT) and its helpers; Somani et al.,
NIPS 2013.  Structure and defaults follow the reference C++ implementation
(github.com/AdaCompNUS/despot, ``src/solver/despot.cpp``):

* K scenarios: a particle sampled from the belief plus its own stream of
  uniforms, one per depth (``streams[depth, k]``);
* a sparse belief tree of belief and action nodes (:mod:`.tree`); every belief
  node keeps the scenario ids that reach it and their states;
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
  tree's bounds never include it;
* a model's :meth:`~BatchPOMDP.root_action_groups` make the trials take
  turns: trial ``i`` starts with the best action of group ``i % len(groups)``
  (upper bound plus decision reward); the returned action is still the best
  lower bound over all actions.
* ``Despot(model, config, root_actions=...)`` restricts the root to some of
  its actions: every trial starts among them, the root's bounds are theirs
  alone, and the search returns the best of them; deeper nodes choose among
  every action. It searches a decision taken a given way (what a sensor's
  data is worth: the search that buys it against the one that does not).

Speed matters because the plan improves with trials. The tree lives in arrays
and every walk over it (descent, backup, blockers, grouping of new children) is
one compiled call (:mod:`.tree_kernels`); Python only calls the model: a node
is expanded by one :meth:`~BatchPOMDP.step_mixed` call over all actions, and its
new children get their bounds from one ``upper_bound`` call and one
``lower_bound`` or rollout call, whatever their number.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import tree_kernels
from .belief import ParticleBelief
from .model import BatchPOMDP
from .tree import BeliefTree, QNode, VNode, tree_signature, tree_size  # noqa: F401 (re-exported)

__all__ = ["Despot", "DespotConfig", "QNode", "SearchResult", "VNode", "dense_keys", "tree_signature", "tree_size"]

_NEG_INF = float("-inf")
BUDGET_CLOCKS = ("wall", "trial_cpu")
_ALL_ACTIONS = np.empty(0, dtype=np.int64)  # no root action groups: every action is a trial's candidate at the root


@dataclass
class DespotConfig:
    """Solver parameters; defaults are those of the reference ``Config``.

    num_scenarios: K, sampled scenarios per search.
    search_depth: D, maximum tree depth (and length of each random stream).
    xi: target gap ratio in WEU (JAIR 2017 Eq. 6).
    pruning_constant: lambda, regularisation charged per policy-tree node.
    discount: per-step discount; ``None`` uses ``model.discount``.
    time_per_move: time budget per search in seconds, on ``budget_clock``.
    budget_clock: ``"wall"``, wall time from the start of the search, sampling
        and the root's bounds included (what a real-time planner needs); or
        ``"trial_cpu"``, CPU time of the trial loop only, as the reference
        counts its budget (``clock()`` around ``Trial`` and ``Backup``).
    max_trials: trial budget; when set it replaces the time budget and makes
        the search deterministic (same seed => same actions and trees).
    max_rollout_work: with ``max_trials``, the search also stops once its
        default-policy rollouts have stepped this many particle-steps (a
        deterministic bound on its cost where trials run deep and nodes keep
        their particles); ``None``: no such bound.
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
    budget_clock: str = "wall"
    max_trials: int | None = None
    max_rollout_work: int | None = None
    max_policy_sim_len: int = 90
    seed: int = 0


@dataclass
class SearchResult:
    """Figures of one search.

    action: chosen action; trials: completed trials; wall_time: seconds spent
    in :meth:`Despot.search`; root_lower / root_upper: root bounds (discounted
    value, reward units); root_value: value of the chosen action's lower bound
    (or of the default move); vnodes / qnodes: tree size; cpu_time: CPU seconds
    (``time.process_time``) spent in :meth:`Despot.search`; extra: root bounds
    before the first trial, and the wall and CPU seconds spent in trials
    (``trial_seconds``, ``trial_cpu_seconds``).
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
    cpu_time: float = 0.0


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


_kernels_loaded = False


def _load_kernels() -> None:
    """Compile or load the tree's kernels once per process, before the first search is timed."""
    global _kernels_loaded
    if not _kernels_loaded:
        tree_kernels.warm_up()
        _kernels_loaded = True


class Despot:
    """DESPOT planner for a :class:`BatchPOMDP`.

    Use :meth:`search` with a :class:`ParticleBelief` (or :meth:`search_particles`
    with explicit scenario states) each real step; the last tree stays in
    :attr:`root` for inspection until the next search.
    """

    def __init__(self, model: BatchPOMDP, config: DespotConfig | None = None,
                 root_actions: list[int] | None = None) -> None:
        """``root_actions``: the only actions the root may take (``None``: all of them). Every trial then starts
        among them (the model's ``root_action_groups`` are not used), the root's bounds are over them alone (its
        default move counts only when it is one of them) and the search returns the best of them; the root is
        expanded even when its bounds meet before any trial, so the returned action is always one of them."""
        self.model = model
        self.config = config or DespotConfig()
        c = self.config
        if c.num_scenarios < 1 or c.search_depth < 1:
            raise ValueError("num_scenarios and search_depth must be positive")
        if c.budget_clock not in BUDGET_CLOCKS:
            raise ValueError(f"budget_clock must be one of {BUDGET_CLOCKS}, not {c.budget_clock!r}")
        _load_kernels()
        self.rng = np.random.default_rng(c.seed)
        self.gamma = float(c.discount if c.discount is not None else model.discount)
        self._disc = [self.gamma**d for d in range(c.search_depth + 2)]  # discount ** depth
        self._tree: BeliefTree | None = None
        self._w = np.empty(0)
        self._streams = np.empty((0, 0))  # (D, K) uniforms
        self._decision_reward: np.ndarray | None = None  # per root action, see BatchPOMDP.decision_reward
        self._bonus = np.empty(0)  # the decision reward as the kernels take it: empty when there is none
        self._root_groups: list[np.ndarray] | None = None  # see BatchPOMDP.root_action_groups
        self._action_ids = np.arange(model.num_actions, dtype=np.int64)
        self._root_only: np.ndarray | None = None
        if root_actions is not None:
            only = np.array(root_actions, dtype=np.int64).reshape(-1)
            if len(only) == 0 or len(set(only.tolist())) != len(only) or only.min() < 0 \
                    or only.max() >= model.num_actions:
                raise ValueError(f"root_actions must be distinct actions of 0..{model.num_actions - 1}, "
                                 f"not {list(root_actions)}")
            self._root_only = only

    @property
    def root(self) -> VNode | None:
        """The last search's root belief node (a view of its tree), or ``None`` before the first search."""
        return None if self._tree is None else self._tree.vnode(0)

    # ------------------------------------------------------------------ search
    def search(self, belief: ParticleBelief) -> SearchResult:
        """Plan one action from ``belief``: sample K scenarios, build the tree, pick the action."""
        start, cpu_start = time.perf_counter(), time.process_time()
        states, weights = belief.sample(self.config.num_scenarios, self.rng)
        return self._build(states, weights, start, cpu_start)

    def search_particles(self, states: np.ndarray, weights: np.ndarray | None = None) -> SearchResult:
        """Plan from explicit scenario states ``(K, d)`` with weights ``(K,)`` (default uniform)."""
        start, cpu_start = time.perf_counter(), time.process_time()
        k = len(states)
        w = np.full(k, 1.0 / k) if weights is None else np.asarray(weights, dtype=np.float64)
        return self._build(np.asarray(states), w / w.sum(), start, cpu_start)

    def _build(self, states: np.ndarray, weights: np.ndarray, start: float, cpu_start: float) -> SearchResult:
        """BuildDESPOT (JAIR 2017 Alg. 1) under the configured budget."""
        c = self.config
        k = len(states)
        self._w = weights
        self._rollout_work = 0  # particle-steps of the default policy so far (max_rollout_work)
        # one uniform per scenario per depth; stored depth-major so a depth is one contiguous row
        self._streams = self.rng.random((c.search_depth, k))
        bonus = self.model.decision_reward()
        self._decision_reward = None if bonus is None else np.asarray(bonus, dtype=np.float64)
        self._bonus = np.empty(0) if bonus is None else np.ascontiguousarray(self._decision_reward)
        groups = self.model.root_action_groups()
        self._root_groups = None if groups is None else [np.array(g, dtype=np.int64) for g in groups]
        tree = self._tree
        if tree is None or tree.states.shape[1:] != states.shape[1:] or tree.states.dtype != states.dtype:
            tree = self._tree = BeliefTree(states.shape[1], states.dtype, self.model.num_actions)
        tree.reset(states)
        lower, upper, weight, action = self._bounds(tree.states[:k], tree.sid[:k], np.array([0, k]), 0)
        tree_kernels.init_root(tree.VF, tree.VI, k, lower[0], upper[0], weight[0], action[0],
                               float(c.pruning_constant), c.search_depth - 1)
        initial = (float(tree.VF[0, tree_kernels.V_LOWER]), float(tree.VF[0, tree_kernels.V_UPPER]))

        trials = 0
        trial_time = trial_cpu = 0.0
        while True:
            if c.max_trials is not None:
                if trials >= c.max_trials:
                    break
                if c.max_rollout_work is not None and self._rollout_work >= c.max_rollout_work:
                    break
            elif c.budget_clock == "wall":
                elapsed = time.perf_counter() - start
                # stop when the next trial is predicted to overrun (reference ConstructTree)
                if trials and elapsed + trial_time / trials > c.time_per_move:
                    break
                if elapsed >= c.time_per_move:
                    break
            elif trials and trial_cpu * (trials + 1) / trials >= c.time_per_move:  # the reference's own rule
                break
            if tree.VF[0, tree_kernels.V_UPPER] - tree.VF[0, tree_kernels.V_LOWER] <= 1e-6:  # root gap closed
                break
            t0, p0 = time.perf_counter(), time.process_time()
            self._trial(trials)  # Alg. 1, lines 3-6
            trial_time += time.perf_counter() - t0
            trial_cpu += time.process_time() - p0
            trials += 1
        if self._root_only is not None and tree.VI[0, tree_kernels.V_FIRST_Q] < 0:
            self._expand(0)  # the bounds met at once: the restricted root's value is still its own actions'

        root = self.root
        action, value = self.optimal_action(root, self._decision_reward)
        return SearchResult(
            action=action, trials=trials, wall_time=time.perf_counter() - start,
            root_lower=root.lower, root_upper=root.upper, root_value=value,
            vnodes=tree.num_vnodes, qnodes=tree.num_qnodes,
            extra={"initial_lower": initial[0], "initial_upper": initial[1], "trial_seconds": trial_time,
                   "trial_cpu_seconds": trial_cpu},
            cpu_time=time.process_time() - cpu_start,
        )

    # ------------------------------------------------------------------ trials
    def _trial(self, number: int = 0) -> None:
        """Explore one path from the root (JAIR 2017 Alg. 1, EXPLORE), expanding leaves on the way, and back it up.
        With the model's root action groups, trial ``number`` starts in group ``number % len(groups)``."""
        c = self.config
        num_actions = self.model.num_actions
        lam = float(c.pruning_constant)
        groups = self._root_groups
        if self._root_only is not None:
            root_actions = self._root_only
        else:
            root_actions = _ALL_ACTIONS if groups is None else groups[number % len(groups)]
        cur, expanded = 0, False
        while True:
            t = self._tree  # an expansion may have grown (replaced) the arrays
            status, cur = tree_kernels.descend(t.VF, t.VI, t.QF, t.QI, cur, 0, expanded, num_actions, float(c.xi),
                                               lam, lam > 0, c.search_depth, self._bonus, root_actions)
            if status == tree_kernels.DONE:
                break
            self._expand(cur)
            expanded = True
        tree_kernels.backup(t.VF, t.VI, t.QF, t.QI, cur, num_actions, lam)

    # --------------------------------------------------------------- expansion
    def _expand(self, v: int) -> None:
        """Create all action children of belief node ``v`` and their observation children (Alg. 1, EXPAND).

        Every action steps in one :meth:`~BatchPOMDP.step_mixed` call over ``A`` copies of the node's
        particles; a stable order by ``(action, observation)`` lays every child's particles out
        contiguously, in ascending action and key order (what a loop over the actions would give).
        """
        model = self.model
        tree = self._tree
        num_actions = model.num_actions
        d = int(tree.VI[v, tree_kernels.V_DEPTH])
        states, sid = tree.particles(v)
        n = len(sid)
        rn = self._streams[d].take(sid)  # scenario streams at this depth
        wv = self._w.take(sid)
        lam = float(self.config.pruning_constant)
        disc = self._disc[d]
        nxt, rew, obs, term = model.step_mixed(np.concatenate((states,) * num_actions),
                                               np.repeat(self._action_ids, n), np.concatenate((rn,) * num_actions))
        step_rewards = np.array([disc * float(np.dot(wv, rew[a * n:(a + 1) * n])) - lam for a in range(num_actions)])
        order, child_sid, child_start, child_action, child_obs = tree_kernels.group_children(
            np.ascontiguousarray(obs, dtype=np.int64), np.ascontiguousarray(term, dtype=np.bool_), sid, n,
            num_actions)
        m = len(order)
        tree.reserve(len(child_action), num_actions, m)
        base = tree.num_particles
        child_states = tree.states[base:base + m]
        if nxt.dtype == child_states.dtype:
            np.take(nxt, order, axis=0, out=child_states)
        else:
            child_states[:] = nxt[order]
        tree.sid[base:base + m] = child_sid
        tree.num_particles += m
        if m:
            lower, upper, weight, action = self._bounds(child_states, child_sid, child_start, d + 1)
        else:  # every scenario terminated
            lower = upper = weight = np.empty(0)
            action = np.empty(0, dtype=np.int64)
        tree_kernels.add_children(tree.VF, tree.VI, tree.QF, tree.QI, v, tree.num_vnodes, tree.num_qnodes,
                                  num_actions, step_rewards, child_start, child_action, child_obs, lower, upper,
                                  weight, action, base, d + 1, lam, self.config.search_depth - 1)
        tree.num_vnodes += len(child_action)
        tree.num_qnodes += num_actions
        if v == 0 and self._root_only is not None:
            self._restrict_root()

    def _restrict_root(self) -> None:
        """The root's actions outside ``root_actions`` get bounds of -inf, so that no backup, blocker or choice
        counts them; the root's default move too, unless it is one of them (then the root is as it was)."""
        t = self._tree
        first = int(t.VI[0, tree_kernels.V_FIRST_Q])
        out = np.ones(self.model.num_actions, dtype=bool)
        out[self._root_only] = False
        rows = first + np.flatnonzero(out)
        for col in (tree_kernels.Q_LOWER, tree_kernels.Q_UPPER, tree_kernels.Q_UTIL):
            t.QF[rows, col] = _NEG_INF
        if int(t.VI[0, tree_kernels.V_ACTION]) not in self._root_only:
            t.VF[0, tree_kernels.V_DEFAULT] = _NEG_INF
            t.VF[0, tree_kernels.V_LOWER] = t.QF[first + self._root_only, tree_kernels.Q_LOWER].max()

    def _bounds(self, states, sid, bounds_at, depth: int):
        """InitBounds for sibling nodes whose particles are the runs ``bounds_at[j] .. bounds_at[j + 1]``.

        One ``upper_bound`` call and one lower-bound batch (direct or rollout) for all of them; per node the
        weighted, discounted sums by ``np.add.reduceat``. Returns per node ``(lower, upper, weight,
        default action)``.
        """
        starts = bounds_at[:-1]
        counts = bounds_at[1:] - bounds_at[:-1]
        w = self._w.take(sid)
        disc = self._disc[depth]
        upper = np.add.reduceat(w * self.model.upper_bound(states), starts) * disc
        direct = self.model.lower_bound(states)
        if direct is not None:
            lb_particle, acts = direct
            first_actions = np.asarray(acts)[starts]
        else:
            lb_particle, first_actions = self._rollout(states, sid, counts, starts, depth, w)
        lower = np.add.reduceat(w * lb_particle, starts) * disc
        weight = np.add.reduceat(w, starts)
        return (np.ascontiguousarray(lower, dtype=np.float64), np.ascontiguousarray(upper, dtype=np.float64),
                weight, np.ascontiguousarray(first_actions, dtype=np.int64))

    def _rollout(self, states, sid, counts, starts, depth: int, w: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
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
        self._rollout_work += n * max(horizon, 1)
        groups = np.repeat(np.arange(len(counts), dtype=np.int64), counts)
        w = self._w.take(sid) if w is None else w  # the particles' weights, when the caller has not gathered them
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

