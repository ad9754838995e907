"""The in-process, lockstep Simulation: the world and one agent per vehicle on the same ticks.

Each tick: the world hands every agent its SensorFrame, together with this tick's sensing map of every
vehicle the agent subscribed to while acting on the previous tick (the paper's delay-free link); the agents
act, all before any vehicle moves; then the world integrates one physics tick. The same agent classes run inside the Zenoh services, so a distributed lockstep
run and this Simulation make the same decisions for the same seed and budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

from ..wire.messages import Control, SensingMap, SensorFrame, encode
from .metrics import RunRecorder
from ..world.scenarios import Scenario, Trial
from ..wire.signing import signed_size
from .vehicle_agent import DriverAgent, VehicleAgent
from ..world.truth import World


@dataclass
class RunResult:
    scenario: str
    seed: int
    ticks: int
    collisions: list[tuple[int, str, str]]
    metrics: dict
    trajectory: list[dict] = field(default_factory=list)  # per tick: t, and (x, y, v) per vehicle
    late: list[tuple[int, str]] = field(default_factory=list)
    decisions: list = field(default_factory=list)  # the ego's Decision messages
    end_reason: str = ""  # collision, goal, resolved or time_limit (RunRecorder.end)

    def as_dict(self) -> dict:
        return {"scenario": self.scenario, "seed": self.seed, "ticks": self.ticks,
                "collisions": len(self.collisions), **self.metrics}


def default_agents(scenario: Scenario, trial: Trial) -> dict[str, VehicleAgent]:
    """Every vehicle, the ego included, on the driver model."""
    return {v.id: DriverAgent(v.id, scenario, trial.vehicles[v.id]) for v in scenario.vehicles}


def iov_of(scenario: Scenario) -> str | None:
    return next((v.id for v in scenario.vehicles if v.role == "iov"), None)


def hazards_of(scenario: Scenario) -> tuple[str, ...]:
    """The road users a run's hazard is chosen from: those marked ``hazard`` (by default the obstacles)."""
    return tuple(v.id for v in scenario.vehicles if v.hazard)


def recorder_for(scenario: Scenario, world: World) -> RunRecorder:
    """The RunRecorder of a run of ``scenario`` (both engines), started on ``world`` at tick 0."""
    ego, iov = scenario.ego.id, iov_of(scenario)
    recorder = RunRecorder(ego, iov, tuple(v.id for v in scenario.vehicles if v.role == "obstacle"), scenario.sim.dt,
                           hazards=hazards_of(scenario))
    recorder.start(world.states[iov].speed if iov is not None else None, world.s[ego])
    return recorder


class Simulation:
    """Lockstep simulation of one trial; deterministic under the trial seed."""

    def __init__(self, scenario: Scenario, seed: int, agents: Mapping[str, VehicleAgent] | None = None,
                 trial: Trial | None = None):
        """``trial`` overrides the situation drawn from ``seed`` (to force intentions in a study, say)."""
        self.scenario = scenario
        self.trial = trial if trial is not None else scenario.draw(seed)
        self.world = World(scenario, self.trial)
        self.agents = dict(agents) if agents is not None else default_agents(scenario, self.trial)
        missing = set(self.world.ids) - set(self.agents)
        if missing:
            raise ValueError(f"no agent for vehicle(s) {', '.join(sorted(missing))}")
        self.ego = scenario.ego.id
        self.iov = iov_of(scenario)
        ego_route = scenario.network.routes[scenario.ego.route]
        self.goal_s = ego_route.length - scenario.sim.goal_margin
        self.recorder = recorder_for(scenario, self.world)
        self.decisions: list = []  # the ego's Decision messages, one per decision tick

    def _connected(self, vid: str) -> bool:
        return self.scenario.vehicle(vid).connected

    def step(self) -> dict[str, Control]:
        """One tick: sense, act, exchange maps, integrate. Returns the controls applied."""
        w = self.world
        frames = w.sensor_frames()
        self.recorder.observe_maps(w.tick, {vid: f.map for vid, f in frames.items()})
        # a subscription made while acting on the previous tick receives this tick's maps (no link delay); a
        # connected vehicle sends its map every [v2v] map_period_s, the rate at which the ego reads it
        map_tick = w.tick % self.scenario.map_every == 0
        v2v = {vid: self._deliver(vid, frames) if map_tick else {} for vid in w.ids}
        controls = {vid: self.agents[vid].act(frames[vid], v2v[vid]) for vid in w.ids}
        decision = getattr(self.agents[self.ego], "last_decision", None)
        new_decision = decision is not None and decision.tick == w.tick
        if new_decision:
            self.decisions.append(decision)
        w.step(controls)
        clearance = w.clearance(self.ego, self.iov) if self.iov is not None else None
        self.recorder.observe(w.tick, clearance, controls[self.ego].acc,
                              (decision.a_acc, decision.a_cpod) if decision is not None else None,
                              new_decision, w.s[self.ego] >= self.goal_s, w.states[self.ego].speed,
                              w.states[self.iov].speed if self.iov is not None else None)
        self.recorder.observe_footprints(w.footprint_gaps(self.ego), w.s[self.ego], w.contacts)
        return controls

    def _deliver(self, vid: str, frames: dict[str, SensorFrame]) -> dict[str, SensingMap]:
        """This tick's maps of the vehicles ``vid`` subscribes to (link range applies); bytes are metered."""
        out = {}
        for src in self.agents[vid].v2v_sources():
            if src not in frames or not self._connected(src):
                continue
            a, b = self.world.states[vid], self.world.states[src]
            if math.hypot(a.x - b.x, a.y - b.y) > self.scenario.link.range_m:
                continue
            m = out[src] = frames[src].map
            # the services send the map in a signed envelope: meter its size (cpod_common.wire.signing)
            self.recorder.v2v_bytes += signed_size(len(encode(m)), m.sender, m.seq, m.t)
        return out

    def end_reason(self) -> str | None:
        """Why the run ends now (``RunRecorder.end``), or None while it goes on."""
        return self.recorder.end(self.world, self.goal_s, self.scenario.sim.resolve_standstill)

    def done(self) -> bool:
        return self.end_reason() is not None

    def run(self, on_tick: Callable[["Simulation", dict[str, Control]], None] | None = None) -> RunResult:
        traj = []
        while not self.done():
            controls = self.step()
            traj.append({"t": self.world.t, **{vid: (st.x, st.y, st.speed) for vid, st in self.world.states.items()}})
            if on_tick is not None:
                on_tick(self, controls)
        return RunResult(self.scenario.name, self.trial.seed, self.world.tick, list(self.world.collisions),
                         self.recorder.summary(len(self.world.collisions)), traj, list(self.world.late),
                         list(self.decisions), self.end_reason())
