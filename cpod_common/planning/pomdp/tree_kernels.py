"""Compiled routines of DESPOT's array-backed belief tree (:mod:`.tree`): a trial's descent, the backups,
the regularisation's blockers, and the grouping and insertion of an expanded node's children.

A trial visits a dozen nodes, and each visit is a few comparisons per child; as Python over node objects
this cost as much as the model's work, about 20 µs per belief node (issue 19). Here the tree is four
arrays (belief-node floats and ints, action-node floats and ints, one row a node) and every walk over it
is one compiled call. The arithmetic is that of the former Python code, operation for operation and in
the same order (left to right, no fused multiply-add), so the bounds and the trees are the same to the
last bit.

Layout: the ``A`` action nodes of an expanded belief node are consecutive rows of ``QF``/``QI`` from
``V_FIRST_Q``; the children of an action node are consecutive rows of ``VF``/``VI`` from ``Q_FIRST``, in
ascending observation key; a belief node's particles are rows ``V_START .. V_START + V_COUNT`` of the
tree's particle store.
"""

from __future__ import annotations

import numpy as np
from numba import njit

compiled = njit(cache=True)
inlined = njit(cache=True, inline="always")

# belief nodes: VF (float64) and VI (int64) columns
V_LOWER, V_UPPER, V_UTIL, V_DEFAULT, V_WEIGHT = range(5)
V_DEPTH, V_PARENT, V_OBS, V_START, V_COUNT, V_FIRST_Q, V_ACTION = range(7)
VF_COLS, VI_COLS = 5, 7
# action nodes: QF (float64) and QI (int64) columns; Q_REWARD is the discounted weighted reward minus lambda
Q_REWARD, Q_LOWER, Q_UPPER, Q_UTIL = range(4)
Q_PARENT, Q_ACTION, Q_FIRST, Q_COUNT = range(4)
QF_COLS, QI_COLS = 4, 4

DONE, EXPAND = 0, 1  # what :func:`descend` asks of its caller
NEG_INF = -np.inf
_INSERTION_SORT_MAX = 32  # below this many keys a stable insertion sort beats np.argsort's allocation
_COUNTING_SORT_SPAN = 64  # keys that span at most this range (plus their number) sort by counting


@inlined
def _update_vnode(VF, VI, QF, v, num_actions):
    """Bellman backup of a belief node; bounds only ever tighten."""
    first = VI[v, V_FIRST_Q]
    if first < 0:
        return
    lower = VF[v, V_DEFAULT]
    upper = lower
    util = NEG_INF
    for q in range(first, first + num_actions):
        if QF[q, Q_LOWER] > lower:
            lower = QF[q, Q_LOWER]
        if QF[q, Q_UPPER] > upper:
            upper = QF[q, Q_UPPER]
        if QF[q, Q_UTIL] > util:
            util = QF[q, Q_UTIL]
    if lower > VF[v, V_LOWER]:
        VF[v, V_LOWER] = lower
    if upper < VF[v, V_UPPER]:
        VF[v, V_UPPER] = upper
    if util < VF[v, V_UTIL]:
        VF[v, V_UTIL] = util


@inlined
def _update_qnode(VF, QF, QI, q, lam):
    """Step reward plus the children's bounds, summed in key order; bounds only ever tighten."""
    lower = QF[q, Q_REWARD]
    upper = lower
    util = lower + lam
    first = QI[q, Q_FIRST]
    for c in range(first, first + QI[q, Q_COUNT]):
        lower += VF[c, V_LOWER]
        upper += VF[c, V_UPPER]
        util += VF[c, V_UTIL]
    if lower > QF[q, Q_LOWER]:
        QF[q, Q_LOWER] = lower
    if upper < QF[q, Q_UPPER]:
        QF[q, Q_UPPER] = upper
    if util < QF[q, Q_UTIL]:
        QF[q, Q_UTIL] = util


@compiled
def backup(VF, VI, QF, QI, v, num_actions, lam):
    """Propagate bounds from belief node ``v`` to the root (JAIR 2017 Alg. 1, procedure BACKUP)."""
    while True:
        _update_vnode(VF, VI, QF, v, num_actions)
        q = VI[v, V_PARENT]
        if q < 0:
            return
        _update_qnode(VF, QF, QI, q, lam)
        v = QI[q, Q_PARENT]


@inlined
def _grandparent(VI, QI, v):
    q = VI[v, V_PARENT]
    return -1 if q < 0 else QI[q, Q_PARENT]


@inlined
def _find_blocker(VF, VI, QI, v, lam):
    """Nearest ancestor whose subtree cannot beat its default policy after lambda charges, or -1."""
    cur = v
    count = 1
    while cur >= 0:
        if VF[cur, V_UTIL] - count * lam <= VF[cur, V_DEFAULT]:
            return cur
        count += 1
        cur = _grandparent(VI, QI, cur)
    return -1


@inlined
def _collapse(VF, v):
    """A node's bounds become its default policy's value."""
    VF[v, V_LOWER] = VF[v, V_DEFAULT]
    VF[v, V_UPPER] = VF[v, V_DEFAULT]
    VF[v, V_UTIL] = VF[v, V_DEFAULT]


@compiled
def exploit_blockers(VF, VI, QF, QI, v, num_actions, lam):
    """Collapse blocked subtrees to their default policy (reference ``ExploitBlockers``)."""
    cur = v
    while cur >= 0:
        blocker = _find_blocker(VF, VI, QI, cur, lam)
        if blocker < 0:
            return
        q = VI[cur, V_PARENT]
        if q < 0 or blocker == cur:
            _collapse(VF, cur)
        else:  # the blocked action's children, cur among them
            first = QI[q, Q_FIRST]
            for c in range(first, first + QI[q, Q_COUNT]):
                _collapse(VF, c)
        backup(VF, VI, QF, QI, cur, num_actions, lam)
        cur = _grandparent(VI, QI, cur)


@inlined
def _stop_or_expand(VF, VI, QF, QI, cur, num_actions, lam, regularised):
    """The checks at a node a trial reaches: DONE (gap closed), EXPAND (a leaf) or -1 (descend further)."""
    if regularised:
        exploit_blockers(VF, VI, QF, QI, cur, num_actions, lam)
    if VF[cur, V_UPPER] - VF[cur, V_LOWER] <= 0.0:
        return DONE
    if VI[cur, V_FIRST_Q] < 0:
        return EXPAND
    return -1


@compiled
def descend(VF, VI, QF, QI, cur, root, expanded, num_actions, xi, lam, regularised, depth_limit, bonus,
            root_actions):
    """One trial's walk (JAIR 2017 Alg. 1, procedure EXPLORE) from ``cur`` until it ends or needs a leaf expanded.

    Returns ``(DONE, node)``: back up from ``node``; or ``(EXPAND, node)``: expand ``node`` and call again with
    ``expanded=True``. Each node takes the action with the largest upper bound (the first on ties; at the root
    plus ``bonus``, the model's decision reward, when it has one, and among ``root_actions`` only, in their order,
    when that is not empty: the trial's root action group), then the child with the largest weighted
    excess uncertainty (the last on ties), and the trial stops at depth D, at WEU <= 0 or where the gap is closed.
    """
    if not expanded:
        status = _stop_or_expand(VF, VI, QF, QI, cur, num_actions, lam, regularised)
        if status >= 0:
            return status, cur
    while True:
        first = VI[cur, V_FIRST_Q]
        qstar = first
        if cur == root and len(root_actions) > 0:  # a* = argmax_a U(b0, a) + R_now(a), within this trial's group
            qstar = first + root_actions[0]
            best_u = QF[qstar, Q_UPPER] + (bonus[root_actions[0]] if len(bonus) > 0 else 0.0)
            for a in root_actions[1:]:
                u = QF[first + a, Q_UPPER] + (bonus[a] if len(bonus) > 0 else 0.0)
                if u > best_u:
                    best_u, qstar = u, first + a
        elif cur == root and len(bonus) > 0:  # a* = argmax_a U(b0, a) + R_now(a)
            best_u = QF[first, Q_UPPER] + bonus[QI[first, Q_ACTION]]
            for q in range(first + 1, first + num_actions):
                u = QF[q, Q_UPPER] + bonus[QI[q, Q_ACTION]]
                if u > best_u:
                    best_u, qstar = u, q
        else:  # a* = argmax_a U(b, a)
            best_u = QF[first, Q_UPPER]
            for q in range(first + 1, first + num_actions):
                if QF[q, Q_UPPER] > best_u:
                    best_u, qstar = QF[q, Q_UPPER], q
        root_gap = VF[root, V_UPPER] - VF[root, V_LOWER]
        best = -1
        best_weu = NEG_INF
        c0 = QI[qstar, Q_FIRST]
        for c in range(c0, c0 + QI[qstar, Q_COUNT]):
            # WEU(b') = gap(b') - xi * |Phi_b'| / K * gap(b0)  (JAIR 2017 Eq. 6)
            weu = VF[c, V_UPPER] - VF[c, V_LOWER] - xi * VF[c, V_WEIGHT] * root_gap
            if weu >= best_weu:
                best_weu, best = weu, c
        if best < 0:  # every scenario terminated under a*
            return DONE, cur
        cur = best
        if VI[cur, V_DEPTH] >= depth_limit or best_weu <= 0.0:
            return DONE, cur
        status = _stop_or_expand(VF, VI, QF, QI, cur, num_actions, lam, regularised)
        if status >= 0:
            return status, cur


@inlined
def stable_order(keys, k):
    """Indices that sort ``keys[:k]`` ascending, equal keys in their first order (a stable sort): by counting
    where the keys span a small range (sensor readings, cells), else insertion sort or numpy's merge sort."""
    idx = np.empty(k, dtype=np.int64)
    if k == 0:
        return idx
    lo = keys[0]
    hi = keys[0]
    for i in range(1, k):
        if keys[i] < lo:
            lo = keys[i]
        elif keys[i] > hi:
            hi = keys[i]
    if 0 <= hi - lo <= k + _COUNTING_SORT_SPAN:  # (a difference that overflowed is negative)
        count = np.zeros(hi - lo + 2, dtype=np.int64)
        for i in range(k):
            count[keys[i] - lo + 1] += 1
        for v in range(1, hi - lo + 2):
            count[v] += count[v - 1]
        for i in range(k):
            v = keys[i] - lo
            idx[count[v]] = i
            count[v] += 1
        return idx
    if k > _INSERTION_SORT_MAX:
        return np.argsort(keys[:k], kind="mergesort")
    for i in range(k):
        j = i
        while j > 0 and keys[idx[j - 1]] > keys[i]:
            idx[j] = idx[j - 1]
            j -= 1
        idx[j] = i
    return idx


@compiled
def group_children(obs, terminal, sid, n, num_actions):
    """The children of an expanded node, from its ``A * n`` stepped rows (row ``a * n + i``: action ``a``,
    particle ``i``).

    Terminal rows leave the tree; the others are ordered by (action, observation key), stably. Returns
    ``(order, child_sid, child_start, child_action, child_obs)``: the kept rows in that order, their scenario
    ids, and per child the first position in ``order`` (plus one final end), its action and its key.
    """
    total = n * num_actions
    order = np.empty(total, dtype=np.int64)
    child_sid = np.empty(total, dtype=np.int64)
    child_start = np.empty(total + 1, dtype=np.int64)
    child_action = np.empty(total, dtype=np.int64)
    child_obs = np.empty(total, dtype=np.int64)
    rows = np.empty(n, dtype=np.int64)
    keys = np.empty(n, dtype=np.int64)
    m = 0
    c = 0
    for a in range(num_actions):
        k = 0
        for i in range(n):
            r = a * n + i
            if not terminal[r]:
                rows[k] = r
                keys[k] = obs[r]
                k += 1
        if k == 0:
            continue
        idx = stable_order(keys, k)
        for j in range(k):
            key = keys[idx[j]]
            if j == 0 or key != child_obs[c - 1]:
                child_start[c] = m
                child_action[c] = a
                child_obs[c] = key
                c += 1
            r = rows[idx[j]]
            order[m] = r
            child_sid[m] = sid[r - a * n]
            m += 1
    child_start[c] = m
    return order[:m], child_sid[:m], child_start[:c + 1], child_action[:c], child_obs[:c]


@compiled
def add_children(VF, VI, QF, QI, v, nv, nq, num_actions, step_rewards, child_start, child_action, child_obs,
                 lower, upper, weight, default_action, particle_base, depth, lam, last_depth):
    """Insert node ``v``'s ``A`` action nodes at row ``nq`` and its children at row ``nv`` (Alg. 1, EXPAND).

    Children get InitBounds from their summed particle bounds (``lower``/``upper``, already discounted): the
    upper bound is charged lambda and closed onto the lower one where it falls below it or at the last depth
    (reference ``InitBounds``); each action node sums its step reward and its children's bounds.
    """
    VI[v, V_FIRST_Q] = nq
    for a in range(num_actions):
        q = nq + a
        QF[q, Q_REWARD] = step_rewards[a]
        QI[q, Q_PARENT] = v
        QI[q, Q_ACTION] = a
        QI[q, Q_FIRST] = nv
        QI[q, Q_COUNT] = 0
    for j in range(len(child_action)):
        c = nv + j
        a = child_action[j]
        q = nq + a
        if QI[q, Q_COUNT] == 0:
            QI[q, Q_FIRST] = c
        QI[q, Q_COUNT] += 1
        init_node(VF, VI, c, q, child_obs[j], depth, particle_base + child_start[j],
                  child_start[j + 1] - child_start[j], lower[j], upper[j], weight[j], default_action[j], lam,
                  last_depth)
    for a in range(num_actions):
        q = nq + a
        low = QF[q, Q_REWARD]
        up = low
        first = QI[q, Q_FIRST]
        for c in range(first, first + QI[q, Q_COUNT]):
            low += VF[c, V_LOWER]
            up += VF[c, V_UPPER]
        QF[q, Q_LOWER] = low
        QF[q, Q_UPPER] = up
        QF[q, Q_UTIL] = up + lam


@inlined
def init_node(VF, VI, c, parent, obs, depth, start, count, lower, upper, weight, default_action, lam, last_depth):
    """A new belief node's fields and initial bounds (reference ``InitBounds``)."""
    VI[c, V_DEPTH] = depth
    VI[c, V_PARENT] = parent
    VI[c, V_OBS] = obs
    VI[c, V_START] = start
    VI[c, V_COUNT] = count
    VI[c, V_FIRST_Q] = -1
    VI[c, V_ACTION] = default_action
    VF[c, V_WEIGHT] = weight
    VF[c, V_LOWER] = lower
    VF[c, V_DEFAULT] = lower
    VF[c, V_UTIL] = upper
    up = upper - lam
    # close the gap where no more search can happen
    VF[c, V_UPPER] = lower if (up < lower or depth == last_depth) else up


@compiled
def init_root(VF, VI, count, lower, upper, weight, default_action, lam, last_depth):
    """The root: node 0, particles 0 .. count of the store."""
    init_node(VF, VI, 0, -1, -1, 0, 0, count, lower, upper, weight, default_action, lam, last_depth)


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel now, on a two-node tree, so that no search pays for it."""
    VF = np.zeros((4, VF_COLS))
    VI = np.full((4, VI_COLS), -1, dtype=np.int64)
    QF = np.zeros((2, QF_COLS))
    QI = np.zeros((2, QI_COLS), dtype=np.int64)
    one = np.ones(1)
    init_root(VF, VI, 1, 0.0, 1.0, 1.0, 0, 0.0, 9)
    order, sid, start, action, obs = group_children(np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.bool_),
                                                    np.zeros(1, dtype=np.int64), 1, 2)
    add_children(VF, VI, QF, QI, 0, 1, 0, 2, np.zeros(2), start, action, obs, one, one, one,
                 np.zeros(1, dtype=np.int64), 1, 1, 0.0, 9)
    descend(VF, VI, QF, QI, 0, 0, False, 2, 0.95, 0.1, True, 9, np.zeros(0), np.zeros(0, dtype=np.int64))
    backup(VF, VI, QF, QI, 1, 2, 0.0)
    exploit_blockers(VF, VI, QF, QI, 1, 2, 0.1)

