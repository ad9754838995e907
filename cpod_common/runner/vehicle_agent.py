"""Vehicle agents: what runs inside each vehicle, in-process or as its own Zenoh service.

An agent takes the SensorFrame the world gives it each tick (and any V2V sensing maps it subscribed to) and
returns a Control. The obstacle vehicles run :class:`DriverAgent`: the intention-driven driver model for the
longitudinal command and pure pursuit for steering, both on the vehicle's own noisy perception.
"""

from __future__ import annotations

from typing import Mapping, Protocol

from ..world.driver_model import DriverModel
from ..world.kinematics import PurePursuit
from ..wire.messages import Control, SensingMap, SensorFrame
from ..world.perception import perceived_objects
from ..world.scenarios import Scenario, VehicleInit


class VehicleAgent(Protocol):
    vehicle_id: str

    def act(self, frame: SensorFrame, v2v: Mapping[str, SensingMap]) -> Control:
        """The Control for ``frame.tick``, given the V2V maps received since the last tick."""

    def v2v_sources(self) -> tuple[str, ...]:
        """The vehicles whose sensing maps this agent subscribes to now (after its last act)."""


class DriverAgent:
    """An obstacle vehicle (or a driver-model ego): driver model plus pure pursuit on its own perception."""

    def __init__(self, vehicle_id: str, scenario: Scenario, init: VehicleInit):
        spec = scenario.vehicle(vehicle_id)
        self.vehicle_id = vehicle_id
        self.init = init
        self.route = scenario.network.routes[spec.route]
        self.model = DriverModel(scenario.network, self.route, init.intention, spec.length, scenario.driver)
        self.tracker = PurePursuit()
        self.s = init.s  # own arc-length estimate, the hint for projection [m]

    def act(self, frame: SensorFrame, v2v: Mapping[str, SensingMap] | None = None) -> Control:
        own = frame.own
        self.model.intention = self.init.intention_at(frame.t)
        steer, self.s = self.tracker.steer(self.route, own.x, own.y, own.heading, own.speed, self.s)
        acc = self.model.acceleration(self.s, own.speed, perceived_objects(frame.map))
        return Control(self.vehicle_id, frame.tick, acc, steer)

    def v2v_sources(self) -> tuple[str, ...]:
        return ()
