"""The ego's decision making in the in-process world (fixed seeds, a trial-count budget): paper §V behaviour."""

import dataclasses

import numpy as np
import pytest

from cpod_common.world import scenarios
from cpod_common.planning.cpod_model import ACTIVE, DEACTIVE, CpodModel
from cpod_common.planning.ego_agent import EgoAgent
from cpod_common.planning.planner_config import PlannerConfig
from cpod_common.planning.pomdp.despot import Despot, DespotConfig
from cpod_common.world.intention import Intention
from cpod_common.planning.road_context import RoadContext
from cpod_common.runner.simulation import Simulation, default_agents

STEADY = """
name = "steady_following"
[sim]
max_time_s = 15.0
[[lanes]]
id = "road"
points = [[0.0, 0.0], [400.0, 0.0]]
speed_limit_mps = 10.0
[[routes]]
id = "road"
lanes = ["road"]
[[vehicles]]
id = "ego"
role = "ego"
route = "road"
connected = true
start = { s_m = 20.0 }
speed_mps = 9.0
[[vehicles]]
id = "iov"
role = "iov"
route = "road"
connected = true
start = { ahead_of = "ego", gap_m = 20.0 }
speed_mps = 9.5
intention = { NORMAL = 1.0 }
"""


def run(scenario, seed, mode, ctx=None, occlusion=None):
    trial = scenario.draw(seed)
    agents = default_agents(scenario, trial)
    planner = PlannerConfig.from_table(scenario.planner)
    if occlusion is not None:
        planner = dataclasses.replace(planner, occlusion=occlusion)
    agents["ego"] = EgoAgent(scenario, trial.vehicles["ego"], mode=mode, seed=seed, road_context=ctx, planner=planner)
    return Simulation(scenario, seed, agents=agents, trial=trial).run()


@pytest.fixture(scope="module")
def tj_ctx(t_junction, tmp_path_factory):
    return RoadContext.build(t_junction, cache_dir=tmp_path_factory.mktemp("ctx"))


@pytest.fixture(scope="module")
def tj_paper_runs(t_junction, tj_ctx):
    return {mode: run(t_junction, 0, mode, tj_ctx, occlusion="paper") for mode in ("cpod", "cpwo")}


def test_t_junction_paper_cpod_activates_after_the_iov_slows(tj_paper_runs):
    """The paper's model (occlusion "paper"): the decision to share comes from R_intention and R_TTC."""
    cpod, cpwo = tj_paper_runs["cpod"], tj_paper_runs["cpwo"]
    assert cpod.collisions == [] and cpwo.collisions == []
    decisions = cpod.decisions
    first = next(i for i, d in enumerate(decisions) if d.a_cpod == "ACTIVE")
    normal = [d.beliefs["iov"][Intention.NORMAL] for d in decisions]
    assert first > 0 and decisions[0].a_cpod == "DEACTIVE"
    # ACTIVE came once the IOV slowed: its NORMAL belief had dropped from where it stood while it drove on
    assert normal[first] < max(normal[:first]) - 0.1
    # through the IOV's map the hidden vehicle enters the ego's beliefs only once ACTIVE
    assert all("hidden" not in d.beliefs for d in decisions[:first + 1])
    assert any("hidden" in d.beliefs for d in decisions[first + 1:])
    assert 0.0 < cpod.metrics["active_share"] < 1.0 and cpod.metrics["v2v_bytes"] > 0
    assert cpwo.metrics["v2v_bytes"] == 0 and all(d.a_cpod == "DEACTIVE" for d in cpwo.decisions)


def test_single_lane_sudden_stop_paper_cpod_activates_and_stops_without_collision(single_lane):
    result = run(single_lane, 0, "cpod", occlusion="paper")
    assert result.collisions == []
    assert any(d.a_cpod == "ACTIVE" for d in result.decisions)
    assert min(tick["ego"][2] for tick in result.trajectory) < 0.5  # (nearly) stood behind the stopped IOV
    assert result.end_reason == "goal" and result.metrics["moc_m"] > 0.5  # then followed it to the goal


def test_single_lane_sudden_stop_default_cpod_stops_without_collision(single_lane):
    """The default model (occlusion "hypotheses", chosen on the development seeds) on the same trial."""
    assert PlannerConfig.from_table(single_lane.planner).occlusion == "hypotheses"
    result = run(single_lane, 0, "cpod")
    assert result.collisions == []
    assert min(tick["ego"][2] for tick in result.trajectory) < 0.5
    assert result.end_reason == "goal" and result.metrics["moc_m"] > 0.5


def test_steady_following_stays_deactive(tmp_path):
    path = tmp_path / "steady_following.toml"
    path.write_text(STEADY)
    result = run(scenarios.load(path), 0, "cpod")
    share = np.mean([d.a_cpod == "DEACTIVE" for d in result.decisions])
    assert result.collisions == [] and share >= 0.8, share


def short(scenario, seconds):
    return dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim, max_time=seconds))


def test_same_seed_and_trial_budget_give_identical_decisions(t_junction, tj_ctx):
    sc = short(t_junction, 3.0)
    a, b = run(sc, 5, "cpod", tj_ctx), run(sc, 5, "cpod", tj_ctx)
    strip = lambda ds: [dataclasses.replace(d, planner=dataclasses.replace(d.planner, time_s=0.0)) for d in ds]
    assert strip(a.decisions) == strip(b.decisions) and a.trajectory == b.trajectory
    c = run(sc, 6, "cpod", tj_ctx)
    assert c.trajectory != a.trajectory


def test_resampled_candidates_decide_the_same_for_the_same_seed_and_differ_from_the_weighed_draws(single_lane):
    sc = short(single_lane, 9.0)  # the front vehicle stops at 4-7 s: the IOV brakes before the end
    ctx = RoadContext.build(single_lane)
    strip = lambda ds: [dataclasses.replace(d, planner=dataclasses.replace(d.planner, time_s=0.0)) for d in ds]
    m4 = dataclasses.replace(sc, planner={"candidates_per_scenario": 4})
    a, b = run(m4, 1, "cpod", ctx), run(m4, 1, "cpod", ctx)
    assert strip(a.decisions) == strip(b.decisions) and a.trajectory == b.trajectory
    weighed = run(dataclasses.replace(sc, planner={"candidates_per_scenario": 1}), 1, "cpod", ctx)
    assert [d.planner.lower for d in weighed.decisions] != [d.planner.lower for d in a.decisions]


def test_candidates_per_scenario_below_one_is_refused():
    with pytest.raises(ValueError, match="planner.candidates_per_scenario: expected at least 1, got 0"):
        PlannerConfig.from_table({"candidates_per_scenario": 0})


def test_cpw_is_always_active_and_the_rule_follows_the_iov(t_junction, tj_ctx):
    sc = short(t_junction, 4.0)
    cpw = run(sc, 0, "cpw", tj_ctx)
    assert all(d.a_cpod == "ACTIVE" for d in cpw.decisions)
    rule = run(sc, 0, "rule", tj_ctx)
    normal = [d.beliefs["iov"][Intention.NORMAL] for d in rule.decisions]
    for d, n in zip(rule.decisions, normal):
        if n < 0.5:
            assert d.a_cpod == "ACTIVE"
    assert rule.decisions[0].a_cpod == "DEACTIVE"  # NORMAL-looking and not yet seen slowing


def test_bad_mode_is_refused(t_junction, tj_ctx):
    with pytest.raises(ValueError, match="unknown mode 'sometimes'"):
        EgoAgent(t_junction, t_junction.draw(0).vehicles["ego"], mode="sometimes", road_context=tj_ctx)


class CapturingEgo(EgoAgent):
    """The ego, keeping every decision's planning context (the extended map and beliefs, as the model sees them)."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.captured = []

    def _context(self, frame, objects, own_ids):
        ctx = super()._context(frame, objects, own_ids)
        self.captured.append((frame.tick, ctx))
        return ctx


def pinned_action(ego: EgoAgent, ctx, cpod: int, tick: int):
    model = CpodModel(ctx, ego.tables, ego.cfg.model, ego.cfg.discount, pinned_cpod=cpod)
    rng = np.random.default_rng([ego.seed, 2, tick])
    particles = model.initial_particles(ego.cfg.num_scenarios, rng)
    result = Despot(model, DespotConfig(num_scenarios=ego.cfg.num_scenarios, search_depth=ego.cfg.search_depth,
                                        max_trials=ego.cfg.max_trials, max_policy_sim_len=ego.cfg.rollout_depth,
                                        seed=int(rng.integers(2**31)))).search_particles(particles)
    return model.full_action(result.action)[1], result.root_value


@pytest.mark.parametrize("name", ["t_junction", "single_lane"])
def test_never_and_always_sharing_plan_the_acceleration_with_one_objective(name, tj_ctx):
    """Given the same extended map and beliefs (decisions captured from an always-sharing run, so that the IOV's
    map is in them), pinning ACTIVE or pinning DEACTIVE gives the same a_acc and the same root value: the modes
    differ only in what they know. (A vehicle that only the IOV sees is observed in the tree only after an
    ACTIVE step: that is information, so here every vehicle counts as seen.)"""
    scenario = short(scenarios.load(name), 10.0)
    trial = scenario.draw(3)
    agents = default_agents(scenario, trial)
    ego = agents["ego"] = CapturingEgo(scenario, trial.vehicles["ego"], mode="cpw", seed=3,
                                       road_context=tj_ctx if name == "t_junction" else None)
    Simulation(scenario, 3, agents=agents, trial=trial).run()
    captured = ego.captured[::2]
    assert len(captured) >= 10 and any(len(ctx.vehicles) >= 2 for _, ctx in captured)
    for tick, ctx in captured:
        seen = dataclasses.replace(ctx, vehicles=tuple(dataclasses.replace(v, cooperative_only=False)
                                                       for v in ctx.vehicles))
        assert pinned_action(ego, seen, ACTIVE, tick) == pinned_action(ego, seen, DEACTIVE, tick), tick


def test_hypotheses_plan_with_the_trackers_switching_unless_the_scenario_sets_its_own(single_lane):
    trial = single_lane.draw(0)
    ctx = RoadContext.build(single_lane)
    spec = trial.vehicles["ego"]
    plain = dataclasses.replace(single_lane, planner={})
    default = EgoAgent(plain, spec, mode="cpod", seed=0, road_context=ctx)
    assert default.cfg.occlusion == "hypotheses"
    assert default.cfg.model.intention_switch == default.cfg.belief.switch_prob > 0
    for value in (0.0, 0.07):
        own = dataclasses.replace(single_lane, planner={"model": {"intention_switch": value}})
        assert EgoAgent(own, spec, mode="cpod", seed=0, road_context=ctx).cfg.model.intention_switch == value
        # the paper's model keeps every intention constant while planning, whatever the scenario sets
        paper = dataclasses.replace(single_lane, planner={"occlusion": "paper", "model": {"intention_switch": value}})
        assert EgoAgent(paper, spec, mode="cpod", seed=0, road_context=ctx).cfg.model.intention_switch == 0.0
