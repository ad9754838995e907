"""The CPoD POMDP (paper §IV-B) on the solver's batch protocol.

State of one particle (float columns): the ego's ``(s, v)`` along its route, then for each of the M vehicles
of the extended map ``(s, v, intention, route, braking)``. Only vehicles in the extended map are in the model: that
is how cooperative perception changes the prediction of the IOV (paper Eq. 5). ``braking`` [m/s², ≤ 0] is the
deceleration the vehicle was observed to brake at (:mod:`cpod_common.planning.motion_estimate`; 0 when it was not
braking beyond doubt).

Actions are ``A_cpod × A_acc`` (paper §IV-B-1): ``action = 3 * cpod + acc`` with ``cpod`` 0 = DEACTIVE,
1 = ACTIVE and ``acc`` 0 = ACCELERATE, 1 = DECELERATE, 2 = CONSTANT.

Obstacle transition (paper Eq. 4–6): each vehicle's speed tracks its intention's target (Table II), keeps an
IDM gap to whatever is ahead of it on its path, and, unless AGGRESSIVE, decelerates with probability
``p_yield`` when a vehicle with priority (any vehicle in the model, the ego included) would reach their
shared conflict zone before it has cleared it. A vehicle seen braking goes on braking at least that hard, for
``brake_hold_s`` on average (a chance ``1 − exp(−Δt/brake_hold_s)`` a step that its reason is gone): a driver
brakes for a reason, which the model may not hold (a car ahead of the IOV that the ego cannot see). The
intention stays constant while planning (the paper), unless ``intention_switch`` says otherwise.

Observations are every vehicle's speed, binned, and the ego's; a vehicle that only the IOV sees is observed
only after an ACTIVE step, which is what ACTIVE buys inside the tree.

Rewards (paper §IV-B-5): R_goal, R_crash, R_action, R_speed = k·v/v_max at every step; R_comm at every ACTIVE
step; R_intention and R_TTC once, for the decision being taken now (:meth:`CpodModel.decision_reward`). Every
weight is in :class:`CpodConfig`; ``docs/rewards.md`` maps each term to the paper's sentence and says why R_intention
and R_TTC are scored on the current belief, not on the states of the horizon. A model with ``a_cpod`` pinned (the
cpwo, cpw and rule modes) makes no sharing decision and plans with no CPoD term at all, R_comm included: the
modes then differ only in what they know.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..world.intention import SPEED_FACTOR, Intention
from . import cpod_kernels as kernels
from .pomdp.model import BatchPOMDP, StepResult

ACC_NAMES = ("ACCELERATE", "DECELERATE", "CONSTANT")
CPOD_NAMES = ("DEACTIVE", "ACTIVE")
ACCELERATE, DECELERATE, CONSTANT = 0, 1, 2
DEACTIVE, ACTIVE = 0, 1
NUM_ACTIONS = 6
EGO_COLS = 2  # s, v
VEH_COLS = 5  # s, v, intention, route index, braking [m/s²] (kernels.VEH_COLS)
GRID = 0.5  # spacing of the route tables [m]
ABSENT_S = 1.0e6  # where a particle parks a hypothesised vehicle that is not there: beyond every route [m]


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
    v_max: float = 10.0  # the ego's maximum speed; at least its route's highest limit (EgoAgent) [m/s]
    r_comm: float = -0.5  # each ACTIVE step of the horizon
    r_intention: float = 1.0  # ACTIVE now, × the current belief that the IOV's intention is not NORMAL
    r_ttc: float = 1.0  # ACTIVE now, while the ego–IOV TTC is under the threshold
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
    # a vehicle's chance a step to change its intention (to one of the other three); 0 is the paper's constant
    # intention while planning, which occlusion "paper" keeps; "hypotheses" plans with a scenario's own value, else
    # with the tracker's switch_prob (EgoAgent) [-]
    intention_switch: float = 0.0
    # the same for a pedestrian ("hypotheses" only; negative: intention_switch): a road user under 1 m long, or one
    # of a pedestrian [[traffic]] lane [-]
    pedestrian_switch: float = -1.0
    # a vehicle seen braking goes on braking in the prediction; brake_hold_s = 0: it does not (the paper's obstacle
    # state, speed only). What counts as braking is motion_estimate.observed_braking; each particle draws how hard
    # from a normal of brake_spread around the estimate; the four were chosen by the prediction error of observed
    # vehicles' speeds, no mode compared (docs/prediction.md)
    brake_hold_s: float = float("inf")  # a vehicle seen braking goes on this long on average (inf: till it stands) [s]
    brake_floor: float = 0.0  # braking: an estimated deceleration beyond this plus brake_z standard errors [m/s²]
    brake_z: float = 2.5  # the standard errors of the estimated deceleration beyond brake_floor that make it braking
    brake_spread: float = 0.65  # the std of a particle's braking around the estimate [m/s²]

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
    length on route q to route p where they share lanes (from ``shared_q[p, q]`` to ``shared_end_q[p, q]`` on q);
    NaN and inf where they never do; ``zones`` lists conflict zones between routes before they join. Where two
    routes share lanes and then split (a diverge), the stretch where their lanes part is no conflict zone of the
    model: a vehicle there is still ahead on the other's path until the zone's end (``shared_end_q``), and past it
    on a path of its own.
    """

    route_ids: tuple[str, ...]
    v_ref: np.ndarray  # (R, G) [m/s]
    offset: np.ndarray  # (R, R) s_p = s_q + offset[p, q] on the shared part
    shared_q: np.ndarray  # (R, R) arc length on q where the shared part begins
    zones: dict = field(default_factory=dict)  # (p, q) -> (enter_p, exit_p, enter_q, exit_q, p_must_yield)
    shared_end_q: np.ndarray | None = None  # (R, R) arc length on q where the shared part ends (inf: never)
    xy: np.ndarray | None = None  # (R, G, 2) the world position of each grid point of each route [m]

    def __post_init__(self):
        if self.shared_end_q is None:
            self.shared_end_q = np.where(np.isfinite(self.shared_q), np.inf, -np.inf)

    @property
    def shared_span(self) -> np.ndarray:
        """(R, R, 2): ``shared_q`` and ``shared_end_q`` side by side, as the kernels read them."""
        return np.stack([self.shared_q, self.shared_end_q], axis=-1)

    @classmethod
    def build(cls, network, v_ref_route) -> "RouteTables":
        """``v_ref_route(route_id, s_array) -> speeds``: the road context's reference speed."""
        ids = tuple(sorted(network.routes))
        length = max(r.length for r in network.routes.values()) + 200.0
        grid = np.arange(0.0, length, GRID)
        v_ref = np.stack([np.asarray(v_ref_route(rid, grid), dtype=float) for rid in ids])
        xy = np.stack([np.stack(network.routes[rid].point_at(grid)[:2], axis=-1) for rid in ids])
        n = len(ids)
        offset = np.full((n, n), np.nan)
        shared_q = np.full((n, n), np.inf)
        shared_end_q = np.full((n, n), -np.inf)
        for p, rp in enumerate(ids):
            route_p = network.routes[rp]
            for q, rq in enumerate(ids):
                route_q = network.routes[rq]
                for li, lane in enumerate(route_p.lanes):
                    if lane in route_q.lanes:
                        lq = route_q.lanes.index(lane)
                        offset[p, q] = route_p.lane_start[li] - route_q.lane_start[lq]
                        shared_q[p, q] = route_q.lane_start[lq]
                        shared_end_q[p, q] = np.inf
                        k = 0  # the shared run of lanes, in both routes' order: where it ends, they part
                        while li + k < len(route_p.lanes) and lq + k < len(route_q.lanes) and \
                                route_p.lanes[li + k] is route_q.lanes[lq + k]:
                            k += 1
                        if lq + k < len(route_q.lanes) and li + k < len(route_p.lanes):
                            shared_end_q[p, q] = route_q.lane_start[lq + k]
                        break
        zones = {}
        for z in network.conflicts:
            p, q = ids.index(z.route_a), ids.index(z.route_b)
            if _diverges(network, z):  # the lanes part: followers stay followers until the zone's end
                shared_end_q[p, q] = max(shared_end_q[p, q], z.exit_b)
                shared_end_q[q, p] = max(shared_end_q[q, p], z.exit_a)
                continue
            zones[(p, q)] = (z.enter_a, z.exit_a, z.enter_b, z.exit_b, z.must_yield(z.route_a))
            zones[(q, p)] = (z.enter_b, z.exit_b, z.enter_a, z.exit_a, z.must_yield(z.route_b))
        return cls(ids, v_ref, offset, shared_q, zones, shared_end_q, xy)

    def lookup(self, route_idx: np.ndarray, s: np.ndarray) -> np.ndarray:
        i = np.minimum((s * (1.0 / GRID)).astype(np.int64), self.v_ref.shape[1] - 1)  # s >= 0
        return self.v_ref[route_idx, i]


def _diverges(network, zone) -> bool:
    """Whether a conflict zone is where two routes part after sharing a lane: both arrive at it on one lane."""
    a, b = network.routes[zone.route_a], network.routes[zone.route_b]
    before_a, before_b = a.lane_at(max(zone.enter_a - 1.0, 0.0)), b.lane_at(max(zone.enter_b - 1.0, 0.0))
    return before_a is before_b


@dataclass(frozen=True)
class ModelVehicle:
    """One vehicle of the extended map as the planner sees it; or, with ``samples``, one it does not see now."""

    id: str
    routes: tuple[int, ...]  # candidate route indices into RouteTables.route_ids
    route_probs: tuple[float, ...]
    s: tuple[float, ...]  # arc length on each candidate route [m]
    v: float  # observed speed [m/s]
    belief: tuple[float, float, float, float]  # over Intention
    cooperative_only: bool  # seen only through the IOV's map
    # a vehicle the ego does not see now (tracked before, or a hypothesis of unseen traffic,
    # cpod_common.planning.occluded_vehicles): draws of (route index, s [m], v [m/s], intention) that the particles pick
    # from instead of the fields above; s = ABSENT_S where a draw holds no vehicle
    samples: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    braking: float = 0.0  # the deceleration it was seen braking at, which the model lets it go on with [m/s², ≤ 0]
    pedestrian: bool = False  # a road user under 1 m long (or a hypothesis of a pedestrian lane): its own switch rate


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


def _bilinear(xs, ys, table, x, y):
    """Bilinear interpolation of ``table`` on the grid ``xs × ys`` at the points ``(x, y)`` (arrays of one shape)."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    return kernels.bilinear(_c(xs), _c(ys), _c(table), _c(x.ravel()), _c(y.ravel())).reshape(x.shape)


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
    # occlusion "hypotheses": who sees what from where (RouteVisibility, over the same sorted route ids); the
    # tree then observes a vehicle when the ego sees it, or the IOV does after an ACTIVE step. None: the paper's
    # observation (every vehicle of the extended map; those only the IOV's map holds after ACTIVE steps)
    sight: object | None = None
    # vehicles standing still when the decision is taken, as the extended map shows them: they hide what is behind
    # them from the ego and the IOV in the tree's observation (with "hypotheses": a parked van hides the pedestrian
    # in front of it). Rows (x [m], y [m], heading [rad], half length [m], half width [m], index into vehicles or -1)
    occluders: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))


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
        present = {ctx.ego_route} | {r for v in ctx.vehicles for r in v.routes}
        # only zones between routes that some modelled vehicle can be on matter to this decision
        zones = [(p, q, *z) for (p, q), z in sorted(tables.zones.items()) if p in present and q in present]
        self._zone_rows = np.array(zones, dtype=np.float64).reshape(len(zones), 7)
        self._iov = -1 if ctx.iov is None else int(ctx.iov)
        self._params = np.array([getattr(self.cfg, name) for name in kernels.PARAM_NAMES], dtype=np.float64)
        self._pin = -1 if pinned_cpod is None else int(pinned_cpod)
        if ctx.sight is not None:
            assert tuple(ctx.sight.route_ids) == tuple(tables.route_ids), "sight and route tables disagree on routes"
            sight, sight_inv = _c(ctx.sight.table, np.uint8), 1.0 / ctx.sight.step
        else:
            sight, sight_inv = _NO_SIGHT, 0.0
        self._kernel_model = (self.m, int(ctx.ego_route), _c(tables.v_ref), _c(tables.offset), _c(tables.shared_span),
                              self._zone_rows, _c(ctx.ego_v_allowed), _c(SPEED_FACTOR), _c(self.coop, np.bool_),
                              sight, sight_inv, self._iov, float(ctx.goal_s), self._params,
                              _c(tables.xy if tables.xy is not None else np.zeros((len(tables.route_ids), 1, 2))),
                              _joint_occluders(ctx.occluders), self._switch_rates())

    def _switch_rates(self) -> np.ndarray:
        """Each vehicle's chance a step to change its intention, in the order of ``ctx.vehicles``."""
        c = self.cfg
        walker = c.intention_switch if c.pedestrian_switch < 0 else c.pedestrian_switch
        return np.array([walker if v.pedestrian else c.intention_switch for v in self.ctx.vehicles], dtype=np.float64)

    # ----------------------------------------------------------------- layout
    def initial_particles(self, k: int, rng: np.random.Generator) -> np.ndarray:
        """K particles: intentions from the beliefs, routes from the road context (paper §IV-C)."""
        states = np.empty((k, self.state_dim))
        states[:, 0] = self.ctx.ego_s
        states[:, 1] = self.ctx.ego_v
        for i, veh in enumerate(self.ctx.vehicles):
            col = EGO_COLS + VEH_COLS * i
            if veh.samples is not None:  # an unseen vehicle: its particles pick from its draws
                pick = rng.integers(len(veh.samples[0]), size=k)
                route, s, v, intention = (np.asarray(a)[pick] for a in veh.samples)
                states[:, col], states[:, col + 1], states[:, col + 2], states[:, col + 3] = s, v, intention, route
                states[:, col + 4] = 0.0  # unseen now: no braking observed
                continue
            choice = rng.choice(len(veh.routes), size=k, p=np.array(veh.route_probs) / sum(veh.route_probs))
            states[:, col] = np.array(veh.s)[choice]
            states[:, col + 1] = veh.v
            b = np.maximum(np.array(veh.belief, dtype=float), 0.0)
            states[:, col + 2] = rng.choice(4, size=k, p=b / b.sum())
            states[:, col + 3] = np.array(veh.routes)[choice]
            braking = min(float(veh.braking), 0.0) if self.cfg.brake_hold_s > 0.0 else 0.0
            if braking < 0.0:  # each particle: how hard it goes on braking, around the estimate
                braking = np.clip(braking + self.cfg.brake_spread * rng.standard_normal(k), -self.cfg.brake, 0.0)
            states[:, col + 4] = braking
        return states

    def iov_behaviour_weights(self, states: np.ndarray, accel_obs: float, sigma: float, rng: np.random.Generator,
                              draws: int = 8) -> np.ndarray | None:
        """Weights of ``states`` by how well each explains the IOV's observed acceleration [m/s²]: the IOV reacts
        to what it sees, so its braking is evidence of what the ego does not see (a stopped car ahead of it, a
        main-road car it gives way to). The model's own step predicts the IOV's acceleration in each state (the
        mean likelihood over ``draws`` random streams, ego CONSTANT and DEACTIVE); the likelihood of the
        observation is Gaussian with ``sigma``. None without an IOV; uniform if nothing explains it. The IOV's
        observed braking is left out of the state here: it is what the particles are asked to explain."""
        if self.ctx.iov is None:
            return None
        n = len(states)
        rows = np.repeat(states, draws, axis=0)
        rows[:, EGO_COLS + VEH_COLS * self.ctx.iov + 4] = 0.0
        res = self.step(rows, CONSTANT, rng.random(n * draws))  # CONSTANT is 3 * DEACTIVE + CONSTANT, or pinned
        col = EGO_COLS + VEH_COLS * self.ctx.iov + 1
        predicted = (res.next_states[:, col] - rows[:, col]) / self.cfg.step_s
        like = np.exp(-0.5 * ((predicted - accel_obs) / sigma) ** 2).reshape(n, draws).mean(axis=1)
        total = like.sum()
        return like / total if total > 0 and np.isfinite(total) else np.full(n, 1.0 / n)

    # ----------------------------------------------------------------- dynamics (compiled: cpod_kernels)
    def step(self, states, action, random_numbers):
        return self.step_mixed(states, np.full(len(states), action, dtype=np.int64), random_numbers)

    def full_action(self, action: int) -> tuple[int, int]:
        """``(a_cpod, a_acc)`` of one of the solver's actions."""
        cpod, acc = split_action(action if self.pinned is None else 3 * self.pinned + action)
        return int(cpod), int(acc)

    def step_mixed(self, states, actions, random_numbers):
        return StepResult(*kernels.step_batch(
            _c(states), _c(actions, np.int64), self._pin, _c(random_numbers), *self._kernel_model))

    def observation_likelihood(self, next_states, action, obs_key):
        raise NotImplementedError("the ego's beliefs come from the BeliefTracker (paper Eq. 7), "
                                  "not from a particle filter over this model")

    # ----------------------------------------------------------------- bounds
    def decision_reward(self) -> np.ndarray | None:
        """R_intention and R_TTC (paper §IV-B-5), for the decision being taken now: per root action, what going
        ACTIVE earns on the current belief. R_intention is paid in the states where the IOV is not NORMAL, so
        on the belief it is ``r_intention · (1 − b_NORMAL(IOV))``; R_TTC where the ego–IOV TTC, from the
        states observed now, is under the threshold (weighted over the IOV's candidate routes). Both are the
        same for every acceleration, so they steer only the sharing decision; deeper in the tree ACTIVE pays
        R_comm alone. None when CPoD is pinned (no CPoD term) or there is no IOV, and with the occluded-traffic
        observation (``ctx.sight``): there the search values ACTIVE by what the IOV's map shows it, which is what
        the paper's two terms stand in for, and R_comm is its price."""
        if self.pinned is not None or self.ctx.iov is None or self.ctx.sight is not None:
            return None
        c = self.cfg
        iov = self.ctx.vehicles[self.ctx.iov]
        now = c.r_intention * (1.0 - float(iov.belief[Intention.NORMAL])) + c.r_ttc * self._ttc_under_threshold(iov)
        return np.array([now if cpod == ACTIVE else 0.0 for cpod in (DEACTIVE, ACTIVE) for _ in range(3)])

    def root_action_groups(self) -> list[list[int]] | None:
        """With the occluded-traffic observation, the trials take turns between the DEACTIVE and the ACTIVE
        actions at the root: what ACTIVE is worth shows only in the subtree below it (what the IOV's map lets
        the ego do next), and its upper bound is the DEACTIVE one's less R_comm, so it would never be searched."""
        if self.pinned is not None or self.ctx.sight is None:
            return None
        return [[action_of(DEACTIVE, a) for a in range(3)], [action_of(ACTIVE, a) for a in range(3)]]

    def _ttc_under_threshold(self, iov: ModelVehicle) -> float:
        """The probability, over the IOV's candidate routes, that the ego closes on it now with a TTC under
        ``ttc_threshold_s`` (the gap as the model measures it: along a shared path, bumper to bumper)."""
        t, e = self.tables, self.ctx.ego_route
        closing = self.ctx.ego_v - iov.v
        if closing <= 1e-3:
            return 0.0
        total = sum(iov.route_probs)
        p = 0.0
        for r, prob, s in zip(iov.routes, iov.route_probs, iov.s):
            s_on = s + t.offset[e, r]
            if s >= t.shared_q[e, r] and s_on > self.ctx.ego_s:
                gap = s_on - self.ctx.ego_s - self.cfg.ego_length
                p += prob * (gap / closing < self.cfg.ttc_threshold_s)
        return p / total if total > 0 else 0.0

    def upper_bound(self, states):
        """The ego alone (its value table; without one, full speed to the goal), plus the best a CPoD step can
        earn in the horizon (``max(0, R_comm)``, zero for a cost; none when pinned) at every step to the goal."""
        c, g = self.cfg, self.discount
        cpod_best = max(0.0, c.r_comm) if self.pinned is None else 0.0
        table = self.ctx.ego_value
        if table is not None:
            return kernels.upper_bounds(_c(states), float(self.ctx.goal_s), cpod_best, self._params, self.discount,
                                        table.s_grid, table.v_grid, table.value)
        steps = np.ceil(np.maximum(self.ctx.goal_s - states[:, 0], 0.0) / (c.v_max * c.step_s))
        alone = c.k_speed * (1.0 - g**steps) / (1.0 - g) + c.r_goal * g ** np.maximum(steps - 1, 0)
        return alone + cpod_best * (1.0 - g**steps) / (1.0 - g)

    def tail_value(self, states):
        """Where a rollout is cut off: brake to a stop and wait, DEACTIVE. Valid when the rollout policy has
        kept room to stop, which it does by braking for anything within its stopping distance."""
        c, g = self.cfg, self.discount
        steps = np.ceil(states[:, 1] / (abs(c.decel) * c.step_s))
        return c.r_action * (1.0 - g**steps) / (1.0 - g)

    def default_action(self, states, groups, weights):
        """A cautious driver: brake for what is ahead or for a priority vehicle, else follow the limit, DEACTIVE.

        Each particle votes; every group then takes its weighted majority, so the action depends only on the
        history (a valid lower bound). It never buys the map: in the horizon ACTIVE only costs R_comm (the
        information it brings is what the search itself values). Pinned, the action is the ``a_acc``.
        """
        m, route, _, offset, shared, zones, allowed, _, _, sight, sight_inv = self._kernel_model[:11]
        return kernels.default_votes(_c(states), _c(groups, np.int64), _c(weights), m, route, offset, shared, zones,
                                     allowed, sight, sight_inv, self._params)

    def rollout(self, states, groups, weights, random_numbers):
        """:meth:`default_action` rolled out for ``len(random_numbers)`` steps and closed by :meth:`tail_value`,
        in one compiled call (the solver's protocol hook; the same values as its generic rollout)."""
        return kernels.rollouts(_c(states), _c(groups, np.int64), _c(weights), _c(random_numbers), self.discount,
                                self._pin, *self._kernel_model)

    # ----------------------------------------------------------------- unused by the ego (beliefs come from the tracker)
    def initial_belief(self, rng):
        k = 500
        return self.initial_particles(k, rng), np.full(k, 1.0 / k)

    def sample_initial_state(self, rng):
        return self.initial_particles(1, rng)[0]


_NO_SIGHT = np.zeros((1, 1, 1, 1), dtype=np.uint8)  # the kernels' sight table where the model has none


def _joint_occluders(occluders) -> np.ndarray:
    """The context's occluder rows as the kernels read them: (x, y, cos and sin of the heading, half length, half width,
    the owner's joint index: the ego is 0, vehicle j is j + 1, none -1)."""
    rows = np.array(occluders, dtype=np.float64).reshape(-1, 6)
    owner = np.where(rows[:, 5] >= 0, rows[:, 5] + 1.0, -1.0)
    return np.ascontiguousarray(np.column_stack([rows[:, :2], np.cos(rows[:, 2]), np.sin(rows[:, 2]), rows[:, 3:5], owner]))


def _c(a, dtype=np.float64) -> np.ndarray:
    """``a`` as a C-contiguous array of ``dtype``: the one layout the kernels are compiled for (the solver's
    ``streams[:, sid]`` came Fortran-ordered once, and any caller's array may; another layout would compile
    a second version mid-run)."""
    return np.ascontiguousarray(a, dtype=dtype)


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
