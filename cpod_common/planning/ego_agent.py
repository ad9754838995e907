"""The ego vehicle's agent: own SensorFrame (+ the IOV's SensingMap) → extended map → beliefs → DESPOT → Decision.

Every decision period (0.5 s) it merges the IOV's map when one arrived and is fresh (paper Eq. 2), updates
the intention beliefs (paper Eq. 7), identifies the IOV, builds the CPoD POMDP over the extended map's
vehicles and plans with DESPOT. Between decisions it holds ``a_acc`` and steers by pure pursuit every tick.

Modes, for the paper's comparison (§V-B):
- ``cpod``: the POMDP decides both ``a_acc`` and ``a_cpod``;
- ``cpwo``: never ACTIVE; ``cpw``: always ACTIVE (the POMDP still chooses ``a_acc``, with ``a_cpod`` pinned);
- ``rule``: ACTIVE while the IOV decelerates (by more than ``[planner] rule_slowing_mps`` between decisions) or
  its NORMAL belief is under ``rule_normal_below`` (0.25 m/s, 0.5); ``a_acc`` from the POMDP;
- ``periodic``: ACTIVE on every n-th decision (``[planner] periodic_every``), else DEACTIVE; ``a_acc`` from the POMDP.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

import numpy as np

from . import cpod_kernels
from .belief_tracker import BeliefTracker
from .cpod_model import (ACC_NAMES, ACTIVE, CPOD_NAMES, DEACTIVE, GRID, CpodModel, EgoValueTable, ModelVehicle,
                         PlanningContext, RouteTables, ego_command)
from ..world.intention import Intention
from .iov import identify_iov
from .map_value import SearchInputs
from .motion_estimate import AccelerationEstimator, observed_braking
from ..world.kinematics import PurePursuit
from ..wire.messages import Control, Decision, PlannerStats, SensingMap, SensorFrame
from .occluded_vehicles import UnseenVehicles, standing_boxes
from .planner_config import PlannerConfig
from ..world.perception import merge_maps, perceived_objects
from .pomdp.belief import systematic_resample
from .pomdp.despot import Despot, DespotConfig
from .road_context import RoadContext
from ..world.scenarios import Scenario, VehicleInit

MODES = ("cpod", "cpwo", "cpw", "rule", "periodic")
PLANNER_STREAM = 2  # decision k's generators are seeded with [seed, PLANNER_STREAM, tick]
UNSEEN_STREAM = 3  # ... and the draws of its unseen vehicles with [seed, UNSEEN_STREAM, tick]
BEHAVIOUR_STREAM = 4  # ... and the streams that weigh particles by the IOV's behaviour with [seed, 4, tick]
PEDESTRIAN_M = 1.0  # a road user shorter than this is a pedestrian: it changes its mind at its own rate [m]
ACCEL_SPREAD = 0.3  # beyond the speeds' noise, how far the IOV's acceleration may stray from the model's [m/s²]


def ego_allowed_speeds(route, comfort_decel: float, length: float) -> np.ndarray:
    """The ego's speed governor along its route on a ``GRID`` grid: the limit, and slowing ahead of a lower one."""
    grid = np.arange(0.0, length, GRID)
    allowed = np.asarray(route.speed_limit(grid), dtype=float).copy()
    for i in range(len(grid) - 2, -1, -1):  # v² ≤ v_next² + 2 b ds
        allowed[i] = min(allowed[i], math.sqrt(allowed[i + 1] ** 2 + 2.0 * comfort_decel * GRID))
    return allowed


class EgoAgent:
    """The ego's decision making with cooperative perception on demand."""

    def __init__(self, scenario: Scenario, init: VehicleInit, mode: str = "cpod", seed: int = 0,
                 planner: PlannerConfig | None = None, road_context: RoadContext | None = None):
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; expected one of {', '.join(MODES)}")
        spec = scenario.ego
        self.vehicle_id = spec.id
        self.scenario, self.mode, self.seed = scenario, mode, seed
        self.cfg = planner or PlannerConfig.from_table(scenario.planner)
        self.route = scenario.network.routes[spec.route]
        # the ego's maximum speed (R_speed's scale, the value table's grid) is at least what its route allows
        top = max(lane.speed_limit for lane in self.route.lanes)
        if top > self.cfg.model.v_max:
            self.cfg = dataclasses.replace(self.cfg, model=dataclasses.replace(self.cfg.model, v_max=top))
        self.goal_s = self.route.length - scenario.sim.goal_margin
        self.context = road_context or RoadContext.build(scenario)
        self.tables = RouteTables.build(scenario.network, self.context.v_ref_route)
        self.route_index = self.tables.route_ids.index(spec.route)
        self.allowed = ego_allowed_speeds(self.route, self.cfg.model.comfort_decel, self.tables.v_ref.shape[1] * GRID)
        self.ego_value = EgoValueTable.build(self.allowed, self.goal_s, self.cfg.model, self.cfg.discount,
                                             self.cfg.search_depth)
        # a vehicle's intention while planning: constant with the paper's model (its §IV-B); beyond the paper, with
        # "hypotheses", it switches with the scenario's own [planner.model] intention_switch, else the tracker's
        walker = self.cfg.model.pedestrian_switch
        if self.cfg.occlusion == "paper":
            switch = walker = 0.0
        elif "intention_switch" in scenario.planner.get("model", {}):
            switch = self.cfg.model.intention_switch
        else:
            switch = self.cfg.belief.switch_prob
        self.cfg = dataclasses.replace(self.cfg, model=dataclasses.replace(self.cfg.model, intention_switch=switch,
                                                                            pedestrian_switch=walker))
        self.pedestrians: set[str] = set()  # the road users seen under PEDESTRIAN_M long
        self.beliefs = BeliefTracker(self.context, self.vehicle_id, self.cfg.belief)
        self.unseen = (UnseenVehicles(scenario, self.context, self.tables, spec.route, self.cfg.track_memory_s)
                       if self.cfg.occlusion == "hypotheses" else None)
        self._cleared_seq: int | None = None  # the IOV map whose view last cleared the unseen traffic
        self._iov_seen: tuple[str, float, float] | None = None  # (IOV, speed [m/s], t [s]) at the last decision
        self.period = scenario.sim.decision_period
        cpod_kernels.warm_up()  # once per process: the compiled model loads now, not at the first decision
        self.connected = {v.id for v in scenario.vehicles if v.connected and v.id != spec.id}
        self.decision_every = round(scenario.sim.decision_period / scenario.sim.dt)
        self.tracker = PurePursuit()
        self.motion = AccelerationEstimator()  # every vehicle's acceleration, from the speeds it was seen at
        self.s = init.s
        self.a_acc, self.a_cpod = 2, DEACTIVE  # CONSTANT, DEACTIVE until the first decision
        self.iov: str | None = None
        self.last_decision: Decision | None = None
        self.last_search: SearchInputs | None = None  # what the last decision's search started from
        self.last_iov_map: SensingMap | None = None
        self._prev_iov_speed: float | None = None
        self._decisions = 0  # decisions made so far ("periodic" pins by their count)
        self.v2v_bytes = 0
        self.unavailable: set[str] = set()  # sources whose link is gone (docs/faults.md)

    # ---------------------------------------------------------------- per tick
    def act(self, frame: SensorFrame, v2v: Mapping[str, SensingMap] | None = None) -> Control:
        own = frame.own
        steer, self.s = self.tracker.steer(self.route, own.x, own.y, own.heading, own.speed, self.s)
        for o in frame.map.objects:  # every tick: the speeds that give each vehicle's acceleration
            self.motion.observe(frame.t, o.id, o.speed, o.cov[15])
        for src, smap in (v2v or {}).items():
            if src == self.iov:
                self.last_iov_map = smap
        if frame.tick % self.decision_every == 0:
            self.decide(frame)
        acc = float(ego_command(np.array([self.a_acc]), np.array([own.speed]), self._allowed_at(self.s),
                                self.cfg.model, dt=self.scenario.sim.dt)[0])
        return Control(self.vehicle_id, frame.tick, acc, steer)

    def v2v_sources(self) -> tuple[str, ...]:
        return (self.iov,) if self.a_cpod == ACTIVE and self.iov is not None and self.iov not in self.unavailable else ()

    def set_cooperative_available(self, src: str, available: bool) -> None:
        """The service's liveliness watch: ``src`` (or the bridge) is gone, or back. While the IOV is unavailable,
        the ego plans on board only: ``a_cpod`` is pinned DEACTIVE and no map of it is used or awaited."""
        (self.unavailable.discard if available else self.unavailable.add)(src)
        if not available and self.last_iov_map is not None and self.last_iov_map.sender == src:
            self.last_iov_map = None

    def _allowed_at(self, s: float) -> np.ndarray:
        return np.array([self.allowed[min(int(s / GRID), len(self.allowed) - 1)]])

    # ---------------------------------------------------------------- per decision
    def extended_map(self, frame: SensorFrame) -> SensingMap:
        """paper Eq. (2): the own map, merged with the IOV's when it arrived and is still fresh enough
        (``[v2v] max_map_age_s`` at the time of use: the receive path checks it when the map is due)."""
        m = self.last_iov_map
        if m is None or self.a_cpod != ACTIVE or frame.t - m.t > self.scenario.link.max_map_age_s + 1e-9:
            return frame.map
        return merge_maps(frame.map, [m])

    def decide(self, frame: SensorFrame) -> Decision:
        """One decision: :meth:`search_inputs` (the extended map, beliefs, IOV, model and particles), then DESPOT."""
        search = self.search_inputs(frame)
        result = Despot(search.model, search.config).search_particles(search.particles, search.weights)
        cpod, acc = search.model.full_action(result.action)
        self.a_acc, self.a_cpod = int(acc), int(cpod)
        beliefs = {vid: tuple(float(p) for p in b) for vid, b in self.beliefs.beliefs().items()}
        self.last_decision = Decision(
            self.vehicle_id, frame.tick, frame.t, ACC_NAMES[self.a_acc], CPOD_NAMES[self.a_cpod], self.iov, beliefs,
            PlannerStats(result.trials, result.wall_time, result.root_value, result.root_lower, result.root_upper))
        return self.last_decision

    def search_inputs(self, frame: SensorFrame) -> SearchInputs:
        """What the decision of ``frame`` searches from (kept as ``last_search``): the extended map merged, the
        speeds and beliefs updated, the IOV identified, the model built and its particles drawn, without the
        search. Called once per decision tick (it advances the beliefs); :meth:`decide` calls it."""
        own_ids = {o.id for o in frame.map.objects}
        merged = self.extended_map(frame)
        self.pedestrians |= {o.id for o in merged.objects if o.length < PEDESTRIAN_M}
        if merged is not frame.map:  # the IOV's map adds speeds of what only it sees, at its own time
            for o in self.last_iov_map.objects:
                if o.id not in own_ids:
                    self.motion.observe(self.last_iov_map.t, o.id, o.speed, o.cov[15])
        self.motion.forget_before(frame.t)
        objects = perceived_objects(merged)
        self.beliefs.update(merged, objects)  # the merged map's perceived objects, computed once
        ego_view = self._update_unseen(frame, merged, objects) if self.unseen is not None else None
        self.iov = identify_iov(self.route, self.s, objects, self.context, self.connected, ego_id=self.vehicle_id)
        ctx = self._context(frame, objects, own_ids)
        if self.unseen is not None:
            ctx = self._with_unseen(ctx, frame, objects, ego_view)
        cpod_pin = self._pinned_cpod(objects)
        model = CpodModel(ctx, self.tables, self.cfg.model, self.cfg.discount, pinned_cpod=cpod_pin)
        rng = np.random.default_rng([self.seed, PLANNER_STREAM, frame.tick])
        particles, weights = self._particles(model, rng, frame)
        config = DespotConfig(
            num_scenarios=self.cfg.num_scenarios, search_depth=self.cfg.search_depth, xi=self.cfg.xi,
            pruning_constant=self.cfg.pruning_constant, time_per_move=self.cfg.time_per_move,
            max_trials=self.cfg.max_trials, max_rollout_work=self.cfg.max_rollout_work or None,
            max_policy_sim_len=self.cfg.rollout_depth,
            seed=int(rng.integers(2**31)))
        self.last_search = SearchInputs(model, particles, weights, config)  # for map_value; the next decide drops it
        return self.last_search

    def _pinned_cpod(self, objects) -> int | None:
        k, self._decisions = self._decisions, self._decisions + 1  # this decision's index, from 0
        if self.iov is not None and self.iov in self.unavailable:
            return DEACTIVE  # nothing can come from it: on-board perception only
        if self.mode == "cpwo":
            return DEACTIVE
        if self.mode == "cpw":
            return ACTIVE
        if self.mode == "periodic":
            return ACTIVE if k % self.cfg.periodic_every == 0 else DEACTIVE
        if self.mode == "rule":
            iov = next((o for o in objects if o.id == self.iov), None)
            if iov is None:
                self._prev_iov_speed = None
                return DEACTIVE
            decelerating = (self._prev_iov_speed is not None
                            and iov.speed < self._prev_iov_speed - self.cfg.rule_slowing_mps)
            self._prev_iov_speed = iov.speed
            normal = self.beliefs.belief(iov.id)[Intention.NORMAL]
            return ACTIVE if decelerating or normal < self.cfg.rule_normal_below else DEACTIVE
        return None

    def _update_unseen(self, frame: SensorFrame, merged: SensingMap, merged_objects):
        """The occluded-traffic belief's step: what the ego sees now, and what the IOV saw if its map came in."""
        own = merged_objects if merged is frame.map else perceived_objects(frame.map)
        ego_view = self.unseen.view_of(self.route.id, self.s, own)
        views = [ego_view]
        m = self.last_iov_map
        if merged is not frame.map and m is not None and m.seq != self._cleared_seq:  # a new IOV map came in
            self._cleared_seq = m.seq
            view = self.unseen.iov_view(m, perceived_objects(m), self.beliefs.route_belief(m.sender))
            if view is not None:
                views.append(view)
        self.unseen.update(self.period, views)
        return ego_view

    def _particles(self, model: CpodModel, rng: np.random.Generator, frame: SensorFrame):
        """The search's K particles and their weights (None: uniform). "hypotheses" weighs them by the IOV's
        behaviour; with ``candidates_per_scenario`` M > 1 it draws M·K and resamples K of them by weight
        (systematic resampling), so the search gets K equally weighted particles."""
        k = self.cfg.num_scenarios
        if self.unseen is None:
            return model.initial_particles(k, rng), None
        m = self.cfg.candidates_per_scenario
        particles = model.initial_particles(k * m, rng)
        weights = self._behaviour_weights(model, particles, frame)
        if weights is None or m == 1:
            return particles[:k], weights
        return particles[systematic_resample(weights, k, rng)], None

    def _behaviour_weights(self, model: CpodModel, particles, frame: SensorFrame):
        """Occlusion "hypotheses": weigh the particles by the IOV's acceleration since the last decision (what it
        brakes for is what it sees), when the IOV was in the extended map both times."""
        ctx = model.ctx
        iov = ctx.vehicles[ctx.iov] if ctx.iov is not None else None
        prev, self._iov_seen = self._iov_seen, (iov.id, iov.v, frame.t) if iov is not None else None
        if iov is None or prev is None or prev[0] != iov.id or not 0 < frame.t - prev[2] <= 1.5 * self.period + 1e-9:
            return None
        accel = (iov.v - prev[1]) / (frame.t - prev[2])
        sigma = math.hypot(math.sqrt(2.0) * self.scenario.sensor.sigma_speed / (frame.t - prev[2]), ACCEL_SPREAD)
        rng = np.random.default_rng([self.seed, BEHAVIOUR_STREAM, frame.tick])
        return model.iov_behaviour_weights(particles, accel, sigma, rng)

    def _with_unseen(self, ctx: PlanningContext, frame: SensorFrame, objects, ego_view) -> PlanningContext:
        rng = np.random.default_rng([self.seed, UNSEEN_STREAM, frame.tick])
        seen = {o.id for o in objects}
        k = self.cfg.num_scenarios * self.cfg.candidates_per_scenario
        extra = self.unseen.vehicles(rng, k, self.beliefs, seen, self.s,
                                     (frame.own.x, frame.own.y), ego_view, self.period, self.cfg.relevance_m,
                                     self.pedestrians)
        vehicles = ctx.vehicles + tuple(extra)
        index = {v.id: i for i, v in enumerate(vehicles)}
        # the vehicles standing near the ego hide what is behind them, in the tree's observation as in the belief
        near = [o for o in objects if o.id != self.vehicle_id
                and math.hypot(o.x - frame.own.x, o.y - frame.own.y) <= self.cfg.relevance_m]
        occluders = [(*box, index.get(o.id, -1)) for o in near for box in standing_boxes([o])]
        return dataclasses.replace(ctx, vehicles=vehicles, sight=self.unseen.sight,
                                   occluders=np.array(occluders, dtype=float).reshape(-1, 6))

    def _braking(self, vid: str, t: float) -> float:
        """The deceleration ``vid`` is seen braking at, which the model lets it go on with (0: none beyond doubt,
        or the prediction without it: ``brake_hold_s`` = 0)."""
        m = self.cfg.model
        if m.brake_hold_s <= 0.0:
            return 0.0
        return observed_braking(self.motion, vid, t, m.brake_floor, m.brake_z, m.brake)

    def _context(self, frame: SensorFrame, objects, own_ids) -> PlanningContext:
        own = frame.own
        vehicles = []
        for o in objects:
            if o.id == self.vehicle_id or math.hypot(o.x - own.x, o.y - own.y) > self.cfg.relevance_m:
                continue
            where = self.context.locate(o.x, o.y, o.heading)
            if where is None:
                continue
            # the tracker's route belief remembers, say, that a car came along the main road before a merge
            probs = {r: p for r, p in self.beliefs.route_belief(o.id).items() if r in where.route_s} or where.routes
            routes = [r for r in sorted(probs) if r in self.tables.route_ids and probs[r] > 0]
            if not routes:
                continue
            vehicles.append(ModelVehicle(
                o.id, tuple(self.tables.route_ids.index(r) for r in routes),
                tuple(probs[r] for r in routes), tuple(where.route_s[r] for r in routes),
                max(o.speed, 0.0), tuple(self.beliefs.belief(o.id)), o.id not in own_ids,
                braking=self._braking(o.id, frame.t), pedestrian=o.id in self.pedestrians))
        iov_slot = next((i for i, v in enumerate(vehicles) if v.id == self.iov), None)
        return PlanningContext(self.route_index, self.s, max(own.speed, 0.0), self.goal_s, self.allowed,
                               tuple(vehicles), iov_slot, self.ego_value)
