"""Compiled per-particle kernels of the CPoD POMDP: the transition, rewards, observation and default policy.

The model's arithmetic is a few dozen small operations per vehicle pair. As numpy calls over batches of ~35
particles, each operation cost more in call overhead than in arithmetic (about 0.25 ms a step, 0.3 s a
decision). numba compiles these loops once per machine (``cache=True`` keeps the machine code under
``__pycache__``; the first compile takes ~10 s, loading it ~0.5 s, see :func:`warm_up`), and a step of 100
particles then takes under ten microseconds, with the same numbers as the numpy code to the last bit.
:class:`~cpod_common.planning.cpod_model.CpodModel` documents the model; this module only evaluates it.

The particle loops live in :func:`_step_rows` and :func:`_vote_rows`, each called once per batch: a
per-particle inlined function with a dozen array arguments paid a reference-count increment and decrement
per array per call, which cost several times its arithmetic.

Layout (see ``cpod_model``): a particle row is ``[s_ego, v_ego, (s, v, intention, route, braking) × M]``. Joint index 0
is the ego, ``1 + j`` is vehicle ``j``. Every vehicle has the ego's length ``L`` (the planner does not know
the others' sizes). Constants come in a float array ``P`` indexed by the ``P_*`` names below; zones in a
``(Z, 7)`` array of rows ``(p, q, enter_p, exit_p, enter_q, exit_q, p_must_yield)``; where two routes share lanes,
``shared[p, q]`` holds the arc lengths on q where that shared part begins and ends (a diverge ends it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..world import geometry, give_way
from ..world.intention import Intention

# the CpodConfig fields in P, in this order (CpodModel builds P from them)
PARAM_NAMES = ("step_s", "accel", "decel", "comfort_decel", "ego_length", "crash_margin", "r_goal", "r_crash",
               "crash_speed_weight", "r_action", "k_speed", "v_max", "r_comm", "r_intention", "r_ttc",
               "ttc_threshold_s", "p_yield", "speed_gain", "max_accel", "brake", "min_gap", "time_headway",
               "yield_margin_s", "accel_noise", "speed_bin", "intention_switch", "brake_hold_s")
(P_DT, P_ACCEL, P_DECEL, P_COMFORT, P_LEN, P_CRASH_MARGIN, P_R_GOAL, P_R_CRASH, P_CRASH_SPEED, P_R_ACTION, P_K_SPEED,
 P_V_MAX, P_R_COMM, P_R_INTENTION, P_R_TTC, P_TTC, P_P_YIELD, P_GAIN, P_MAX_ACCEL, P_BRAKE, P_MIN_GAP, P_HEADWAY,
 P_YIELD_MARGIN, P_NOISE, P_SPEED_BIN, P_SWITCH, P_BRAKE_HOLD) = range(len(PARAM_NAMES))

ACCELERATE, DECELERATE, CONSTANT = 0, 1, 2
AGGRESSIVE = int(Intention.AGGRESSIVE)
GRID_INV = 2.0  # 1 / cpod_model.GRID
EGO_EXIT_MARGIN_M = 2.5  # the ego waits for a vehicle until it is this far past the zone's exit [m]
APPROACH_M = 80.0  # a vehicle farther than this from a zone does not count as approaching it [m]
STOP_MARGIN_M = 1.0  # a vehicle that gives way stops this far before the zone [m]
VEH_COLS = 5  # cpod_model.VEH_COLS: s, v, intention, route, braking
MAX_OBS_SLOTS = 10  # 6 bits a vehicle: at most 10 speeds fit an int64 key
TWO53 = 9007199254740992.0  # 2**53
INF = np.inf

# numpy's error model (a division by zero gives inf or nan, as in the numpy code it replaced), cached on disk
compiled = njit(cache=True, error_model="numpy")
inlined = njit(cache=True, error_model="numpy", inline="always")  # small helpers, folded into their callers


@inlined
def _mix(x):
    """A splitmix64 finaliser: spreads every bit of ``x`` over the result."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


@inlined
def _uniform(u, col):
    """The ``col``-th further uniform of a particle whose stream number is ``u``: a splitmix64 hash of its 53
    bits and the column (1-based), so every vehicle's draws are independent and fixed by the scenario."""
    x = _mix(np.uint64(u * TWO53) + np.uint64(col) * np.uint64(0x9E3779B97F4A7C15))
    return np.float64(x >> np.uint64(11)) / TWO53


@inlined
def _idm(v, gap, v_lead, P):
    desired = P[P_MIN_GAP] + max(0.0, v * P[P_HEADWAY] + v * (v - v_lead) / (2.0 * math.sqrt(P[P_MAX_ACCEL] * P[P_BRAKE])))
    x = desired / max(gap, 0.1)
    return P[P_MAX_ACCEL] * (1.0 - x * x)


@inlined
def _gap_on(i, k, S, R, offset, shared, L):
    """Bumper gap from joint vehicle ``i`` to ``k`` where ``k`` is ahead of it on a shared path (on the lanes both
    routes share, not past a diverge), else inf."""
    s_on = S[k] + offset[R[i], R[k]]
    if shared[R[i], R[k], 0] <= S[k] < shared[R[i], R[k], 1] and s_on > S[i]:
        return s_on - S[i] - L
    return INF


@inlined
def _in_sight_table(o, k, S, R, sight, sight_inv):
    """A clear sight line from joint vehicle ``o`` to ``k`` in the table (buildings, range, field of view); a
    vehicle off the table (an absent hypothesis, parked far away) has none."""
    n = sight.shape[1]
    i, j = np.int64(S[o] * sight_inv), np.int64(S[k] * sight_inv)
    return 0 <= i < n and 0 <= j < n and sight[R[o], i, R[k], j] != 0


@inlined
def _sight_of(o, k, G, S, R, k1, sight, sight_inv):
    """:func:`_sees` with ``G[b]``, the gaps from ``o`` to every vehicle along its path, already known."""
    if not _in_sight_table(o, k, S, R, sight, sight_inv):
        return False
    g = G[k]
    if g < INF:
        for b in range(k1):
            if b != o and b != k and G[b] < g:
                return False
    return True


@inlined
def _sees(o, k, S, R, k1, offset, shared, L, sight, sight_inv):
    """Does joint vehicle ``o`` see ``k``: a clear sight line in the table (:func:`_in_sight_table`), and no
    other vehicle between them on ``o``'s path (the IOV hides the road right ahead of it)?"""
    if not _in_sight_table(o, k, S, R, sight, sight_inv):
        return False
    g = _gap_on(o, k, S, R, offset, shared, L)
    if g < INF:
        for b in range(k1):
            if b != o and b != k and _gap_on(o, b, S, R, offset, shared, L) < g:
                return False
    return True


@inlined
def _unoccluded(o, k, S, R, xy, occl):
    """No standing vehicle of the decision (``occl`` rows: x, y, cos and sin of its heading, half length, half width,
    its joint index or -1) is on the line from joint vehicle ``o``'s centre to ``k``'s, positions from the routes'
    ``xy`` tables (a parked van hides the pedestrian in front of it)."""
    g = xy.shape[1] - 1
    io, ik = min(np.int64(S[o] * GRID_INV), g), min(np.int64(S[k] * GRID_INV), g)
    ax, ay, bx, by = xy[R[o], io, 0], xy[R[o], io, 1], xy[R[k], ik, 0], xy[R[k], ik, 1]
    for b in range(occl.shape[0]):
        owner = np.int64(occl[b, 6])
        if owner != o and owner != k and _crosses_box(ax, ay, bx, by, occl[b, 0], occl[b, 1], occl[b, 2], occl[b, 3],
                                                      occl[b, 4], occl[b, 5]):
            return False
    return True


_crosses_box = inlined(geometry.segment_crosses_box)
_stop_point = inlined(give_way.stop_point)
_clear_time = inlined(give_way.clear_time)
_must_wait_for = inlined(give_way.must_wait_for)


@inlined
def _give_way_stop(i, S, V, R, zones, L, accel, exit_margin, yield_margin, offset, shared, sight, sight_inv):
    """Where joint vehicle ``i`` must stop to give way (inf when its way is clear): the rule of
    :mod:`cpod_common.world.give_way` at every zone where it must yield and has not committed, with the model's
    constants (no point of no return, no speed cap while clearing, vehicles as points on the other route,
    ``exit_margin`` [m] past its exit, ``APPROACH_M`` before its entry), accelerating at ``accel``. With a sight
    table, only a vehicle that ``i`` sees counts: a driver gives way to what it sees (the IOV to the main-road
    vehicle once past the corner)."""
    stop = INF
    for z in range(zones.shape[0]):
        if zones[z, 6] == 0.0 or R[i] != np.int64(zones[z, 0]):
            continue
        stop_z = _stop_point(S[i], V[i], L, zones[z, 2], STOP_MARGIN_M, INF)
        if stop_z == INF:
            continue
        t_clear = _clear_time(S[i], V[i], L, zones[z, 3], accel, INF)
        q, enter_q, exit_q = np.int64(zones[z, 1]), zones[z, 4], zones[z, 5]
        for k in range(len(S)):
            if R[k] == q and _must_wait_for(S[k], V[k], 0.0, enter_q, exit_q, t_clear, exit_margin, APPROACH_M,
                                             yield_margin) and (
                    sight_inv == 0.0 or _sees(i, k, S, R, len(S), offset, shared, L, sight, sight_inv)):
                stop = min(stop, stop_z)
                break
    return stop


@inlined
def _violator_stop(i, S, V, R, I, zones, L, accel, exit_margin, yield_margin):
    """Where joint vehicle ``i`` must stop for a vehicle that will not give way to it (AGGRESSIVE: "without any sense
    to negotiate") at a zone where ``i`` has the right of way: the give-way rule with the roles turned round (inf
    when its way is clear)."""
    stop = INF
    for z in range(zones.shape[0]):
        if zones[z, 6] != 0.0 or R[i] != np.int64(zones[z, 0]):
            continue
        stop_z = _stop_point(S[i], V[i], L, zones[z, 2], STOP_MARGIN_M, INF)
        if stop_z == INF:
            continue
        t_clear = _clear_time(S[i], V[i], L, zones[z, 3], accel, INF)
        q, enter_q, exit_q = np.int64(zones[z, 1]), zones[z, 4], zones[z, 5]
        for k in range(len(S)):
            if R[k] == q and I[k] == AGGRESSIVE and _must_wait_for(S[k], V[k], 0.0, enter_q, exit_q, t_clear,
                                                                    exit_margin, APPROACH_M, yield_margin):
                stop = min(stop, stop_z)
                break
    return stop


@inlined
def _load(states, i, m, ego_route, S, V, R, I, B):
    """Particle ``i`` of ``states`` into the joint arrays (index 0 the ego, ``1 + j`` vehicle ``j``)."""
    S[0] = states[i, 0]
    V[0] = states[i, 1]
    R[0] = ego_route
    B[0] = 0.0
    for j in range(m):
        c = 2 + VEH_COLS * j
        S[j + 1] = states[i, c]
        V[j + 1] = states[i, c + 1]
        I[j + 1] = np.int64(states[i, c + 2])
        R[j + 1] = np.int64(states[i, c + 3])
        B[j + 1] = states[i, c + 4]


@inlined
def _zone_interval(s0, s1, enter, exit_):
    """The share of a step, ``(from, to)`` in [0, 1], during which a vehicle moving evenly from ``s0`` to ``s1`` is
    strictly inside ``(enter, exit_)``; ``from >= to`` when it never is."""
    if s1 <= s0:  # standing (the model never reverses)
        return (0.0, 1.0) if enter < s0 < exit_ else (1.0, 0.0)
    inv = 1.0 / (s1 - s0)
    return max((enter - s0) * inv, 0.0), min((exit_ - s0) * inv, 1.0)


@inlined
def _allowed_at(allowed, s):
    return allowed[min(np.int64(s * GRID_INV), len(allowed) - 1)]


@compiled
def _scratch(k1):
    """Work arrays of one joint state, M + 1 each: S, V, R, I, A, S1, V1, the gaps after a step from the
    ego (G0) and from the IOV (GI), and the braking each vehicle goes on with (B). Allocated once per public
    kernel call and handed down, so a rollout's steps allocate nothing."""
    return (np.empty(k1), np.empty(k1), np.empty(k1, dtype=np.int64), np.zeros(k1, dtype=np.int64), np.empty(k1),
            np.empty(k1), np.empty(k1), np.full(k1, INF), np.full(k1, INF), np.zeros(k1))


@compiled
def _step_rows(cur, nxt, todo, act, pin, u, m, ego_route, v_ref, offset, shared, zones, allowed, speed_factor, coop,
               sight, sight_inv, iov, goal_s, P, xy, occl, sw, reward, obs, terminal, work):
    """Step each particle ``i`` with ``todo[i]`` under its action ``act[i]`` (``3 * a_cpod + a_acc``, or ``a_acc``
    with ``a_cpod`` pinned to ``pin`` >= 0): writes ``nxt[i]``, ``reward[i]``, ``obs[i]`` and ``terminal[i]``.

    The particle loop lives here, not around a per-particle function: an inlined call per particle with a
    dozen array arguments cost more in reference counting than its arithmetic.
    """
    S, V, R, I, A, S1, V1, G0, GI, B = work  # G0[0] and GI stay INF where nothing writes them
    k1 = m + 1
    dt, L = P[P_DT], P[P_LEN]
    g_max = v_ref.shape[1] - 1
    nz = zones.shape[0]
    # an observed braking goes on for brake_hold_s on average: it ends this step with this chance
    release = 1.0 if P[P_BRAKE_HOLD] <= 0.0 else 1.0 - math.exp(-dt / P[P_BRAKE_HOLD])
    for i in range(cur.shape[0]):
        if not todo[i]:
            continue
        action = act[i] if pin < 0 else 3 * pin + act[i]
        a_cpod, a_acc = action // 3, action % 3
        ui = u[i]
        _load(cur, i, m, ego_route, S, V, R, I, B)
        # obstacles, paper Eq. (4)-(6): intention speed, IDM to the leader, yielding with probability p_yield, and
        # an observed braking that goes on (a driver brakes for a reason, seen by the model or not)
        for j in range(1, k1):
            target = speed_factor[I[j]] * v_ref[R[j], min(np.int64(S[j] * GRID_INV), g_max)]
            a = min(max(P[P_GAIN] * (target - V[j]), -P[P_BRAKE]), P[P_MAX_ACCEL])
            best, lead = INF, 0
            for k in range(k1):
                if k != j:
                    g = _gap_on(j, k, S, R, offset, shared, L)
                    if g < best:
                        best, lead = g, k
            a = min(a, _idm(V[j], best, V[lead], P))
            if I[j] != AGGRESSIVE and _uniform(ui, j) < P[P_P_YIELD]:
                stop = _give_way_stop(j, S, V, R, zones, L, P[P_MAX_ACCEL], 0.5 * L, P[P_YIELD_MARGIN], offset, shared,
                                      sight, sight_inv)
                if stop < INF:
                    a = min(a, _idm(V[j], stop - S[j], 0.0, P))
            if B[j] < 0.0 and P[P_BRAKE_HOLD] > 0.0:
                a = min(a, B[j])
            a += (2.0 * _uniform(ui, m + j) - 1.0) * P[P_NOISE]
            A[j] = min(max(a, -P[P_BRAKE] - 2.0), P[P_MAX_ACCEL])
        # the ego through its speed governor
        a = P[P_ACCEL] if a_acc == ACCELERATE else (P[P_DECEL] if a_acc == DECELERATE else 0.0)
        limit = _allowed_at(allowed, S[0])
        if a_acc != DECELERATE and V[0] + a * dt > limit:
            a = max((limit - V[0]) / dt, -P[P_COMFORT])
        A[0] = a
        for j in range(k1):
            V1[j] = max(V[j] + A[j] * dt, 0.0)
            S1[j] = S[j] + 0.5 * (V[j] + V1[j]) * dt
        nxt[i, 0] = S1[0]
        nxt[i, 1] = V1[0]
        for j in range(m):
            c = 2 + VEH_COLS * j
            nxt[i, c] = S1[j + 1]
            nxt[i, c + 1] = V1[j + 1]
            nxt[i, c + 2] = cur[i, c + 2]
            # the tracker's switching, where the model has it: a vehicle may change its mind mid-horizon (a car
            # ahead that suddenly stops), with its chance sw[j] a step (intention_switch, pedestrian_switch for a
            # pedestrian), to one of the other three
            if sw[j] > 0.0 and _uniform(ui, 2 * m + 1 + j) < sw[j]:
                nxt[i, c + 2] = (I[j + 1] + 1 + np.int64(3.0 * _uniform(ui, 3 * m + 1 + j))) % 4
            nxt[i, c + 3] = cur[i, c + 3]
            b = cur[i, c + 4]
            nxt[i, c + 4] = 0.0 if b < 0.0 and _uniform(ui, 4 * m + 1 + j) < release else b
        # rewards, paper §IV-B-5
        crash = False
        for j in range(1, k1):
            g = _gap_on(0, j, S1, R, offset, shared, L)
            G0[j] = g
            if g < P[P_CRASH_MARGIN] or _gap_on(j, 0, S1, R, offset, shared, L) < 0.0:
                crash = True
        # at a conflict zone: both in it at one moment of the step (moving evenly through it), not only at its end: at
        # 10 m/s a car crosses a 7 m zone in 0.7 s, and two of them could pass each other between two step ends
        for z in range(nz):
            if np.int64(zones[z, 0]) != ego_route:
                continue
            in0, out0 = _zone_interval(S[0], S1[0], zones[z, 2], zones[z, 3])
            if not in0 < out0:
                continue
            q = np.int64(zones[z, 1])
            for j in range(1, k1):
                if R[j] == q:
                    in_j, out_j = _zone_interval(S[j], S1[j], zones[z, 4], zones[z, 5])
                    if max(in0, in_j) < min(out0, out_j):
                        crash = True
        goal = S1[0] >= goal_s and not crash
        active = a_cpod == 1
        r = P[P_K_SPEED] * V1[0] / P[P_V_MAX] + (P[P_R_ACTION] if a_acc != CONSTANT else 0.0)
        # R_comm at every ACTIVE step of the horizon, and only where the sharing is decided (a pinned mode plans
        # with no CPoD term at all); R_intention and R_TTC are the decision's own (CpodModel.decision_reward)
        r += P[P_R_COMM] if (active and pin < 0) else 0.0
        if crash:  # a crash costs more the faster the ego goes, so that braking pays even when it is certain
            r = P[P_R_CRASH] * (1.0 + P[P_CRASH_SPEED] * V1[0] / P[P_V_MAX])
        if goal:
            r += P[P_R_GOAL]
        # binned speeds of what is seen: with a sight table (occlusion "hypotheses"), what the ego sees from
        # where it is now and, after an ACTIVE step, what the IOV sees (its map, with its own pose); else (the
        # paper's) every vehicle, but those only the IOV's map holds, which only an ACTIVE step shows
        key = np.int64(0)
        iov_looks = sight_inv > 0.0 and active and iov >= 0
        if iov_looks:
            for b in range(k1):
                GI[b] = _gap_on(iov + 1, b, S1, R, offset, shared, L) if b != iov + 1 else INF
        for j in range(min(k1, MAX_OBS_SLOTS)):
            b = np.int64(min(V1[j] * (1.0 / P[P_SPEED_BIN]), 62.0))
            if j > 0:
                if sight_inv > 0.0:
                    seen = (_sight_of(0, j, G0, S1, R, k1, sight, sight_inv) and _unoccluded(0, j, S1, R, xy, occl)) or (
                        iov_looks and (j == iov + 1 or (_sight_of(iov + 1, j, GI, S1, R, k1, sight, sight_inv)
                                                        and _unoccluded(iov + 1, j, S1, R, xy, occl))))
                else:
                    seen = not (coop[j - 1] and not active)
                if not seen:
                    b = 63
            key = key * 64 + b
        reward[i], obs[i], terminal[i] = r, key * 2 + (1 if active else 0), crash or goal


@compiled
def _vote_rows(states, todo, vote, m, ego_route, offset, shared, zones, allowed, sight, sight_inv, P, work):
    """For each particle ``i`` with ``todo[i]``: the cautious rollout driver's own ``a_acc`` (before its group's
    majority) into ``vote[i]``."""
    S, V, R, I, B = work[0], work[1], work[2], work[3], work[9]
    k1 = m + 1
    L, dt = P[P_LEN], P[P_DT]
    for i in range(states.shape[0]):
        if not todo[i]:
            continue
        _load(states, i, m, ego_route, S, V, R, I, B)
        v0 = V[0]
        g0, vl0, bl0 = INF, v0, 0.0
        if m > 0:
            lead = 1
            for j in range(1, k1):
                g = _gap_on(0, j, S, R, offset, shared, L)
                if g < g0:
                    g0, lead = g, j
            vl0, bl0 = V[lead], B[lead]
        desired = P[P_MIN_GAP] + v0 * P[P_HEADWAY]
        closing = v0 - vl0
        ttc = g0 / max(closing, 1e-3) if closing > 1e-3 else INF
        brake_dist = v0 * v0 / (2.0 * abs(P[P_DECEL]))
        # a leader that goes on braking stops within vl0² / 2|b|: the ego keeps room to stop behind it, reacting
        # within a step (the safe distance of a car-following controller)
        short = False
        if bl0 < 0.0 and g0 < INF:
            short = g0 + vl0 * vl0 / (2.0 * -bl0) - (v0 * dt + brake_dist) < P[P_MIN_GAP]
        # where the ego must stop to give way at its next conflict zone (it plans to clear it at its own accel)
        # the ego's own give-way counts every vehicle of the particle, seen or not: its vote is the particle's, and
        # the group's majority (what the history tells) decides, so it brakes for what the IOV's map has shown
        ego_stop = _give_way_stop(0, S, V, R, zones, L, P[P_ACCEL], EGO_EXIT_MARGIN_M, P[P_YIELD_MARGIN], offset, shared,
                                  sight, 0.0)
        # and it lets pass a vehicle that will not give way where the ego has the right of way
        ego_stop = min(ego_stop, _violator_stop(0, S, V, R, I, zones, L, P[P_ACCEL], EGO_EXIT_MARGIN_M,
                                                P[P_YIELD_MARGIN]))
        if g0 < desired or ttc < 3.0 or short or ego_stop - S[0] < brake_dist + v0 * dt + 1.0:
            vote[i] = DECELERATE
        elif v0 < _allowed_at(allowed, S[0]) - 0.5 and g0 > 1.5 * desired + 5.0:
            vote[i] = ACCELERATE
        else:
            vote[i] = CONSTANT


@compiled
def _majority(vote, groups, weights, alive, num_groups, tally, best):
    """Each group's weighted-majority vote among the alive particles, written back over ``vote``; ties go to
    DECELERATE, then CONSTANT (the cautious order). ``tally`` (at least ``num_groups × 3``) and ``best`` are
    work arrays."""
    tally[:num_groups] = 0.0
    for i in range(len(vote)):
        if alive[i]:
            tally[groups[i], vote[i]] += weights[i]
    for g in range(num_groups):
        b = DECELERATE
        if tally[g, CONSTANT] > tally[g, b]:
            b = CONSTANT
        if tally[g, ACCELERATE] > tally[g, b]:
            b = ACCELERATE
        best[g] = b
    for i in range(len(vote)):
        if alive[i]:
            vote[i] = best[groups[i]]


@inlined
def _table_size(n):
    """Entries of an open-addressing table for ``n`` keys: a power of two, at least 16 and 2n."""
    size = 16
    while size < 2 * n:
        size *= 2
    return size


@compiled
def _split_groups(groups, obs, alive, slot_group, slot_obs, slot_label):
    """Renumber the alive particles' groups by ``(group, observation)``, densely, in order of first appearance;
    returns the number of groups. (Only the partition matters: a group's majority sums its weights in
    particle order whatever its number.) An open-addressing table keeps it linear in the particles: the
    ``slot_*`` work arrays, of :func:`_table_size` entries."""
    n = len(groups)
    size = len(slot_group)
    slot_group[:] = -1
    mask = np.uint64(size - 1)
    g = 0
    for i in range(n):
        if not alive[i]:
            continue
        h = np.int64(_mix(np.uint64(groups[i]) * np.uint64(0x9E3779B97F4A7C15) ^ np.uint64(obs[i])) & mask)
        while True:
            if slot_group[h] == -1:
                slot_group[h], slot_obs[h], slot_label[h] = groups[i], obs[i], g
                groups[i] = g
                g += 1
                break
            if slot_group[h] == groups[i] and slot_obs[h] == obs[i]:
                groups[i] = slot_label[h]
                break
            h = (h + 1) & (size - 1)
    return g


@compiled
def step_batch(states, actions, pin, u, m, ego_route, v_ref, offset, shared, zones, allowed, speed_factor, coop, sight,
               sight_inv, iov, goal_s, P, xy, occl, sw):
    """Step every particle under its own action (``3 * a_cpod + a_acc``, or ``a_acc`` with ``a_cpod`` pinned to
    ``pin`` >= 0); returns ``(next_states, rewards, obs_keys, terminal)``."""
    n = states.shape[0]
    nxt = np.empty_like(states)
    reward = np.empty(n)
    obs = np.empty(n, dtype=np.int64)
    terminal = np.empty(n, dtype=np.bool_)
    _step_rows(states, nxt, np.ones(n, dtype=np.bool_), actions, pin, u, m, ego_route, v_ref, offset, shared, zones,
               allowed, speed_factor, coop, sight, sight_inv, iov, goal_s, P, xy, occl, sw, reward, obs, terminal,
               _scratch(m + 1))
    return nxt, reward, obs, terminal


@compiled
def default_votes(states, groups, weights, m, ego_route, offset, shared, zones, allowed, sight, sight_inv, P):
    """The rollout driver's action per particle: its group's weighted-majority ``a_acc``, DEACTIVE (a
    history-based policy; with CPoD pinned the action is the ``a_acc``, and unpinned ``3 * 0 + a_acc`` is the
    same number)."""
    n = states.shape[0]
    vote = np.empty(n, dtype=np.int64)
    alive = np.ones(n, dtype=np.bool_)
    _vote_rows(states, alive, vote, m, ego_route, offset, shared, zones, allowed, sight, sight_inv, P, _scratch(m + 1))
    num_groups = 0
    for i in range(n):
        num_groups = max(num_groups, groups[i] + 1)
    _majority(vote, groups, weights, alive, num_groups, np.empty((num_groups, 3)), np.empty(num_groups, dtype=np.int64))
    return vote


@compiled
def _twins(states, u):
    """Each particle's representative: the lowest-numbered particle whose state row and stream numbers are
    the same bit for bit (itself when it has none).

    Twins are common in a rollout batch: the ACTIVE and DEACTIVE children of one ``a_acc`` hold the same
    scenarios in the same states (CPoD changes what is seen, not the world), and the speed governor can make
    two accelerations one. A twin steps exactly as its representative while both take the same action.
    """
    n, d = states.shape
    horizon = u.shape[0]
    rep = np.arange(n)
    if horizon == 0 or n < 2:
        return rep
    bits = states.view(np.uint64)
    ubits = u.view(np.uint64)
    size = _table_size(n)
    slot = np.full(size, -1, dtype=np.int64)  # open addressing: the representative seen first per hash
    h = np.empty(n, dtype=np.uint64)
    for i in range(n):
        x = _mix(ubits[0, i])
        for c in range(d):
            x = _mix(x ^ bits[i, c])
        h[i] = x
        k = np.int64(x & np.uint64(size - 1))
        while slot[k] >= 0:
            j = slot[k]
            if h[j] == x:
                same = True
                for c in range(d):
                    if bits[i, c] != bits[j, c]:
                        same = False
                        break
                for t in range(horizon):
                    if not same:
                        break
                    same = ubits[t, i] == ubits[t, j]
                if same:
                    rep[i] = j
                    break
            k = (k + 1) & (size - 1)
        if rep[i] == i:
            slot[k] = i
    return rep


@compiled
def rollouts(states, groups, weights, u, gamma, pin, m, ego_route, v_ref, offset, shared, zones, allowed,
             speed_factor, coop, sight, sight_inv, iov, goal_s, P, xy, occl, sw):
    """The default policy's rollouts of every particle for ``len(u)`` steps (``u``: ``(T, N)`` stream numbers),
    closed by the brake-and-wait tail value; returns ``(discounted values, first actions)`` per particle.

    After each step a group splits by observation, so a group always shares one history (the reference's
    ``DefaultPolicy::RecursiveValue``); particles that reach a terminal state stop there. A twin (see
    :func:`_twins`) copies its representative's step for as long as their groups' votes agree, which gives
    the same numbers as stepping it.
    """
    n = states.shape[0]
    horizon = u.shape[0]
    cur = states.copy()
    nxt = np.empty_like(states)
    values = np.zeros(n)
    alive = np.ones(n, dtype=np.bool_)
    groups = groups.copy()
    num_groups = 0
    for i in range(n):
        num_groups = max(num_groups, groups[i] + 1)
    rep = _twins(states, u)
    follows = rep != np.arange(n)
    vote = np.empty(n, dtype=np.int64)
    first = np.empty(n, dtype=np.int64)
    obs = np.empty(n, dtype=np.int64)
    reward = np.empty(n)
    ends = np.empty(n, dtype=np.bool_)
    disc = 1.0
    todo = np.empty(n, dtype=np.bool_)
    work = _scratch(m + 1)
    rows = max(n, num_groups)  # the groups given, then at most a group per particle
    tally, best = np.empty((rows, 3)), np.empty(rows, dtype=np.int64)
    size = _table_size(n)
    slot_group, slot_obs, slot_label = (np.empty(size, dtype=np.int64), np.empty(size, dtype=np.int64),
                                        np.empty(size, dtype=np.int64))
    for t in range(max(horizon, 1)):
        for i in range(n):
            todo[i] = alive[i] and not follows[i]
        _vote_rows(cur, todo, vote, m, ego_route, offset, shared, zones, allowed, sight, sight_inv, P, work)
        for i in range(n):  # a twin has its representative's state
            if alive[i] and follows[i]:
                vote[i] = vote[rep[i]]
        _majority(vote, groups, weights, alive, num_groups, tally, best)
        if t == 0:
            first[:] = vote
        if horizon == 0:
            break
        for i in range(n):
            if alive[i] and follows[i] and vote[i] != vote[rep[i]]:
                follows[i] = False  # a different action: from here on it steps on its own
            todo[i] = alive[i] and not follows[i]
        _step_rows(cur, nxt, todo, vote, pin, u[t], m, ego_route, v_ref, offset, shared, zones, allowed, speed_factor,
                   coop, sight, sight_inv, iov, goal_s, P, xy, occl, sw, reward, obs, ends, work)
        any_alive = False
        for i in range(n):
            if not alive[i]:
                continue
            if follows[i]:
                j = rep[i]
                nxt[i] = nxt[j]
                reward[i], obs[i], ends[i] = reward[j], obs[j], ends[j]
            values[i] += disc * reward[i]
            if ends[i]:
                alive[i] = False
            else:
                any_alive = True
        disc *= gamma
        if not any_alive:
            return values, first
        cur, nxt = nxt, cur
        num_groups = _split_groups(groups, obs, alive, slot_group, slot_obs, slot_label)
    # cut off: brake to a stop and wait, DEACTIVE (valid: the driver keeps room to stop)
    for i in range(n):
        if alive[i]:
            steps = np.ceil(cur[i, 1] / (abs(P[P_DECEL]) * P[P_DT]))
            values[i] += disc * (P[P_R_ACTION] * (1.0 - gamma**steps) / (1.0 - gamma))
    return values, first


@inlined
def _bilinear_at(xs, ys, table, x, y):
    """Bilinear interpolation of ``table`` on the regular grid ``xs × ys`` at ``(x, y)``, clamped at the edges."""
    fx = min(max((x - xs[0]) / (xs[1] - xs[0]), 0.0), len(xs) - 1.000001)
    fy = min(max((y - ys[0]) / (ys[1] - ys[0]), 0.0), len(ys) - 1.000001)
    a, b = np.int64(fx), np.int64(fy)
    u, w = fx - a, fy - b
    return ((1 - u) * (1 - w) * table[a, b] + u * (1 - w) * table[a + 1, b]
            + (1 - u) * w * table[a, b + 1] + u * w * table[a + 1, b + 1])


@compiled
def bilinear(xs, ys, table, x, y):
    """:func:`_bilinear_at` at every point of the 1-D arrays ``x`` and ``y``."""
    out = np.empty(len(x))
    for i in range(len(x)):
        out[i] = _bilinear_at(xs, ys, table, x[i], y[i])
    return out


@compiled
def upper_bounds(states, goal_s, cpod_best, P, gamma, s_grid, v_grid, table):
    """The upper bound of every particle: the ego-alone value table at its ``(s, v)``, plus ``cpod_best`` (the
    best a CPoD step can earn: ``max(0, R_comm)`` where CPoD is decided, else 0) at every step to the goal."""
    n = states.shape[0]
    out = np.empty(n)
    for i in range(n):
        s = states[i, 0]
        steps = np.ceil(max(goal_s - s, 0.0) / (P[P_V_MAX] * P[P_DT]))
        out[i] = _bilinear_at(s_grid, v_grid, table, s, states[i, 1]) + cpod_best * (1.0 - gamma**steps) / (1.0 - gamma)
    return out

def warm_up() -> None:
    """Compile (or load from the cache) every kernel now, on a one-particle model with one vehicle and one
    zone, so that the first real decision is not the one that pays for it."""
    states = np.array([[0.0, 5.0, 10.0, 5.0, 2.0, 0.0, -1.0]])
    P = np.ones(len(PARAM_NAMES))
    table = np.zeros((1, 1))
    span = np.array([[[0.0, np.inf]]])
    zones = np.array([[0.0, 0.0, 20.0, 25.0, 20.0, 25.0, 1.0]])
    model = (1, 0, np.full((1, 4), 5.0), table, span, zones, np.full(4, 10.0), np.ones(4), np.zeros(1, dtype=np.bool_),
             np.ones((1, 4, 1, 4), dtype=np.uint8), 0.0, 0, 100.0, P, np.zeros((1, 4, 2)),
             np.array([[5.0, 1.0, 1.0, 0.0, 2.0, 1.0, -1.0]]), np.zeros(1))
    one = np.zeros(1, dtype=np.int64)
    step_batch(states, one, -1, np.full(1, 0.5), *model)
    default_votes(states, one, np.ones(1), 1, 0, table, span, zones, model[6], model[9], model[10], P)
    rollouts(states, one, np.ones(1), np.full((2, 1), 0.5), 0.95, -1, *model)
    upper_bounds(states, 100.0, 0.0, P, 0.95, np.arange(3.0), np.arange(3.0), np.zeros((3, 3)))
    bilinear(np.arange(3.0), np.arange(3.0), np.zeros((3, 3)), np.ones(2), np.ones(2))


if __name__ == "__main__":  # `python -m cpod_common.planning.cpod_kernels`: compile now (the Makefile and the image do)
    warm_up()
