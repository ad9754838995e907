"""Compiled pieces for a model's own :meth:`~.model.BatchPOMDP.rollout` hook: groups as runs of a work array,
each rolled out on its own and split by observation after every step (the reference's
``DefaultPolicy::RecursiveValue``), as a stack of segments.

Rolling out group by group gives every particle the same sums, in the same order, as the solver's generic
loop over all groups at once, as long as a group's particles stay in their input order: the runs keep it,
and a split is a stable sort. Segments on the stack never overlap, so it never holds more than one per
particle.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .tree_kernels import stable_order

compiled = njit(cache=True)
inlined = njit(cache=True, inline="always")


@inlined
def discounts(gamma, horizon):
    """``gamma ** t`` for ``t = 0 .. horizon``, by repeated products as the generic loop's ``disc *= gamma``."""
    disc = np.empty(horizon + 1)
    disc[0] = 1.0
    for t in range(horizon):
        disc[t + 1] = disc[t] * gamma
    return disc


@compiled
def group_segments(groups):
    """The particles with each group a run, in input order (``work``), and a stack of one segment a group at
    step 0: ``(work, seg_start, seg_end, seg_t, top)``."""
    n = len(groups)
    work = np.argsort(groups, kind="mergesort")
    seg_start = np.empty(n, dtype=np.int64)
    seg_end = np.empty(n, dtype=np.int64)
    seg_t = np.zeros(n, dtype=np.int64)
    top = 0
    for j in range(n):
        if j == 0 or groups[work[j]] != groups[work[j - 1]]:
            if top:
                seg_end[top - 1] = j
            seg_start[top] = j
            top += 1
    if top:
        seg_end[top - 1] = n
    return work, seg_start, seg_end, seg_t, top


@inlined
def push_split(work, keys, scratch, s, m, t, seg_start, seg_end, seg_t, top):
    """Order ``work[s:s + m]`` stably by ``keys[:m]`` and push each run of equal keys as a segment at step ``t``;
    returns the new stack top."""
    same = True
    for j in range(1, m):
        if keys[j] != keys[0]:
            same = False
            break
    if same:  # the common case (Tag: the robot's own cell, one for the whole group): nothing to reorder
        if m:
            seg_start[top], seg_end[top], seg_t[top] = s, s + m, t
            top += 1
        return top
    order = stable_order(keys, m)
    for j in range(m):
        scratch[j] = work[s + order[j]]
    for j in range(m):
        work[s + j] = scratch[j]
    for j in range(m):
        if j == 0 or keys[order[j]] != keys[order[j - 1]]:
            if j:
                seg_end[top - 1] = s + j
            seg_start[top], seg_t[top] = s + j, t
            top += 1
    if m:
        seg_end[top - 1] = s + m
    return top


@inlined
def heaviest(key, work, s, e, weights, mass, seen):
    """The ``key`` (an int per particle, below ``len(mass)``) with the largest total weight in the segment
    ``work[s:e]``, the lowest on ties (as ``argmax`` of a weighted histogram). Weights add in segment order.
    Scratch: ``mass`` is zero and is left zero; ``seen`` (as long as the batch) lists the keys met."""
    distinct = 0
    for j in range(s, e):
        k = key[work[j]]
        if mass[k] == 0.0:
            seen[distinct] = k
            distinct += 1
        mass[k] += weights[work[j]]
    best_key = -1
    best = 0.0
    for j in range(distinct):
        k = seen[j]
        if best_key < 0 or mass[k] > best or (mass[k] == best and k < best_key):
            best_key, best = k, mass[k]
    for j in range(distinct):
        mass[seen[j]] = 0.0
    return best_key
