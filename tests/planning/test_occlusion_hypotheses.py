"""The planner's occluded-traffic option ([planner] occlusion = "hypotheses"): in the tree, what ACTIVE shows is
what the IOV sees from where a particle puts it; the search buys the IOV's map where what it shows matters;
the paper's option decides as it did before the option existed; either decides the same for the same seed."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cpod_common.world import scenarios
from cpod_common.planning.cpod_model import (ABSENT_S, ACTIVE, CONSTANT, DEACTIVE, EGO_COLS, VEH_COLS, CpodConfig,
                                    CpodModel, EgoValueTable,
                                    ModelVehicle, PlanningContext, RouteTables, action_of)
from cpod_common.planning.ego_agent import EgoAgent, ego_allowed_speeds
from cpod_common.planning.planner_config import PlannerConfig
from cpod_common.planning.pomdp.despot import Despot, DespotConfig
from cpod_common.planning.road_context import RoadContext
from cpod_common.world.route_visibility import RouteVisibility
from cpod_common.runner.simulation import Simulation, default_agents

CROSSING = Path(__file__).parents[1] / "data" / "blind_crossing.toml"


@pytest.fixture(scope="module")
def crossing(tmp_path_factory):
    sc = scenarios.load(CROSSING)
    ctx = RoadContext.build(sc, cache_dir=tmp_path_factory.mktemp("ctx"))
    tables = RouteTables.build(sc.network, ctx.v_ref_route)
    cfg = CpodConfig()
    route = sc.network.routes["side"]
    allowed = ego_allowed_speeds(route, cfg.comfort_decel, tables.v_ref.shape[1] * 0.5)
    goal = route.length - 20.0
    return tables, allowed, goal, EgoValueTable.build(allowed, goal, cfg, 0.95, 20), RouteVisibility.build(
        sc.network, sc.sensor)


def model(crossing, lo, hi, k=100, exists=0.5, ego_s=72.0, seed=0, sight=True):
    """The ego 28 m before the crossing at 10 m/s, the IOV past it, and a hypothesis of a main-road vehicle at
    10 m/s somewhere in ``[lo, hi]`` on the main road (s = 150 at the crossing), there with ``exists``."""
    tables, allowed, goal, value, vis = crossing
    side, main = tables.route_ids.index("side"), tables.route_ids.index("main")
    rng = np.random.default_rng(seed)
    there = rng.random(k) < exists
    s = np.where(there, rng.uniform(lo, hi, k), ABSENT_S)
    unseen = ModelVehicle("unseen:main", (main,), (1.0,), (0.0,), 0.0, (0.0, 0.0, 1.0, 0.0), False,
                          (np.full(k, main), s, np.where(there, 10.0, 0.0), np.full(k, 2)))
    iov = ModelVehicle("iov", (side,), (1.0,), (112.0,), 10.0, (0.0, 0.0, 1.0, 0.0), False)
    ctx = PlanningContext(side, ego_s, 10.0, goal, allowed, (iov, unseen), 0, value, vis if sight else None)
    return CpodModel(ctx, tables, CpodConfig())


def best_values(m, trials=40, k=100, seed=0):
    solver = Despot(m, DespotConfig(num_scenarios=k, search_depth=20, max_trials=trials, max_policy_sim_len=20,
                                    seed=seed))
    result = solver.search_particles(m.initial_particles(k, np.random.default_rng(seed + 1)))
    q = {c.action: c.lower for c in solver.root.children}
    return result, max(q[action_of(ACTIVE, a)] for a in range(3)), max(q[action_of(DEACTIVE, a)] for a in range(3))


def test_active_shows_what_the_iov_sees_and_deactive_only_what_the_ego_does(crossing):
    m = model(crossing, 105.0, 130.0)  # 20-45 m west of the crossing: in the IOV's sight, not in the ego's
    states = m.initial_particles(100, np.random.default_rng(1))
    u = np.random.default_rng(2).random(100)
    off = m.step(states, action_of(DEACTIVE, CONSTANT), u)
    on = m.step(states, action_of(ACTIVE, CONSTANT), u)
    np.testing.assert_array_equal(on.next_states, off.next_states)
    # nothing to farm: what ACTIVE buys is an observation; its reward is DEACTIVE's plus R_comm, in every state
    assert not on.terminal.any()
    np.testing.assert_allclose(on.rewards - off.rewards, CpodConfig().r_comm)
    there = states[:, EGO_COLS + VEH_COLS] < ABSENT_S
    slot = lambda keys: (keys // 2) % 64  # the main-road vehicle's 6 bits of the key (63: not seen)
    assert there.any() and (~there).any()
    assert (slot(off.obs_keys) == 63).all()  # DEACTIVE: the ego cannot see past the corner, there or not
    assert (slot(on.obs_keys)[there] < 63).all() and (slot(on.obs_keys)[~there] == 63).all()  # ACTIVE: the IOV can


def test_the_search_buys_the_map_where_what_it_shows_changes_the_ego_s_next_moves(crossing):
    result, active, deactive = best_values(model(crossing, 105.0, 130.0))
    assert active > deactive and result.action // 3 == ACTIVE
    # a main-road vehicle 130-150 m away cannot reach the crossing before the ego has cleared it: the map
    # would show nothing that matters, and it costs R_comm
    result, active, deactive = best_values(model(crossing, 0.0, 20.0))
    assert active < deactive and result.action // 3 == DEACTIVE
    assert deactive - active == pytest.approx(-CpodConfig().r_comm, abs=1e-6)


def test_without_the_sight_table_the_hypothesis_is_not_what_active_shows(crossing):
    """The paper's observation only knows which vehicles came in the IOV's map (none here): ACTIVE buys nothing."""
    result, active, deactive = best_values(model(crossing, 105.0, 130.0, sight=False))
    assert deactive - active == pytest.approx(-CpodConfig().r_comm, abs=1e-6)


PAPER_DECISIONS = {  # the cpod decisions of seed 5 before the occlusion option existed (commit 2cd8e6d); the single
    # lane's re-captured on purpose when issue 25 gave it a goal (a longer trial on a shorter road: its first 36
    # decisions are those of 2cd8e6d, the rest differ from the end of the stop on)
    "t_junction": "C.C.C.C.C.C.C.C.C.C.A.C.C.C.C+D+D+D+D+C+C+C+C+C+C+C+A+C+A+A+A+A+A+A.A.A.A.A.A.C.C.A.A.A.A.C.A.A.A.C.C.",
    "single_lane": "A.C.C.A.C.C.C.C.C.C.A.C.C.C.C.C.C.C.C.C+D+D+D+D+D+D+D+C+C+C+C+C+C+C+C+C+C+D+C+C+A+C+A+C+C+A+A+A+A+A"
                   "+A+A+A+A+A.A.A.A.A.A.A.A.A.C.C.C.C.C.C.C.C.C.C.C.",
}


def decisions(scenario, seed, planner, max_time=None):
    if max_time is not None:
        scenario = dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim, max_time=max_time))
    trial = scenario.draw(seed)
    agents = default_agents(scenario, trial)
    agents["ego"] = EgoAgent(scenario, trial.vehicles["ego"], mode="cpod", seed=seed, planner=planner)
    result = Simulation(scenario, seed, agents=agents, trial=trial).run()
    return "".join(d.a_acc[0] + ("+" if d.a_cpod == "ACTIVE" else ".") for d in result.decisions), result


@pytest.mark.parametrize("name", ["t_junction", "single_lane"])
def test_the_paper_option_decides_as_before_the_option_existed(name):
    """Without the observed braking (brake_hold_s = 0, issue 25's prediction off) the paper option is the model it was."""
    scenario = scenarios.load(name)
    cfg = PlannerConfig.from_table(scenario.planner)
    paper = dataclasses.replace(cfg, occlusion="paper", model=dataclasses.replace(cfg.model, brake_hold_s=0.0))
    assert decisions(scenario, 5, paper)[0] == PAPER_DECISIONS[name]


@pytest.mark.parametrize("occlusion", ["paper", "hypotheses"])
def test_the_same_seed_gives_the_same_decisions_with_either_option(occlusion, single_lane):
    planner = dataclasses.replace(PlannerConfig.from_table(single_lane.planner), occlusion=occlusion)
    a, ra = decisions(single_lane, 3, planner, max_time=8.0)
    b, rb = decisions(single_lane, 3, planner, max_time=8.0)
    assert a == b and ra.trajectory == rb.trajectory
    assert decisions(single_lane, 4, planner, max_time=8.0)[1].trajectory != ra.trajectory


def test_the_iov_braking_weighs_up_the_unseen_car_it_brakes_for(single_lane, tmp_path):
    """What the IOV does is evidence of what it sees: an IOV braking hard is explained by a stopped car ahead of
    it, an IOV keeping its speed by none. The particles' weights say so."""
    ctx = RoadContext.build(single_lane, cache_dir=tmp_path)
    tables = RouteTables.build(single_lane.network, ctx.v_ref_route)
    cfg = CpodConfig()
    route = single_lane.network.routes["road"]
    allowed = ego_allowed_speeds(route, cfg.comfort_decel, tables.v_ref.shape[1] * 0.5)
    k = 200
    there = np.arange(k) % 2 == 0  # half the draws: a car stopped 12 m ahead of the IOV; the others: none
    unseen = ModelVehicle("unseen:road", (0,), (1.0,), (0.0,), 0.0, (0.25, 0.25, 0.25, 0.25), False,
                          (np.zeros(k, dtype=np.int64), np.where(there, 80.0, ABSENT_S), np.zeros(k),
                           np.where(there, 0, 2)))
    iov = ModelVehicle("iov", (0,), (1.0,), (63.5,), 9.0, (0.0, 0.0, 1.0, 0.0), False)
    ctx_ = PlanningContext(0, 40.0, 9.0, route.length - 20.0, allowed, (iov, unseen), 0, None,
                           RouteVisibility.build(single_lane.network, single_lane.sensor))
    m = CpodModel(ctx_, tables, cfg)
    states = m.initial_particles(k, np.random.default_rng(0))
    stopped = states[:, EGO_COLS + VEH_COLS] < ABSENT_S
    braking = m.iov_behaviour_weights(states, -4.0, 0.6, np.random.default_rng(1))
    cruising = m.iov_behaviour_weights(states, 0.0, 0.6, np.random.default_rng(1))
    assert abs(braking.sum() - 1.0) < 1e-12 and abs(cruising.sum() - 1.0) < 1e-12
    assert braking[stopped].sum() > 0.95 and cruising[stopped].sum() < 0.05
