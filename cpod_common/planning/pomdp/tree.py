"""DESPOT's belief tree in arrays, and read-only node views over it.

The tree of one search is a sparse tree of belief nodes (a set of scenarios that share one
action-observation history, Ye et al., JAIR 2017, Sec. 3) and action nodes. :class:`BeliefTree` stores it
as rows of four arrays (the layout is in :mod:`.tree_kernels`, which walks them) and keeps every belief
node's particles, states and scenario ids, in one store where the node's particles are consecutive rows.
The arrays are reused from search to search and double when full; a tree that is no longer referenced
leaves its arrays to the next tree of the same shape (a new ``Despot`` a decision, as the ego makes, would
otherwise page in fresh memory for every tree: 0.1 s for a RockSample(7,8) search of 200 trials).

:class:`VNode` and :class:`QNode` are views of one row, with the attributes the node objects had
(``states``, ``sid``, ``depth``, ``lower`` …, ``children``), for inspection and for
:func:`tree_signature`; they read the arrays at the time of access.
"""

from __future__ import annotations

import numpy as np

from . import tree_kernels as k


class BeliefTree:
    """Node arrays and the particle store of one search; ``num_vnodes``/``num_qnodes`` rows are in use."""

    def __init__(self, state_dim: int, state_dtype, num_actions: int) -> None:
        self.num_actions = num_actions
        self._key = (state_dim, np.dtype(state_dtype).str)
        arrays = _SPARE.pop(self._key, None)
        if arrays is None:
            arrays = (np.empty((1024, k.VF_COLS)), np.empty((1024, k.VI_COLS), dtype=np.int64),
                      np.empty((1024, k.QF_COLS)), np.empty((1024, k.QI_COLS), dtype=np.int64),
                      np.empty((4096, state_dim), dtype=state_dtype), np.empty(4096, dtype=np.int64))
        self.VF, self.VI, self.QF, self.QI, self.states, self.sid = arrays
        self.num_vnodes = self.num_qnodes = self.num_particles = 0

    def __del__(self) -> None:
        if _SPARE is None:  # interpreter shutdown
            return
        spare = _SPARE.get(self._key)
        if spare is None or len(spare[5]) < len(self.sid):  # keep the larger set
            _SPARE[self._key] = (self.VF, self.VI, self.QF, self.QI, self.states, self.sid)

    def reset(self, states: np.ndarray) -> None:
        """Empty the tree and store the root's particles ``states`` (scenario ``i`` is row ``i``)."""
        n = len(states)
        self.num_vnodes, self.num_qnodes, self.num_particles = 1, 0, 0
        self.reserve(1, 0, n)
        self.states[:n] = states
        self.sid[:n] = np.arange(n)
        self.num_particles = n

    def reserve(self, vnodes: int, qnodes: int, particles: int) -> None:
        """Room for that many more rows of each kind (doubling, so that growing costs O(1) a row)."""
        nv, nq, npart = self.num_vnodes, self.num_qnodes, self.num_particles
        if nv + vnodes > len(self.VF):
            self.VF, self.VI = _grown(self.VF, nv, nv + vnodes), _grown(self.VI, nv, nv + vnodes)
        if nq + qnodes > len(self.QF):
            self.QF, self.QI = _grown(self.QF, nq, nq + qnodes), _grown(self.QI, nq, nq + qnodes)
        if npart + particles > len(self.sid):
            need = npart + particles
            self.states, self.sid = _grown(self.states, npart, need), _grown(self.sid, npart, need)

    def particles(self, v: int) -> tuple[np.ndarray, np.ndarray]:
        """Views of belief node ``v``'s states ``(n, d)`` and scenario ids ``(n,)``."""
        s0 = self.VI[v, k.V_START]
        s1 = s0 + self.VI[v, k.V_COUNT]
        return self.states[s0:s1], self.sid[s0:s1]

    def vnode(self, v: int) -> "VNode":
        return VNode(self, v)


_SPARE: dict[tuple, tuple] = {}  # (state width, dtype) -> the arrays of a tree nobody references any more


def _grown(a: np.ndarray, used: int, rows: int) -> np.ndarray:
    """A copy of ``a``'s first ``used`` rows in an array of at least ``rows`` rows (a power-of-two multiple)."""
    size = len(a)
    while size < rows:
        size *= 2
    out = np.empty((size,) + a.shape[1:], dtype=a.dtype)
    out[:used] = a[:used]
    return out


class VNode:
    """Belief node ``index`` of a :class:`BeliefTree`: the scenarios (``sid``) that share one history.

    Bounds are absolute discounted values as seen from the root (``sum_k w_k * discount**depth * V_k``), as in
    the reference.
    """

    __slots__ = ("tree", "index")

    def __init__(self, tree: BeliefTree, index: int) -> None:
        self.tree = tree
        self.index = int(index)

    def __eq__(self, other) -> bool:
        return isinstance(other, VNode) and other.tree is self.tree and other.index == self.index

    def __hash__(self) -> int:
        return hash((id(self.tree), self.index))

    def _f(self, col: int) -> float:
        return float(self.tree.VF[self.index, col])

    def _i(self, col: int) -> int:
        return int(self.tree.VI[self.index, col])

    states = property(lambda self: self.tree.particles(self.index)[0], doc="(n, d) particle states")
    sid = property(lambda self: self.tree.particles(self.index)[1], doc="(n,) int64 scenario ids")
    depth = property(lambda self: self._i(k.V_DEPTH))
    weight = property(lambda self: self._f(k.V_WEIGHT), doc="sum of the weights of the scenarios here")
    lower = property(lambda self: self._f(k.V_LOWER))
    upper = property(lambda self: self._f(k.V_UPPER))
    util_upper = property(lambda self: self._f(k.V_UTIL), doc="upper bound without the lambda charge")
    default_value = property(lambda self: self._f(k.V_DEFAULT), doc="lower bound of the default policy")
    default_action = property(lambda self: self._i(k.V_ACTION))

    @property
    def obs(self) -> int | None:
        """Observation key on the edge from the parent (``None`` at the root)."""
        return None if self._i(k.V_PARENT) < 0 else self._i(k.V_OBS)

    @property
    def parent(self) -> "QNode | None":
        q = self._i(k.V_PARENT)
        return None if q < 0 else QNode(self.tree, q)

    @property
    def children(self) -> "list[QNode] | None":
        """The action nodes, indexed by action, once expanded."""
        first = self._i(k.V_FIRST_Q)
        return None if first < 0 else [QNode(self.tree, first + a) for a in range(self.tree.num_actions)]


class QNode:
    """Action node ``index``; ``children`` maps observation key -> :class:`VNode` (ascending keys)."""

    __slots__ = ("tree", "index")

    def __init__(self, tree: BeliefTree, index: int) -> None:
        self.tree = tree
        self.index = int(index)

    def _f(self, col: int) -> float:
        return float(self.tree.QF[self.index, col])

    def _i(self, col: int) -> int:
        return int(self.tree.QI[self.index, col])

    action = property(lambda self: self._i(k.Q_ACTION))
    step_reward = property(lambda self: self._f(k.Q_REWARD), doc="discounted weighted reward minus lambda")
    lower = property(lambda self: self._f(k.Q_LOWER))
    upper = property(lambda self: self._f(k.Q_UPPER))
    util_upper = property(lambda self: self._f(k.Q_UTIL))
    parent = property(lambda self: VNode(self.tree, self._i(k.Q_PARENT)))

    @property
    def children(self) -> "dict[int, VNode]":
        first = self._i(k.Q_FIRST)
        return {int(self.tree.VI[c, k.V_OBS]): VNode(self.tree, c) for c in range(first, first + self._i(k.Q_COUNT))}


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
