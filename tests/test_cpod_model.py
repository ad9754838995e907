"""The CPoD POMDP on the solver's batch protocol: dependencies only among modelled vehicles, observations
that ACTIVE buys, crashes, bounds, and pinned CPoD modes."""

import numpy as np
import pytest

from cpod_common.cpod_model import (ACCELERATE, ACTIVE, CONSTANT, DEACTIVE, DECELERATE, CpodConfig, CpodModel,
                                    EgoValueTable, ModelVehicle, PlanningContext, RouteTables, action_of)
from cpod_common.ego_agent import ego_allowed_speeds
from cpod_common.road_context import RoadContext

NORMAL = (0.0, 0.0, 1.0, 0.0)


@pytest.fixture(scope="module")
def setting(t_junction, tmp_path_factory):
    ctx = RoadContext.build(t_junction, cache_dir=tmp_path_factory.mktemp("ctx"))
    tables = RouteTables.build(t_junction.network, ctx.v_ref_route)
    route = t_junction.network.routes["minor_to_east"]
    allowed = ego_allowed_speeds(route, CpodConfig().comfort_decel, tables.v_ref.shape[1] * 0.5)
    return tables, allowed, route.length - 20.0


def make_model(setting, vehicles, iov=0, pinned=None, ego_s=90.0, ego_v=5.0, value_table=False):
    tables, allowed, goal = setting
    ids = tables.route_ids
    vs = tuple(ModelVehicle(vid, (ids.index(route),), (1.0,), (s,), v, belief, coop)
               for vid, route, s, v, belief, coop in vehicles)
    table = EgoValueTable.build(allowed, goal, CpodConfig(), 0.95, 20) if value_table else None
    ctx = PlanningContext(ids.index("minor_to_east"), ego_s, ego_v, goal, allowed, vs, iov, table)
    return CpodModel(ctx, tables, CpodConfig(), pinned_cpod=pinned)


def iov_speed_after(model, steps=6, n=400, seed=0):
    rng = np.random.default_rng(seed)
    states = model.initial_particles(n, rng)
    for _ in range(steps):
        states = model.step(states, action_of(DEACTIVE, CONSTANT), rng.random(n)).next_states
    return states[:, 3]  # the first vehicle's speed


def test_the_iov_gives_way_in_prediction_only_when_the_priority_vehicle_is_in_the_model(setting):
    iov = ("iov", "minor_to_east", 106.0, 4.5, NORMAL, False)
    hidden = ("hidden", "main_east", 125.0, 9.5, NORMAL, True)
    alone = iov_speed_after(make_model(setting, [iov]))
    with_hidden = iov_speed_after(make_model(setting, [iov, hidden]))
    assert np.mean(alone) > 3.0  # drives on through the turn at v_ref
    assert np.mean(with_hidden < 0.5) > 0.8  # stopped at the line for the main-road car in most scenarios


def test_a_cooperative_only_vehicle_is_observed_only_after_an_active_step(setting):
    m = make_model(setting, [("iov", "minor_to_east", 106.0, 4.5, NORMAL, False),
                             ("hidden", "main_east", 125.0, 9.5, (0.25, 0.25, 0.25, 0.25), True)])
    rng = np.random.default_rng(1)
    states = m.initial_particles(200, rng)
    u = rng.random(200)
    for _ in range(3):  # let the hidden car's intentions spread its speed
        states = m.step(states, action_of(DEACTIVE, CONSTANT), u).next_states
    off = m.step(states, action_of(DEACTIVE, CONSTANT), u)
    on = m.step(states, action_of(ACTIVE, CONSTANT), u)
    np.testing.assert_array_equal(off.next_states, on.next_states)  # ACTIVE changes what is seen, not the world
    # the hidden car's speed varies across scenarios, so ACTIVE splits the belief into more branches
    assert len(np.unique(on.obs_keys)) > len(np.unique(off.obs_keys))
    # and while DEACTIVE nothing about it reaches the observation
    faster = states.copy()
    faster[:, 2 + 4 + 1] += 3.0
    np.testing.assert_array_equal(m.step(faster, action_of(DEACTIVE, CONSTANT), u).obs_keys, off.obs_keys)


def test_closing_on_a_stopped_vehicle_is_a_terminal_crash_costlier_at_speed(setting):
    stopped = ("iov", "minor_to_east", 96.0, 0.0, (1.0, 0.0, 0.0, 0.0), False)
    m = make_model(setting, [stopped], ego_s=90.0, ego_v=5.0)
    states = m.initial_particles(10, np.random.default_rng(2))
    res = m.step(states, action_of(DEACTIVE, ACCELERATE), np.full(10, 0.5))
    assert res.terminal.all() and (res.rewards <= CpodConfig().r_crash).all()
    slow = m.step(states, action_of(DEACTIVE, DECELERATE), np.full(10, 0.5))
    assert slow.rewards.mean() > res.rewards.mean()  # braking into it costs less


def test_upper_bound_is_above_what_the_default_policy_earns(setting):
    m = make_model(setting, [("iov", "minor_to_east", 106.0, 4.5, NORMAL, False)], value_table=True)
    rng = np.random.default_rng(3)
    states = m.initial_particles(200, rng)
    ub = m.upper_bound(states)
    value, disc, alive = np.zeros(200), 1.0, np.ones(200, bool)
    groups = np.arange(200)
    for _ in range(20):
        acts = m.default_action(states, groups, np.full(200, 1 / 200))
        res = m.step_mixed(states, acts, rng.random(200))
        value += np.where(alive, disc * res.rewards, 0.0)
        alive &= ~res.terminal
        disc *= m.discount
        states = res.next_states
    assert (value <= ub + 1e-6).all()


def test_a_pinned_mode_offers_three_accelerations_and_keeps_its_cpod(setting):
    m = make_model(setting, [("iov", "minor_to_east", 106.0, 4.5, NORMAL, False)], pinned=ACTIVE)
    assert m.num_actions == 3
    assert m.full_action(DECELERATE) == (ACTIVE, DECELERATE)
    states = m.initial_particles(5, np.random.default_rng(4))
    r_on = m.step(states, CONSTANT, np.full(5, 0.3)).rewards
    r_off = make_model(setting, [("iov", "minor_to_east", 106.0, 4.5, NORMAL, False)]).step(
        states, action_of(DEACTIVE, CONSTANT), np.full(5, 0.3)).rewards
    np.testing.assert_allclose(r_on - r_off, CpodConfig().r_comm)  # NORMAL IOV, no TTC: only the cost


@pytest.mark.parametrize("twins", [False, True])
@pytest.mark.parametrize("pinned", [None, ACTIVE])
def test_the_compiled_rollout_equals_the_solvers_generic_rollout(setting, pinned, twins):
    """The model's one-call rollout (the solver's hook) must give the generic loop's values and first actions,
    observation splits and terminal stops included; also where the batch holds the same scenarios twice in
    other groups (as the ACTIVE and DEACTIVE children of one acceleration do), whose twins the kernel steps
    once for as long as their groups' votes agree."""
    from cpod_common.pomdp.despot import Despot, DespotConfig

    m = make_model(setting, [("iov", "minor_to_east", 100.0, 6.0, (0.25, 0.25, 0.25, 0.25), False),
                             ("hidden", "main_east", 110.0, 9.0, (0.25, 0.25, 0.25, 0.25), True)],
                   pinned=pinned, ego_s=92.0, ego_v=7.0)
    rng = np.random.default_rng(3)
    states = m.initial_particles(90, rng)
    solver = Despot(m, DespotConfig(num_scenarios=90, search_depth=20, max_policy_sim_len=8, max_trials=1, seed=5))
    solver.search_particles(states)  # sets up the scenario streams
    sid = np.arange(90)
    counts, starts = [30, 60], np.array([0, 30])
    if twins:
        states[:, 0] -= rng.uniform(0.0, 8.0, 90)  # egos at several gaps: their own votes differ
        states, sid = np.vstack([states, states]), np.concatenate([sid, sid])
        counts = counts + [1] * 90  # each twin alone: it follows its own vote, not its group's majority
        starts = np.concatenate([starts, np.arange(90, 180)])
    fused = solver._rollout(states, sid, counts, starts, 2)
    m.rollout = lambda *args: None  # the protocol's default: the solver rolls out step by step
    generic = solver._rollout(states, sid, counts, starts, 2)
    np.testing.assert_array_equal(fused[0], generic[0])
    np.testing.assert_array_equal(fused[1], generic[1])
    assert (fused[0] < -100).any() and (fused[0] > -100).any()  # some rollouts crash, some do not
    if twins:  # some twins part ways (their groups vote otherwise), some never do
        assert (fused[0][:90] != fused[0][90:]).any() and (fused[0][:90] == fused[0][90:]).any()


def test_a_decision_runs_the_one_compiled_version_that_warm_up_makes(setting):
    """Every kernel call goes through the model's C-contiguous conversions, so a search compiles nothing new:
    a second version compiled mid-run would stall the ego's first decision for seconds."""
    from cpod_common import cpod_kernels as kernels
    from cpod_common.pomdp.despot import Despot, DespotConfig

    kernels.warm_up()
    m = make_model(setting, [("iov", "minor_to_east", 100.0, 6.0, (0.25, 0.25, 0.25, 0.25), False),
                             ("hidden", "main_east", 110.0, 9.0, (0.25, 0.25, 0.25, 0.25), True)],
                   ego_s=92.0, ego_v=7.0, value_table=True)
    states = m.initial_particles(100, np.random.default_rng(4))
    Despot(m, DespotConfig(num_scenarios=100, search_depth=20, max_policy_sim_len=8, max_trials=10,
                           seed=2)).search_particles(states)
    for name in ("step_batch", "default_votes", "rollouts", "upper_bounds"):
        assert len(getattr(kernels, name).signatures) == 1, (name, getattr(kernels, name).signatures)


def test_the_rollout_driver_buys_the_map_only_when_it_pays_this_step(setting):
    """ACTIVE earns R_intention where the IOV is not NORMAL (and R_TTC when closing fast); the rollout driver
    pays R_comm for it only where its group's weighted mean gain is larger, and never in a pinned mode."""
    far = dict(ego_s=60.0, ego_v=5.0)
    groups, w = np.zeros(50, dtype=np.int64), np.full(50, 1 / 50)
    stopping = make_model(setting, [("iov", "minor_to_east", 100.0, 5.0, (1.0, 0.0, 0.0, 0.0), False)], **far)
    states = stopping.initial_particles(50, np.random.default_rng(5))
    assert (stopping.default_action(states, groups, w) >= 3).all()  # 3 * ACTIVE + a_acc
    normal = make_model(setting, [("iov", "minor_to_east", 100.0, 5.0, NORMAL, False)], **far)
    assert (normal.default_action(normal.initial_particles(50, np.random.default_rng(5)), groups, w) < 3).all()
    # a group where a third of the particles see a non-NORMAL IOV gains 1/3 < 0.5 = -R_comm: DEACTIVE
    mixed = make_model(setting, [("iov", "minor_to_east", 100.0, 5.0, (1 / 3, 0.0, 2 / 3, 0.0), False)], **far)
    s = mixed.initial_particles(300, np.random.default_rng(6))
    share = (s[:, 2 + 2] != 2).mean()
    votes = mixed.default_action(s, np.zeros(300, dtype=np.int64), np.full(300, 1 / 300))
    assert abs(share - 1 / 3) < 0.1 and (votes < 3).all()
    pinned = make_model(setting, [("iov", "minor_to_east", 100.0, 5.0, (1.0, 0.0, 0.0, 0.0), False)], pinned=DEACTIVE,
                        **far)
    assert (pinned.default_action(states, groups, w) < 3).all()
