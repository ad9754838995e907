"""The ego's fixed policies of ``a_cpod``: ``periodic`` (ACTIVE on every n-th decision, bytes only then) and the
``rule``'s two settings (``[planner] rule_normal_below``, ``rule_slowing_mps``), on short runs of the shipped
scenarios at a small planner budget (3 DESPOT trials, 20 scenarios)."""

import dataclasses

import pytest

from cpod_common.planning.cpod_model import ACTIVE
from cpod_common.planning.ego_agent import EgoAgent
from cpod_common.planning.planner_config import PlannerConfig
from cpod_common.runner.simulation import Simulation, default_agents

SMALL = {"max_trials": 3, "num_scenarios": 20}


def small(scenario, seconds: float, **planner):
    """The scenario cut to ``seconds``, at the small budget and with ``planner`` over its [planner] table."""
    return dataclasses.replace(scenario, sim=dataclasses.replace(scenario.sim, max_time=seconds),
                               planner={**scenario.planner, **SMALL, **planner})


class WatchedEgo(EgoAgent):
    """The ego, keeping per decision the IOV's id and the speed it was seen at (None: not seen) as the pin
    read them, and what the pin returned."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.pins = []

    def _pinned_cpod(self, objects):
        seen = next((o.speed for o in objects if o.id == self.iov), None) if self.iov is not None else None
        pin = super()._pinned_cpod(objects)
        self.pins.append((self.iov, seen, pin))
        return pin


def run(scenario, mode: str, seed: int = 0):
    """(the Simulation's result, the ego, the V2V bytes metered at each tick) of one trial."""
    trial = scenario.draw(seed)
    agents = default_agents(scenario, trial)
    ego = agents["ego"] = WatchedEgo(scenario, trial.vehicles["ego"], mode=mode, seed=seed)
    sim = Simulation(scenario, seed, agents=agents, trial=trial)
    per_tick, before = [], 0
    while not sim.done():
        sim.step()
        per_tick.append(sim.recorder.v2v_bytes - before)
        before = sim.recorder.v2v_bytes
    return sim, ego, per_tick


@pytest.fixture(scope="module")
def periodic_run(t_junction):
    return run(small(t_junction, 6.0, periodic_every=3), "periodic")


def test_periodic_is_active_exactly_on_every_nth_decision(periodic_run):
    sim, ego, _ = periodic_run
    decisions = sim.decisions
    assert len(decisions) == 12  # 6 s at one decision every 0.5 s (ticks 0, 5, ..., 55)
    assert [d.a_cpod for d in decisions] == ["ACTIVE" if k % 3 == 0 else "DEACTIVE" for k in range(12)]
    assert [pin for _, _, pin in ego.pins] == [ACTIVE if k % 3 == 0 else 0 for k in range(12)]


def test_periodic_receives_bytes_only_after_an_active_decision(periodic_run):
    sim, _, per_tick = periodic_run
    every = round(sim.scenario.sim.decision_period / sim.scenario.sim.dt)
    # the map of tick t comes to the ego iff it subscribed while acting on tick t-1: under the decision of tick
    # every * ((t-1) // every)
    governing = [sim.decisions[(t - 1) // every].a_cpod if t > 0 else "DEACTIVE" for t in range(len(per_tick))]
    assert all(b == 0 for b, a in zip(per_tick, governing) if a == "DEACTIVE")
    for k in range(0, len(sim.decisions), 3):  # every ACTIVE period brought a map (one every map_period_s)
        assert any(per_tick[t] > 0 for t in range(k * every + 1, min((k + 1) * every + 1, len(per_tick)))), k
    assert sim.recorder.v2v_bytes == sum(per_tick) > 0


def test_periodic_every_decision_is_cpw(t_junction):
    """n = 1: ACTIVE at every decision, so the trial is cpw's, decision for decision."""
    periodic, _, periodic_bytes = run(small(t_junction, 4.0, periodic_every=1), "periodic", seed=2)
    cpw, _, cpw_bytes = run(small(t_junction, 4.0), "cpw", seed=2)
    strip = lambda ds: [dataclasses.replace(d, planner=dataclasses.replace(d.planner, time_s=0.0)) for d in ds]
    assert strip(periodic.decisions) == strip(cpw.decisions) and periodic_bytes == cpw_bytes
    assert periodic.world.states == cpw.world.states


def test_rule_with_threshold_one_is_active_whenever_the_iov_is_seen(t_junction):
    sim, ego, _ = run(small(t_junction, 5.0, rule_normal_below=1.0), "rule")
    seen = [(iov, speed, pin) for iov, speed, pin in ego.pins if speed is not None]
    assert len(seen) == len(ego.pins) == 10  # the IOV is in sight from the start
    assert all(pin == ACTIVE for _, _, pin in seen)
    default, default_ego, _ = run(small(t_junction, 5.0), "rule")
    assert default_ego.pins[0][2] != ACTIVE  # at the default 0.5 the first decision (nothing slowed yet) is not


def test_rule_with_threshold_zero_is_active_only_while_the_iov_slows(single_lane):
    """The single lane's IOV brakes for a stopping front vehicle: ACTIVE exactly at the decisions where its
    seen speed fell by more than rule_slowing_mps since the last one."""
    scenario = small(single_lane, 9.0, rule_normal_below=0.0, rule_slowing_mps=0.4)
    _, ego, _ = run(scenario, "rule", seed=1)
    slowed = [prev is not None and now is not None and now < prev - 0.4
              for (_, prev, _), (_, now, _) in zip([(None, None, None)] + ego.pins[:-1], ego.pins)]
    assert [pin == ACTIVE for _, _, pin in ego.pins] == slowed
    assert 0 < sum(slowed) < len(slowed)
    _, never, _ = run(small(single_lane, 9.0, rule_normal_below=0.0, rule_slowing_mps=50.0), "rule", seed=1)
    assert all(pin != ACTIVE for _, _, pin in never.pins)


@pytest.mark.parametrize("table, says", [
    ({"rule_normal_below": 1.5}, "planner.rule_normal_below: expected a belief within [0, 1], got 1.5"),
    ({"rule_normal_below": -0.1}, "planner.rule_normal_below: expected a belief within [0, 1], got -0.1"),
    ({"rule_slowing_mps": -0.25}, "planner.rule_slowing_mps: expected a speed drop of at least 0 m/s, got -0.25"),
    ({"periodic_every": 0}, "planner.periodic_every: expected a whole number of decisions, at least 1, got 0"),
    ({"periodic_every": 2.5}, "planner.periodic_every: expected a whole number of decisions, at least 1, got 2.5"),
    ({"periodic_every": "4"}, "planner.periodic_every: expected a number, got '4'"),
])
def test_bad_policy_settings_are_refused(table, says):
    with pytest.raises(ValueError) as e:
        PlannerConfig.from_table(table)
    assert str(e.value) == says


def test_the_policy_settings_default_to_the_rule_of_the_paper_comparison():
    cfg = PlannerConfig.from_table({})
    assert (cfg.rule_normal_below, cfg.rule_slowing_mps, cfg.periodic_every) == (0.5, 0.25, 4)
    assert PlannerConfig.from_table({"periodic_every": 8.0}).periodic_every == 8
