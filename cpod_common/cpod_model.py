"""The CPoD POMDP (paper §IV-B) on the solver's batch protocol.

State of one particle (float columns): the ego's ``(s, v)`` along its route, then for each of the M vehicles
of the extended map ``(s, v, intention, route)``. Only vehicles in the extended map are in the model: that is
how cooperative perception changes the prediction of the IOV (paper Eq. 5).

Actions are ``A_cpod × A_acc`` (paper §IV-B-1): ``action = 3 * cpod + acc`` with ``cpod`` 0 = DEACTIVE,
1 = ACTIVE and ``acc`` 0 = ACCELERATE, 1 = DECELERATE, 2 = CONSTANT.

Obstacle transition (paper Eq. 4–6): each vehicle's speed tracks its intention's target (Table II), keeps an
IDM gap to whatever is ahead of it on its path, and, unless AGGRESSIVE, decelerates with probability
``p_yield`` when a vehicle with priority (any vehicle in the model, the ego included) would reach their
shared conflict zone before it has cleared it. The intention stays constant while planning.

Observations are every vehicle's speed, binned, and the ego's; a vehicle that only the IOV sees is observed
only after an ACTIVE step, which is what ACTIVE buys inside the tree.

Rewards (paper §IV-B-5): R_goal, R_crash, R_action, R_speed = k·v/v_max, R_comm, R_intention, R_TTC; every
weight is in :class:`CpodConfig`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .intention import SPEED_FACTOR, Intention
from .pomdp.model import BatchPOMDP, StepResult

ACC_NAMES = ("ACCELERATE", "DECELERATE", "CONSTANT")
CPOD_NAMES = ("DEACTIVE", "ACTIVE")
ACCELERATE, DECELERATE, CONSTANT = 0, 1, 2
DEACTIVE, ACTIVE = 0, 1
NUM_ACTIONS = 6
EGO_COLS = 2  # s, v
VEH_COLS = 4  # s, v, intention, route index
GRID = 0.5  # spacing of the route tables [m]


def action_of(cpod: int, acc: int) -> int:
    return 3 * cpod + acc


def split_action(action):
    return np.asarray(action) // 3, np.asarray(action) % 3


@dataclass(frozen=True)
class CpodConfig:
    """Planner model constants; a scenario's ``[planner]`` table may override any of them."""

    step_s: float = 0.5  # planning step = decision period [s]
    accel: float = 1.0  # ACCELERATE [m/s²]
    decel: float = -3.0  # DECELERATE [m/s²]
    comfort_decel: float = 1.5  # the speed governor's braking toward the limit [m/s²]
    ego_length: float = 4.5  # [m]
    crash_margin: float = 1.5  # a gap under this to the vehicle ahead counts as a collision [m]
    # rewards, paper §IV-B-5
    r_goal: float = 10.0  # reaching the goal
    r_crash: float = -500.0  # a collision (terminal), at standstill
    crash_speed_weight: float = 1.0  # the crash cost grows by this share of r_crash at v_max [-]
    r_action: float = -0.1  # any a_acc other than CONSTANT
    k_speed: float = 1.0  # R_speed = k v / v_max
    v_max: float = 10.0  # the ego's maximum speed [m/s]
    r_comm: float = -0.5  # each ACTIVE step
    r_intention: float = 1.0  # ACTIVE while the IOV's intention is not NORMAL
    r_ttc: float = 1.0  # ACTIVE while the ego–IOV TTC is under the threshold
    ttc_threshold_s: float = 4.0
    # obstacle transition, paper Eq. (4)-(6)
    p_yield: float = 0.9  # chance a non-aggressive vehicle decelerates for a priority vehicle
    speed_gain: float = 0.8  # [1/s]
    max_accel: float = 1.5  # [m/s²]
    brake: float = 4.0  # a yielding or following obstacle's firmest braking [m/s²]
    min_gap: float = 2.5  # standstill gap [m]
    time_headway: float = 1.5  # [s]
    yield_margin_s: float = 2.0
    accel_noise: float = 0.3  # uniform noise on obstacle acceleration, ± [m/s²]
    # observation bins
    speed_bin: float = 1.0  # [m/s]

    @classmethod
    def from_table(cls, table: dict) -> "CpodConfig":
        """Build from a scenario's ``[planner.model]`` table; an unknown key is an error naming it."""
        unknown = set(table) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"planner.model: unknown key {sorted(unknown)[0]!r}")
        kw = {}
        for k, v in table.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"planner.model.{k}: expected a number, got {v!r}")
            kw[k] = float(v)
        return cls(**kw)


@dataclass
class RouteTables:
    """Per-route lookup tables shared by every model the ego builds (routes do not change in a run).

    ``v_ref[r]`` is the road context's reference speed on a grid of ``GRID`` m; ``offset[p, q]`` maps an arc
    length on route q to route p where they share lanes (from ``shared_q[p, q]`` on q); NaN and inf where they never
    do; ``zones`` lists conflict zones between routes before they join.
    """

    route_ids: tuple[str, ...]
    v_ref: np.ndarray  # (R, G) [m/s]
    offset: np.ndarray  # (R, R) s_p = s_q + offset[p, q] on the shared part
    shared_q: np.ndarray  # (R, R) arc length on q where the shared part begins
    zones: dict = field(default_factory=dict)  # (p, q) -> (enter_p, exit_p, enter_q, exit_q, p_must_yield)

    @classmethod
    def build(cls, network, v_ref_route) -> "RouteTables":
        """``v_ref_route(route_id, s_array) -> speeds``: the road context's reference speed."""
        ids = tuple(sorted(network.routes))
        length = max(r.length for r in network.routes.values()) + 200.0
        grid = np.arange(0.0, length, GRID)
        v_ref = np.stack([np.asarray(v_ref_route(rid, grid), dtype=float) for rid in ids])
        n = len(ids)
        offset = np.full((n, n), np.nan)
        shared_q = np.full((n, n), np.inf)
        for p, rp in enumerate(ids):
            route_p = network.routes[rp]
            for q, rq in enumerate(ids):
                route_q = network.routes[rq]
                for li, lane in enumerate(route_p.lanes):
                    if lane in route_q.lanes:
                        lq = route_q.lanes.index(lane)
                        offset[p, q] = route_p.lane_start[li] - route_q.lane_start[lq]
                        shared_q[p, q] = route_q.lane_start[lq]
                        break
        zones = {}
        for z in network.conflicts:
            p, q = ids.index(z.route_a), ids.index(z.route_b)
            zones[(p, q)] = (z.enter_a, z.exit_a, z.enter_b, z.exit_b, z.must_yield(z.route_a))
            zones[(q, p)] = (z.enter_b, z.exit_b, z.enter_a, z.exit_a, z.must_yield(z.route_b))
        return cls(ids, v_ref, offset, shared_q, zones)

    def lookup(self, route_idx: np.ndarray, s: np.ndarray) -> np.ndarray:
        i = np.minimum((s * (1.0 / GRID)).astype(np.int64), self.v_ref.shape[1] - 1)  # s >= 0
        return self.v_ref[route_idx, i]


@dataclass(frozen=True)
class ModelVehicle:
    """One vehicle of the extended map as the planner sees it."""

    id: str
    routes: tuple[int, ...]  # candidate route indices into RouteTables.route_ids
    route_probs: tuple[float, ...]
    s: tuple[float, ...]  # arc length on each candidate route [m]
    v: float  # observed speed [m/s]
    belief: tuple[float, float, float, float]  # over Intention
    cooperative_only: bool  # seen only through the IOV's map


@dataclass(frozen=True)
class EgoValueTable:
    """The value of the ego driving alone (no other vehicle, CPoD reward excluded) on an ``(s, v)`` grid.

    Backward induction over the planning horizon with the same actions, governor and rewards as the model;
    since other vehicles can only cost the ego (R_crash < 0, and they never raise its speed), this is the
    optimistic part of the upper bound, far tighter than "full speed forever" on a road with low limits.
    """

    s_grid: np.ndarray  # [m]
    v_grid: np.ndarray  # [m/s]
    value: np.ndarray  # (S, V)

    @classmethod
    def build(cls, allowed: np.ndarray, goal_s: float, cfg: "CpodConfig", discount: float, depth: int,
              dv: float = 0.25) -> "EgoValueTable":
        s_grid = np.arange(0.0, min(goal_s + 1.0, len(allowed) * GRID), GRID)
        v_grid = np.arange(0.0, cfg.v_max + dv, dv)
        S, Vv = np.meshgrid(s_grid, v_grid, indexing="ij")
        allow = allowed[np.minimum((S / GRID).astype(np.int64), len(allowed) - 1)]
        value = np.zeros_like(S)
        for _ in range(depth):
            best = np.full_like(S, -np.inf)
            for acc in (ACCELERATE, DECELERATE, CONSTANT):
                a = ego_command(np.full(S.shape, acc), Vv, allow, cfg)
                v1 = np.maximum(Vv + a * cfg.step_s, 0.0)
                s1 = S + 0.5 * (Vv + v1) * cfg.step_s
                r = cfg.k_speed * v1 / cfg.v_max + (cfg.r_action if acc != CONSTANT else 0.0)
                done = s1 >= goal_s
                future = _bilinear(s_grid, v_grid, value, s1, v1)
                best = np.maximum(best, np.where(done, r + cfg.r_goal, r + discount * future))
            value = best
        return cls(s_grid, v_grid, value)

    def __call__(self, s, v):
        return _bilinear(self.s_grid, self.v_grid, self.value, s, v)


def _bilinear(xs, ys, table, x, y):
    """Bilinear interpolation of ``table`` on the regular grid ``xs × ys`` (clamped at the edges)."""
    fx = np.clip((x - xs[0]) / (xs[1] - xs[0]), 0.0, len(xs) - 1.000001)
    fy = np.clip((y - ys[0]) / (ys[1] - ys[0]), 0.0, len(ys) - 1.000001)
    i, j = fx.astype(np.int64), fy.astype(np.int64)
    u, w = fx - i, fy - j
    return ((1 - u) * (1 - w) * table[i, j] + u * (1 - w) * table[i + 1, j]
            + (1 - u) * w * table[i, j + 1] + u * w * table[i + 1, j + 1])


@dataclass(frozen=True)
class PlanningContext:
    """What one decision plans over: the ego, the extended map's vehicles, and the IOV's slot."""

    ego_route: int
    ego_s: float
    ego_v: float
    goal_s: float
    ego_v_allowed: np.ndarray  # (G,) the ego's speed governor along its route [m/s]
    vehicles: tuple[ModelVehicle, ...]
    iov: int | None  # index into vehicles
    ego_value: EgoValueTable | None = None  # tightens the upper bound; None falls back to full speed


def _uniforms(u: np.ndarray, n: int) -> np.ndarray:
    """``(N, n)`` further uniforms per particle, derived deterministically from its one stream number.

    Each column is a splitmix64 hash of the number's 53 bits and the column index, so the draws for the
    different vehicles of one scenario are independent and the same scenario always gets the same ones.
    """
    x = (u * 2.0**53).astype(np.uint64)[:, None] + np.arange(1, n + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    with np.errstate(over="ignore"):
        x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        x = x ^ (x >> np.uint64(31))
    return (x >> np.uint64(11)).astype(np.float64) / 2.0**53


class CpodModel(BatchPOMDP):
    """The CPoD POMDP of one decision, over the vehicles of the current extended map."""

    def __init__(self, ctx: PlanningContext, tables: RouteTables, config: CpodConfig | None = None,
                 discount: float = 0.95, pinned_cpod: int | None = None):
        """``pinned_cpod`` fixes ``a_cpod`` (the cpwo, cpw and rule modes): the solver then sees the three
        ``a_acc`` actions only."""
        self.ctx, self.tables, self.cfg = ctx, tables, config or CpodConfig()
        self.pinned = pinned_cpod
        self.num_actions = NUM_ACTIONS if pinned_cpod is None else 3
        self.discount = discount
        self.m = len(ctx.vehicles)
        self.state_dim = EGO_COLS + VEH_COLS * self.m
        self.state_dtype = np.float64
        self.coop = np.array([v.cooperative_only for v in ctx.vehicles], dtype=bool)
        self.lengths = np.full(self.m + 1, self.cfg.ego_length)  # slot 0 is the ego
        self._half_lengths = 0.5 * (self.lengths[None, :, None] + self.lengths[None, None, :])
        self._not_self = ~np.eye(self.m + 1, dtype=bool)[None]
        self._pairs = None
        self._memo = None  # (states, random numbers, obstacle step) of the last call
        self._next_memo = None  # (next states, their joint arrays and ego gaps) of the last step
        present = {ctx.ego_route} | {r for v in ctx.vehicles for r in v.routes}
        # only zones between routes that some modelled vehicle can be on matter to this decision
        self._zones = [(p, q, z) for (p, q), z in tables.zones.items() if p in present and q in present]
        self._obs_weights = 64 ** np.arange(min(self.m + 1, 10) - 1, -1, -1, dtype=np.int64)
        if all(len(v.routes) == 1 for v in ctx.vehicles):
            r0 = np.array([ctx.ego_route] + [v.routes[0] for v in ctx.vehicles])
            off = tables.offset[r0[:, None], r0[None, :]][None]
            shared = tables.shared_q[r0[:, None], r0[None, :]][None]
            self._pairs = (off, shared)

    # ----------------------------------------------------------------- layout
    def columns(self, states):
        m = self.m
        veh = states[:, EGO_COLS:].reshape(len(states), m, VEH_COLS)
        return states[:, 0], states[:, 1], veh[..., 0], veh[..., 1], veh[..., 2].astype(np.int64), veh[..., 3].astype(np.int64)

    def initial_particles(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """K particles: intentions from the beliefs, routes from the road context (paper §IV-C)."""
        states = np.empty((k, self.state_dim))
        states[:, 0] = self.ctx.ego_s
        states[:, 1] = self.ctx.ego_v
        for i, veh in enumerate(self.ctx.vehicles):
            col = EGO_COLS + VEH_COLS * i
            choice = rng.choice(len(veh.routes), size=k, p=np.array(veh.route_probs) / sum(veh.route_probs))
            states[:, col] = np.array(veh.s)[choice]
            states[:, col + 1] = veh.v
            b = np.maximum(np.array(veh.belief, dtype=float), 0.0)
            states[:, col + 2] = rng.choice(4, size=k, p=b / b.sum())
            states[:, col + 3] = np.array(veh.routes)[choice]
        return states

    # ----------------------------------------------------------------- geometry of the joint state
    def _joint(self, states):
        """All vehicles (ego at slot 0): arc lengths, speeds, route indices as (N, M+1) arrays."""
        s_e, v_e, s, v, _, r = self.columns(states)
        n = len(states)
        S = np.concatenate([s_e[:, None], s], axis=1)
        V = np.concatenate([v_e[:, None], v], axis=1)
        R = np.concatenate([np.full((n, 1), self.ctx.ego_route), r], axis=1)
        return S, V, R

    def _pair_tables(self, R):
        """Offsets and shared-part starts between every pair (i, j), ``(N|1, M+1, M+1)``.

        When every vehicle has a single candidate route the tables are the same for all particles and are
        built once; otherwise they are gathered per particle.
        """
        if self._pairs is not None:
            return self._pairs
        tab = self.tables
        return tab.offset[R[:, :, None], R[:, None, :]], tab.shared_q[R[:, :, None], R[:, None, :]]

    def _ahead_gaps(self, S, R):
        """Bumper gap from every vehicle i to every vehicle j ahead of it on a shared path, inf elsewhere."""
        off, shared = self._pair_tables(R)
        s_j_on_i = S[:, None, :] + off  # s on i's route = s_j + off
        valid = (S[:, None, :] >= shared) & (s_j_on_i > S[:, :, None]) & self._not_self
        return np.where(valid, s_j_on_i - S[:, :, None] - self._half_lengths, np.inf)

    def _ego_gaps(self, S, R):
        """``(ahead, behind)``, each ``(N, M)``: the gap from the ego to each vehicle ahead of it on its path,
        and from each vehicle to the ego where the ego is ahead on that vehicle's path (inf elsewhere)."""
        off, shared = self._pair_tables(R)
        se, sj = S[:, :1], S[:, 1:]
        half = self._half_lengths[0, 0, 1:]
        j_on_ego = sj + off[:, 0, 1:]
        ahead = np.where((sj >= shared[:, 0, 1:]) & (j_on_ego > se), j_on_ego - se - half, np.inf)
        ego_on_j = se + off[:, 1:, 0]
        behind = np.where((se >= shared[:, 1:, 0]) & (ego_on_j > sj), ego_on_j - sj - half, np.inf)
        return ahead, behind

    def _leader(self, S, V, R):
        gaps = self._ahead_gaps(S, R)
        j = np.argmin(gaps, axis=2)
        rows = np.arange(len(S))[:, None]
        gap = gaps[rows, np.arange(S.shape[1])[None, :], j]
        v_lead = V[rows, j]
        return gap, v_lead

    def _must_yield(self, S, V, R):
        """(N, M+1) bool: vehicle i faces a priority vehicle that reaches their zone before i clears it."""
        c = self.cfg
        n, k = S.shape
        out = np.zeros((n, k), dtype=bool)
        stop = np.full((n, k), np.inf)
        for p, q, (enter_p, exit_p, enter_q, exit_q, p_yields) in self._zones:
            if not p_yields:
                continue
            on_p = R == p
            on_q = R == q
            if not on_p.any() or not on_q.any():
                continue
            # i on p before its stop point; j on q approaching or inside its zone
            stop_i = enter_p - 1.0 - 0.5 * self.lengths[None, :]
            before = on_p & (S < stop_i + 0.5)
            t_clear = _time_to_cover(exit_p - S + 0.5 * self.lengths[None, :], V, c.max_accel)
            eta_j = np.maximum(enter_q - S, 0.0) / np.maximum(V, 0.5)
            approaching = on_q & (S < exit_q + 0.5 * self.lengths[None, :]) & (enter_q - S < 80.0)
            # any j approaching in time, per particle, against every i
            conflict = approaching[:, None, :] & (eta_j[:, None, :] < (t_clear[:, :, None] + c.yield_margin_s))
            hit = before & conflict.any(axis=2)
            out |= hit
            stop = np.where(hit, np.minimum(stop, stop_i), stop)
        return out, stop

    def _idm_brake(self, v, gap, v_lead):
        c = self.cfg
        desired = c.min_gap + np.maximum(0.0, v * c.time_headway + v * (v - v_lead) / (2.0 * np.sqrt(c.max_accel * c.brake)))
        return c.max_accel * (1.0 - (desired / np.maximum(gap, 0.1)) ** 2)

    # ----------------------------------------------------------------- dynamics
    def step(self, states, action, random_numbers):
        return self.step_mixed(states, np.full(len(states), action, dtype=np.int64), random_numbers)

    def full_action(self, action: int) -> tuple[int, int]:
        """``(a_cpod, a_acc)`` of one of the solver's actions."""
        cpod, acc = split_action(action if self.pinned is None else 3 * self.pinned + action)
        return int(cpod), int(acc)

    def step_mixed(self, states, actions, random_numbers):
        c, dt = self.cfg, self.cfg.step_s
        n = len(states)
        actions = np.asarray(actions)
        cpod, acc = split_action(actions if self.pinned is None else 3 * self.pinned + actions)
        S, V, R, I, a_o = self._obstacle_step(states, random_numbers)
        a_e = ego_command(acc, V[:, 0], self._ego_allowed(S[:, 0]), c)
        A = np.concatenate([a_e[:, None], a_o], axis=1)
        V1 = np.maximum(V + A * dt, 0.0)
        S1 = S + 0.5 * (V + V1) * dt
        nxt = np.empty_like(states)
        nxt[:, 0], nxt[:, 1] = S1[:, 0], V1[:, 0]
        if self.m:
            veh = nxt[:, EGO_COLS:].reshape(n, self.m, VEH_COLS)
            veh[..., 0], veh[..., 1] = S1[:, 1:], V1[:, 1:]
            old = states[:, EGO_COLS:].reshape(n, self.m, VEH_COLS)
            veh[..., 2], veh[..., 3] = old[..., 2], old[..., 3]

        # rewards, paper §IV-B-5
        ahead, behind = self._ego_gaps(S1, R) if self.m else (np.full((n, 0), np.inf),) * 2
        crash = self._ego_crash(S1, R, ahead, behind)
        goal = (S1[:, 0] >= self.ctx.goal_s) & ~crash
        reward = c.k_speed * V1[:, 0] / c.v_max + np.where(acc != CONSTANT, c.r_action, 0.0)
        active = cpod == ACTIVE
        reward += np.where(active, c.r_comm, 0.0)
        if self.ctx.iov is not None:
            k = self.ctx.iov
            iov_not_normal = I[:, k] != Intention.NORMAL
            gaps = ahead[:, k]
            closing = V1[:, 0] - V1[:, k + 1]
            ttc = np.where(closing > 1e-3, gaps / np.maximum(closing, 1e-3), np.inf)
            reward += np.where(active & iov_not_normal, c.r_intention, 0.0)
            reward += np.where(active & (ttc < c.ttc_threshold_s), c.r_ttc, 0.0)
        # a crash costs more the faster the ego goes, so that braking still pays when one cannot be avoided
        crash_cost = c.r_crash * (1.0 + c.crash_speed_weight * V1[:, 0] / c.v_max)
        reward = np.where(crash, crash_cost, reward) + np.where(goal, c.r_goal, 0.0)
        terminal = crash | goal
        self._next_memo = (nxt, S1, V1, R, ahead)  # a rollout asks the default policy about nxt next
        return StepResult(nxt, reward, self._observe(V1, active), terminal)

    def _obstacle_step(self, states, random_numbers):
        """The joint state and every obstacle's acceleration, paper Eq. (4)-(6).

        They depend on the state and the scenario's random numbers, not on the ego's action of this step, so
        the solver's expansion, which steps the same particles under every action, computes them once: the
        last result is kept with the very arrays it was computed from.
        """
        memo = self._memo
        if memo is not None and memo[0] is states and memo[1] is random_numbers:
            return memo[2]
        c = self.cfg
        nxt_memo = self._next_memo
        # in a rollout these states are the last step's result, whose joint arrays that step already made
        S, V, R = nxt_memo[1:4] if nxt_memo is not None and nxt_memo[0] is states else self._joint(states)
        I = self.columns(states)[4]
        a_o = np.zeros((len(states), self.m))
        if self.m:
            u = _uniforms(np.asarray(random_numbers, dtype=float), 2 * self.m)
            u_yield, u_noise = u[:, : self.m], u[:, self.m:]
            v_ref = self.tables.lookup(R[:, 1:], S[:, 1:])
            target = SPEED_FACTOR[I] * v_ref
            a_o = np.minimum(np.maximum(c.speed_gain * (target - V[:, 1:]), -c.brake), c.max_accel)
            gap, v_lead = self._leader(S, V, R)
            a_o = np.minimum(a_o, self._idm_brake(V[:, 1:], gap[:, 1:], v_lead[:, 1:]))
            yields, stop = self._must_yield(S, V, R)
            chance = (u_yield < c.p_yield) & (I != Intention.AGGRESSIVE) & yields[:, 1:]
            a_stop = self._idm_brake(V[:, 1:], stop[:, 1:] - S[:, 1:], 0.0)
            a_o = np.where(chance, np.minimum(a_o, a_stop), a_o)
            a_o += (2.0 * u_noise - 1.0) * c.accel_noise
            a_o = np.minimum(np.maximum(a_o, -c.brake - 2.0), c.max_accel)
        result = (S, V, R, I, a_o)
        self._memo = (states, random_numbers, result)
        return result

    def _ego_allowed(self, s_e):
        grid = self.ctx.ego_v_allowed
        return grid[np.minimum((s_e * (1.0 / GRID)).astype(np.int64), len(grid) - 1)]  # s >= 0

    def _ego_crash(self, S, R, ahead, behind):
        """The ego comes within ``crash_margin`` of a vehicle ahead on its path, is hit from behind, or shares
        a conflict zone with another vehicle. The margin covers what the ego's noisy estimates cannot."""
        crash = (ahead < self.cfg.crash_margin).any(axis=1) | (behind < 0.0).any(axis=1)
        ego_route = self.ctx.ego_route
        for p, q, (enter_p, exit_p, enter_q, exit_q, _) in self._zones:
            if p != ego_route:
                continue
            ego_in = (S[:, 0] > enter_p) & (S[:, 0] < exit_p)
            other_in = (R[:, 1:] == q) & (S[:, 1:] > enter_q) & (S[:, 1:] < exit_q)
            crash |= ego_in & other_in.any(axis=1)
        return crash

    def _observe(self, V, active):
        """Binned speeds; cooperative-only vehicles are seen only after an ACTIVE step."""
        bins = np.minimum(V * (1.0 / self.cfg.speed_bin), 62.0).astype(np.int64)  # V >= 0
        if self.m:
            hidden = self.coop[None, :] & ~active[:, None]
            bins[:, 1:] = np.where(hidden, 63, bins[:, 1:])
        key = bins[:, : len(self._obs_weights)] @ self._obs_weights  # 6 bits a vehicle: at most 10 fit an int64
        return key * 2 + active

    def observation_likelihood(self, next_states, action, obs_key):
        raise NotImplementedError("the ego's beliefs come from the BeliefTracker (paper Eq. 7), "
                                  "not from a particle filter over this model")

    # ----------------------------------------------------------------- bounds
    def upper_bound(self, states):
        """The ego alone (its value table), plus CPoD's best net reward at every step to the goal.

        The CPoD part can pay R_intention only where the particle's IOV is not NORMAL.
        """
        c, g = self.cfg, self.discount
        s_e, v_e = states[:, 0], states[:, 1]
        steps = np.ceil(np.maximum(self.ctx.goal_s - s_e, 0.0) / (c.v_max * c.step_s))
        cpod_best = np.full(len(states), max(0.0, c.r_comm + c.r_ttc))
        if self.ctx.iov is not None:
            not_normal = states[:, EGO_COLS + VEH_COLS * self.ctx.iov + 2] != Intention.NORMAL
            cpod_best = np.where(not_normal, max(0.0, c.r_comm + c.r_ttc + c.r_intention), cpod_best)
        cpod_part = cpod_best * (1.0 - g**steps) / (1.0 - g)
        if self.ctx.ego_value is not None:
            return self.ctx.ego_value(s_e, v_e) + cpod_part
        alone = c.k_speed * (1.0 - g**steps) / (1.0 - g) + c.r_goal * g ** np.maximum(steps - 1, 0)
        return alone + cpod_part

    def tail_value(self, states):
        """Where a rollout is cut off: brake to a stop and wait, DEACTIVE. Valid when the rollout policy has
        kept room to stop, which it does by braking for anything within its stopping distance."""
        c, g = self.cfg, self.discount
        steps = np.ceil(states[:, 1] / (abs(c.decel) * c.step_s))
        return c.r_action * (1.0 - g**steps) / (1.0 - g)

    def default_action(self, states, groups, weights):
        """A cautious driver: brake for what is ahead or for a priority vehicle, else follow the limit.

        Each particle votes; every group then takes its weighted majority, so the action depends only on the
        history (a valid lower bound). CPoD stays DEACTIVE: it never pays for bytes.
        """
        c = self.cfg
        memo = self._next_memo
        if memo is not None and memo[0] is states:
            S, V, R, ahead = memo[1:]
        else:
            S, V, R = self._joint(states)
            ahead = self._ego_gaps(S, R)[0] if self.m else None
        v0 = V[:, 0]
        if self.m:
            j = np.argmin(ahead, axis=1)
            g0 = ahead[np.arange(len(S)), j]
            vl0 = V[np.arange(len(S)), j + 1]
        else:
            g0, vl0 = np.full(len(S), np.inf), v0
        desired = c.min_gap + v0 * c.time_headway
        closing = v0 - vl0
        ttc = np.where(closing > 1e-3, g0 / np.maximum(closing, 1e-3), np.inf)
        brake_dist = v0**2 / (2.0 * abs(c.decel))
        ego_stop = self._ego_stop_point(S, V, R)
        must_stop = ego_stop - S[:, 0] < brake_dist + v0 * c.step_s + 1.0
        decel = (g0 < desired) | (ttc < 3.0) | must_stop
        v_allow = self._ego_allowed(S[:, 0])
        accel = ~decel & (v0 < v_allow - 0.5) & (g0 > 1.5 * desired + 5.0)
        vote = np.where(decel, DECELERATE, np.where(accel, ACCELERATE, CONSTANT))
        if len(np.unique(groups)) < len(groups):
            vote = _group_majority(vote, groups, weights, 3)
        return vote  # with cpod unpinned, action == acc means DEACTIVE; pinned, the pin applies

    def _ego_stop_point(self, S, V, R):
        """Where the ego must stop to give way at its next conflict zone (inf when the way is clear)."""
        out = np.full(len(S), np.inf)
        ego_route = self.ctx.ego_route
        for p, q, (enter_p, exit_p, enter_q, exit_q, p_yields) in self._zones:
            if p != ego_route or not p_yields:
                continue
            stop = enter_p - 1.0 - 0.5 * self.cfg.ego_length
            t_clear = _time_to_cover(exit_p - S[:, 0] + 0.5 * self.cfg.ego_length, V[:, 0], self.cfg.accel)
            on_q = (R[:, 1:] == q) & (S[:, 1:] < exit_q + 2.5) & (enter_q - S[:, 1:] < 80.0)
            eta = np.maximum(enter_q - S[:, 1:], 0.0) / np.maximum(V[:, 1:], 0.5)
            danger = (on_q & (eta < t_clear[:, None] + self.cfg.yield_margin_s)).any(axis=1) & (S[:, 0] < stop + 0.5)
            out = np.where(danger, np.minimum(out, stop), out)
        return out

    # ----------------------------------------------------------------- unused by the ego (beliefs come from the tracker)
    def initial_belief(self, rng):
        k = 500
        return self.initial_particles(k, rng), np.full(k, 1.0 / k)

    def sample_initial_state(self, rng):
        return self.initial_particles(1, rng)[0]


def ego_command(acc, v, v_allowed, cfg: CpodConfig, dt: float | None = None):
    """The ego's acceleration [m/s²] for ``a_acc`` through its speed governor (the model and the agent share it).

    DECELERATE always brakes at ``cfg.decel``; ACCELERATE and CONSTANT never take the speed over the allowed
    speed, braking at up to ``comfort_decel`` toward it, so the three actions keep the paper's meaning
    while the ego obeys the road's limits.
    """
    dt = cfg.step_s if dt is None else dt
    a = np.where(acc == ACCELERATE, cfg.accel, np.where(acc == DECELERATE, cfg.decel, 0.0))
    over = v + a * dt > v_allowed
    return np.where(over & (acc != DECELERATE), np.maximum((v_allowed - v) / dt, -cfg.comfort_decel), a)


def _time_to_cover(distance, v, accel):
    """Time [s] to cover ``distance`` [m] from speed ``v`` accelerating at ``accel`` (no speed cap)."""
    d = np.maximum(distance, 0.0)
    return (np.sqrt(v**2 + 2.0 * accel * d) - v) / accel


def _group_majority(vote: np.ndarray, groups: np.ndarray, weights: np.ndarray, n: int) -> np.ndarray:
    """Each group's weighted-majority choice among ``n`` options, broadcast back to its particles."""
    g = np.unique(groups, return_inverse=True)[1]
    tally = np.zeros((g.max() + 1, n))
    np.add.at(tally, (g, vote), weights)
    # ties go to the most cautious option: DECELERATE (1) before CONSTANT (2) before ACCELERATE (0)
    order = np.array([DECELERATE, CONSTANT, ACCELERATE])
    best = order[np.argmax(tally[:, order], axis=1)]
    return best[g]
