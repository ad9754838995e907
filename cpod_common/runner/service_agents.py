"""The one factory that gives each vehicle its agent, in the services and in ``cpod run --in-process`` alike.

``make_agent(scenario, trial, vehicle_id, mode, seed)``:
- an obstacle vehicle (the IOV included) runs :class:`~cpod_common.runner.vehicle_agent.DriverAgent`;
- the ego runs :class:`~cpod_common.planning.ego_agent.EgoAgent` in modes ``cpod``, ``cpwo``, ``cpw``, ``rule`` and
  ``periodic``;
- ``driver`` puts the ego on the driver model (no V2V);
- ``probe-always`` and ``probe-schedule`` put the ego on the driver model *with* V2V: it subscribes to the
  IOV always, or in one decision period out of three, merges the IOV's map into its own perception, and
  publishes a Decision every period. They exercise the link and its metering before the planner is there.
"""

from __future__ import annotations

from typing import Mapping

from ..wire.messages import Control, Decision, PlannerStats, SensingMap, SensorFrame
from .metrics import DECELERATE_BELOW
from ..world.perception import merge_maps
from ..world.scenarios import Scenario, Trial
from .simulation import iov_of
from .vehicle_agent import DriverAgent, VehicleAgent

PLANNER_MODES = ("cpod", "cpwo", "cpw", "rule", "periodic")  # the ego's EgoAgent
PROBE_MODES = ("probe-always", "probe-schedule")
EGO_MODES = PLANNER_MODES + ("driver",) + PROBE_MODES
PROBE_ACTIVE_EVERY = 3  # probe-schedule: ACTIVE in decision period n when n % 3 == 1
MAP_MAX_AGE_S = 0.5  # a probe ignores an IOV map older than this [s]


class AgentUnavailable(RuntimeError):
    """The mode needs the ego's planner, and ``cpod_common.planning.ego_agent`` does not import."""


def ego_agent_import_error() -> str | None:
    """None when EgoAgent imports, else why not (one line)."""
    try:
        from ..planning.ego_agent import EgoAgent  # noqa: F401
    except Exception as e:  # ImportError, or an error inside a module still being written
        return f"{type(e).__name__}: {e}"
    return None


def default_ego_mode() -> str:
    """``cpod`` once the planner imports; until then the ego drives on the driver model."""
    return "cpod" if ego_agent_import_error() is None else "driver"


class ProbeAgent(DriverAgent):
    """The driver model on the ego, with a fixed V2V subscription schedule: a test and benchmark load."""

    def __init__(self, scenario: Scenario, trial: Trial, vehicle_id: str, always: bool):
        super().__init__(vehicle_id, scenario, trial.vehicles[vehicle_id])
        self.iov = iov_of(scenario)
        self.always = always
        self.decision_every = round(scenario.sim.decision_period / scenario.sim.dt)
        self.active = False
        self.last_iov_map: SensingMap | None = None
        self.last_decision: Decision | None = None

    def act(self, frame: SensorFrame, v2v: Mapping[str, SensingMap] | None = None) -> Control:
        if self.iov in (v2v or {}):
            self.last_iov_map = v2v[self.iov]
        m = self.last_iov_map
        fresh = m is not None and frame.t - m.t <= MAP_MAX_AGE_S + 1e-9
        merged = merge_maps(frame.map, [m]) if fresh else frame.map
        control = super().act(SensorFrame(frame.vehicle, frame.tick, frame.t, frame.own, merged))
        if frame.tick % self.decision_every == 0:
            n = frame.tick // self.decision_every
            self.active = self.iov is not None and (self.always or n % PROBE_ACTIVE_EVERY == 1)
            a_acc = ("DECELERATE" if control.acc < DECELERATE_BELOW else
                     "ACCELERATE" if control.acc > -DECELERATE_BELOW else "CONSTANT")
            self.last_decision = Decision(self.vehicle_id, frame.tick, frame.t, a_acc,
                                          "ACTIVE" if self.active else "DEACTIVE", self.iov, {},
                                          PlannerStats(0, 0.0, 0.0, 0.0, 0.0))
        return control

    def v2v_sources(self) -> tuple[str, ...]:
        return (self.iov,) if self.active else ()


def make_agent(scenario: Scenario, trial: Trial, vehicle_id: str, mode: str, seed: int) -> VehicleAgent:
    """The agent of ``vehicle_id``; ``mode`` is the ego's decision mode (ignored for other vehicles)."""
    if mode not in EGO_MODES:
        raise ValueError(f"unknown ego mode {mode!r}; expected one of {', '.join(EGO_MODES)}")
    ego = scenario.ego.id
    if vehicle_id != ego or mode == "driver":
        return DriverAgent(vehicle_id, scenario, trial.vehicles[vehicle_id])
    if mode in PROBE_MODES:
        return ProbeAgent(scenario, trial, vehicle_id, always=mode == "probe-always")
    why = ego_agent_import_error()
    if why is not None:
        raise AgentUnavailable(f"ego mode {mode!r} needs cpod_common.planning.ego_agent, which does not import ({why}); "
                               f"use --ego-mode driver until it does")
    from ..planning.ego_agent import EgoAgent

    return EgoAgent(scenario, trial.vehicles[ego], mode, seed)


def make_agents(scenario: Scenario, trial: Trial, mode: str, seed: int) -> dict[str, VehicleAgent]:
    """Every vehicle's agent, for the in-process Simulation."""
    return {v.id: make_agent(scenario, trial, v.id, mode, seed) for v in scenario.vehicles}
