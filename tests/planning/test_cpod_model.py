"""The CPoD POMDP on the solver's batch protocol: dependencies only among modelled vehicles, observations
that ACTIVE buys, crashes, bounds, pinned CPoD modes, and CPoD reward terms that cannot be farmed."""

import numpy as np
import pytest

from cpod_common.planning.cpod_model import (ACCELERATE, ACTIVE, CONSTANT, DEACTIVE, DECELERATE, CpodConfig, CpodModel,
                                    EGO_COLS, VEH_COLS, EgoValueTable, ModelVehicle, PlanningContext, RouteTables,
                                    action_of)
from cpod_common.planning.ego_agent import ego_allowed_speeds
from cpod_common.planning.road_context import RoadContext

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
    faster[:, EGO_COLS + VEH_COLS + 1] += 3.0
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


def test_a_pinned_mode_offers_three_accelerations_and_plans_with_no_cpod_term(setting):
    iov = ("iov", "minor_to_east", 100.0, 4.5, (0.7, 0.3, 0.0, 0.0), False)  # likely STOPPING: R_intention's case
    on = make_model(setting, [iov], pinned=ACTIVE, ego_s=90.0, ego_v=8.0)  # closing fast: R_TTC's case
    off = make_model(setting, [iov], pinned=DEACTIVE, ego_s=90.0, ego_v=8.0)
    assert on.num_actions == 3 and on.full_action(DECELERATE) == (ACTIVE, DECELERATE)
    assert on.decision_reward() is None and off.decision_reward() is None
    states = on.initial_particles(40, np.random.default_rng(4))
    u = np.random.default_rng(5).random(40)
    for acc in (ACCELERATE, DECELERATE, CONSTANT):  # not even R_comm: the same objective as never sharing
        np.testing.assert_array_equal(on.step(states, acc, u).rewards, off.step(states, acc, u).rewards)
    np.testing.assert_array_equal(on.upper_bound(states), off.upper_bound(states))


def test_in_the_horizon_active_costs_r_comm_alone_in_every_state(setting):
    """R_intention and R_TTC would pay ACTIVE for being close behind a braking, non-NORMAL IOV; in the horizon
    ACTIVE instead changes a step's reward by R_comm exactly, whatever the state, so no state of the horizon is
    worth more for a CPoD reason (and no acceleration is steered by one)."""
    rng = np.random.default_rng(6)
    for ego_s, ego_v, iov_v, belief in ((90.0, 8.0, 2.0, (0.7, 0.3, 0.0, 0.0)), (60.0, 5.0, 5.0, NORMAL),
                                        (95.0, 6.0, 0.0, (1.0, 0.0, 0.0, 0.0))):
        m = make_model(setting, [("iov", "minor_to_east", 102.0, iov_v, belief, False),
                                 ("hidden", "main_east", 130.0, 9.5, (0.25, 0.25, 0.25, 0.25), True)],
                       ego_s=ego_s, ego_v=ego_v)
        states = m.initial_particles(60, rng)
        u = rng.random(60)
        for acc in (ACCELERATE, DECELERATE, CONSTANT):
            on, off = m.step(states, action_of(ACTIVE, acc), u), m.step(states, action_of(DEACTIVE, acc), u)
            np.testing.assert_array_equal(on.terminal, off.terminal)
            live = ~on.terminal | (on.rewards > CpodConfig().r_crash * 0.5)  # a crash's cost replaces the step's
            np.testing.assert_allclose((on.rewards - off.rewards)[live], CpodConfig().r_comm)


def test_the_weights_of_r_intention_and_r_ttc_change_nothing_but_the_decision_taken_now(setting):
    from dataclasses import replace

    from cpod_common.planning.pomdp.despot import Despot, DespotConfig, tree_signature

    vehicles = [("iov", "minor_to_east", 100.0, 3.0, (0.4, 0.3, 0.3, 0.0), False),
                ("hidden", "main_east", 130.0, 9.5, (0.25, 0.25, 0.25, 0.25), True)]
    base = make_model(setting, vehicles, ego_s=88.0, ego_v=6.0, value_table=True)
    heavy = make_model(setting, vehicles, ego_s=88.0, ego_v=6.0, value_table=True)
    heavy.cfg = replace(heavy.cfg, r_intention=7.0, r_ttc=5.0)
    states = base.initial_particles(80, np.random.default_rng(7))
    u = np.random.default_rng(8).random(80)
    for a in range(6):
        np.testing.assert_array_equal(base.step(states, a, u).rewards, heavy.step(states, a, u).rewards)
    np.testing.assert_array_equal(base.upper_bound(states), heavy.upper_bound(states))
    groups, w = np.arange(80), np.full(80, 1 / 80)
    np.testing.assert_array_equal(base.rollout(states, groups, w, np.random.default_rng(9).random((12, 80)))[0],
                                  heavy.rollout(states, groups, w, np.random.default_rng(9).random((12, 80)))[0])
    # the decision's own reward: on the current belief, the same for the three accelerations, ACTIVE only
    now, now_heavy = base.decision_reward(), heavy.decision_reward()
    assert (now[:3] == 0).all() and (now_heavy[:3] == 0).all()
    assert len(set(now[3:])) == 1 and len(set(now_heavy[3:])) == 1
    assert now[3] == pytest.approx(1.0 * (1 - 0.3) + 1.0)  # not NORMAL with 0.7; closing at 3 m/s from ~7.5 m
    assert now_heavy[3] == pytest.approx(7.0 * 0.7 + 5.0)
    # and a pinned search is the same tree whatever they weigh
    pinned = [make_model(setting, vehicles, pinned=ACTIVE, ego_s=88.0, ego_v=6.0, value_table=True) for _ in range(2)]
    pinned[1].cfg = replace(pinned[1].cfg, r_intention=7.0, r_ttc=5.0)
    trees = []
    for m in pinned:
        solver = Despot(m, DespotConfig(num_scenarios=80, search_depth=20, max_trials=30, seed=3))
        result = solver.search_particles(m.initial_particles(80, np.random.default_rng(7)))
        trees.append((result.action, tree_signature(solver.root)))
    assert trees[0] == trees[1]


def test_the_decision_reward_is_scored_on_the_current_belief(setting):
    sure_normal = make_model(setting, [("iov", "minor_to_east", 110.0, 5.0, NORMAL, False)], ego_s=80.0, ego_v=5.0)
    assert (sure_normal.decision_reward() == 0).all()  # a NORMAL IOV far ahead, not closing: nothing to gain now
    unsure = make_model(setting, [("iov", "minor_to_east", 110.0, 5.0, (0.1, 0.2, 0.6, 0.1), False)],
                        ego_s=80.0, ego_v=5.0)
    np.testing.assert_allclose(unsure.decision_reward(), [0, 0, 0, 0.4, 0.4, 0.4])
    closing = make_model(setting, [("iov", "minor_to_east", 100.0, 1.0, NORMAL, False)], ego_s=88.0, ego_v=6.0)
    np.testing.assert_allclose(closing.decision_reward(), [0, 0, 0, 1.0, 1.0, 1.0])  # 7.5 m at 5 m/s: 1.5 s
    assert make_model(setting, [("iov", "minor_to_east", 100.0, 1.0, NORMAL, False)], iov=None).decision_reward() is None


@pytest.mark.parametrize("twins", [False, True])
@pytest.mark.parametrize("pinned", [None, ACTIVE])
def test_the_compiled_rollout_equals_the_solvers_generic_rollout(setting, pinned, twins):
    """The model's one-call rollout (the solver's hook) must give the generic loop's values and first actions,
    observation splits and terminal stops included; also where the batch holds the same scenarios twice in
    other groups (as the ACTIVE and DEACTIVE children of one acceleration do), whose twins the kernel steps
    once for as long as their groups' votes agree."""
    from cpod_common.planning.pomdp.despot import Despot, DespotConfig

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
    from cpod_common.planning import cpod_kernels as kernels
    from cpod_common.planning.pomdp.despot import Despot, DespotConfig

    kernels.warm_up()
    m = make_model(setting, [("iov", "minor_to_east", 100.0, 6.0, (0.25, 0.25, 0.25, 0.25), False),
                             ("hidden", "main_east", 110.0, 9.0, (0.25, 0.25, 0.25, 0.25), True)],
                   ego_s=92.0, ego_v=7.0, value_table=True)
    states = m.initial_particles(100, np.random.default_rng(4))
    Despot(m, DespotConfig(num_scenarios=100, search_depth=20, max_policy_sim_len=8, max_trials=10,
                           seed=2)).search_particles(states)
    for name in ("step_batch", "default_votes", "rollouts", "upper_bounds"):
        assert len(getattr(kernels, name).signatures) == 1, (name, getattr(kernels, name).signatures)


def test_the_rollout_driver_never_buys_the_map(setting):
    """In the horizon ACTIVE costs R_comm and earns only what the search makes of what it shows, so the default
    policy (a lower bound) stays DEACTIVE, even behind a stopping IOV."""
    groups, w = np.zeros(50, dtype=np.int64), np.full(50, 1 / 50)
    stopping = make_model(setting, [("iov", "minor_to_east", 100.0, 5.0, (1.0, 0.0, 0.0, 0.0), False)],
                          ego_s=90.0, ego_v=7.0)
    states = stopping.initial_particles(50, np.random.default_rng(5))
    assert (stopping.default_action(states, groups, w) < 3).all()  # 3 * DEACTIVE + a_acc


@pytest.mark.parametrize("switch", [0.0, 0.2])
def test_a_vehicle_changes_its_intention_only_at_the_configured_rate(setting, switch):
    """The paper's vehicles keep their intention while planning; "hypotheses" plans with the tracker's
    switching, and a switch always lands on another of the three intentions."""
    from dataclasses import replace
    iov = ("iov", "minor_to_east", 110.0, 5.0, NORMAL, True)
    base = make_model(setting, [iov])
    model = CpodModel(base.ctx, base.tables, replace(CpodConfig(), intention_switch=switch))
    rng = np.random.default_rng(3)
    n = 4000
    before = model.initial_particles(n, rng)
    after = model.step(before, action_of(DEACTIVE, CONSTANT), rng.random(n)).next_states
    changed = after[:, EGO_COLS + 2] != before[:, EGO_COLS + 2]
    assert set(np.unique(after[:, EGO_COLS + 2])) <= {0.0, 1.0, 2.0, 3.0}
    assert abs(changed.mean() - switch) < 0.03


def _iov_alone(setting, braking, hold, n=2000, steps=6, v=9.0, spread=0.0):
    """The IOV's speeds and braking columns after ``steps`` steps when it was seen braking at ``braking`` [m/s²]."""
    from dataclasses import replace
    base = make_model(setting, [("iov", "minor_to_east", 40.0, v, NORMAL, False)], ego_s=20.0, ego_v=v)
    vehicle = replace(base.ctx.vehicles[0], braking=braking)
    ctx = replace(base.ctx, vehicles=(vehicle,))
    model = CpodModel(ctx, base.tables, replace(CpodConfig(), brake_hold_s=hold, brake_spread=spread))
    rng = np.random.default_rng(7)
    states = model.initial_particles(n, rng)
    for _ in range(steps):
        states = model.step(states, action_of(DEACTIVE, CONSTANT), rng.random(n)).next_states
    return states[:, EGO_COLS + 1], states[:, EGO_COLS + 4]


def test_a_vehicle_seen_braking_goes_on_braking_for_as_long_as_the_model_holds_it(setting):
    """Issue 25: the obstacle state carries the observed braking; a NORMAL IOV no longer speeds up again."""
    free, _ = _iov_alone(setting, 0.0, float("inf"))
    held, column = _iov_alone(setting, -2.0, float("inf"))
    assert np.mean(free) > 5.0  # a NORMAL IOV on a minor road heads for its limit: it does not slow by itself
    assert np.mean(held) < 9.0 - 2.0 * 3.0 + 0.5  # 3 s at -2
    assert (column == -2.0).all()  # never released
    _, spread = _iov_alone(setting, -2.0, float("inf"), spread=0.65, steps=0)
    assert spread.std() == pytest.approx(0.65, rel=0.1) and spread.max() <= 0.0 and spread.min() >= -4.0
    released, column = _iov_alone(setting, -2.0, 1.0)
    assert 0.9 < np.mean(column == 0) < 1.0  # a mean hold of 1 s: most released within 3 s, not all
    assert np.mean(free) > np.mean(released) > np.mean(held)
    off, _ = _iov_alone(setting, -2.0, 0.0)  # brake_hold_s = 0: the prediction without it
    np.testing.assert_array_equal(off, free)


def test_the_rollout_driver_stops_behind_a_leader_that_goes_on_braking(setting):
    """A car-following lower bound: behind a leader that brakes to a stop, the default policy brakes in time and
    never closes under the crash margin; behind a steady one it keeps its speed."""
    from dataclasses import replace
    groups, w = np.zeros(1, dtype=np.int64), np.ones(1)
    for braking in (0.0, -3.0):
        base = make_model(setting, [("iov", "minor_to_east", 47.0, 5.0, NORMAL, False)], ego_s=25.0, ego_v=5.0)
        ctx = replace(base.ctx, vehicles=(replace(base.ctx.vehicles[0], braking=braking),))
        model = CpodModel(ctx, base.tables, replace(CpodConfig(), brake_spread=0.0, accel_noise=0.0))
        states = model.initial_particles(1, np.random.default_rng(0))
        gaps, actions = [], []
        for _ in range(12):
            a = int(model.default_action(states, groups, w)[0])
            actions.append(a)
            res = model.step(states, a, np.full(1, 0.5))
            states = res.next_states
            gaps.append(states[0, EGO_COLS] - states[0, 0] - CpodConfig().ego_length)
            assert not res.terminal[0] or states[0, 0] >= model.ctx.goal_s
        if braking == 0.0:
            assert DECELERATE not in actions[:4] and min(gaps) > 10.0
        else:
            assert DECELERATE in actions and min(gaps) > CpodConfig().crash_margin


def test_a_vehicle_that_took_the_other_branch_of_a_diverge_is_no_longer_ahead_of_the_ego():
    """Two routes share a lane, then part: where their lanes part the model keeps them as leader and follower (no
    conflict zone), and past that stretch a car stopped on the other branch is not in the ego's way."""
    from cpod_common.world.roads import Lane, Polyline, RoadNetwork

    lanes = [Lane("a", Polyline([[0.0, 0.0], [60.0, 0.0]]), 10.0), Lane("b", Polyline([[60.0, 0.0], [200.0, 0.0]]), 10.0),
             Lane("exit", Polyline([[60.0, 0.0], [200.0, -50.0]]), 10.0)]
    net = RoadNetwork.build(lanes, {"straight": ["a", "b"], "out": ["a", "exit"]}, [])
    assert len(net.conflicts) == 1  # the stretch where the lanes are still within a lane width
    zone = net.conflicts[0]
    tables = RouteTables.build(net, lambda r, s: np.full_like(np.asarray(s, dtype=float), 10.0))
    ids = tables.route_ids
    p, q = ids.index("straight"), ids.index("out")
    assert tables.zones == {} and tables.shared_end_q[p, q] == pytest.approx(zone.on("out")[1])
    allowed = np.full(tables.v_ref.shape[1], 10.0)
    end = zone.on("out")[1]

    def crash_now(other_s):
        veh = ModelVehicle("iov", (q,), (1.0,), (other_s,), 0.0, NORMAL, False)
        ctx = PlanningContext(p, end - 5.0, 8.0, 180.0, allowed, (veh,), 0)
        model = CpodModel(ctx, tables, CpodConfig())
        states = model.initial_particles(1, np.random.default_rng(0))
        return bool(model.step(states, action_of(DEACTIVE, CONSTANT), np.full(1, 0.5)).terminal[0])

    assert crash_now(end - 1.0)  # still where the lanes part: right ahead of the ego (gap under the margin)
    assert not crash_now(end + 1.0) and not crash_now(end + 4.0)
