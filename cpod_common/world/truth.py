"""The simulated world: ground truth, kinematics, sensors with occlusion, and collisions.

This is the logic of the world process, shared with the in-process :class:`~cpod_common.runner.simulation.Simulation`.
Each tick it gives every vehicle a SensorFrame (its own noisy state and its local sensing map), then takes one
Control per vehicle and integrates the kinematic car model over one physics tick. Noise comes from its own
generator, seeded from the trial seed, and is drawn in a fixed order, so a seed fixes the whole run.
"""

from __future__ import annotations

import numpy as np

from .geometry import box_corners, boxes_overlap, footprint_gap, footprint_gaps
from .kinematics import CarState, step_car
from ..wire.messages import Control, GroundTruth, OwnState, SensorFrame, VehicleTruth
from .scenarios import Scenario, Trial
from .sensing import Fleet, Occluders, own_state_noise, sense, to_sensing_map

NOISE_STREAM = 1  # the world's noise generator is default_rng([seed, NOISE_STREAM]); trial draws use seed


class World:
    """Ground truth of one trial, advanced one physics tick at a time."""

    def __init__(self, scenario: Scenario, trial: Trial):
        self.scenario = scenario
        self.trial = trial
        self.dt = scenario.sim.dt
        self.rng = np.random.default_rng([trial.seed, NOISE_STREAM])
        self.ids = tuple(v.id for v in scenario.vehicles)
        self.specs = {v.id: v for v in scenario.vehicles}
        self.routes = {v.id: scenario.network.routes[v.route] for v in scenario.vehicles}
        self.occluders = Occluders.from_polygons([b.polygon for b in scenario.network.buildings])
        self._lengths = np.array([self.specs[v].length for v in self.ids])
        self._widths = np.array([self.specs[v].width for v in self.ids])
        self.states: dict[str, CarState] = {}
        self.s: dict[str, float] = {}  # true arc length along each vehicle's route [m]
        for vid in self.ids:
            init = trial.vehicles[vid]
            x, y, h = self.routes[vid].point_at(init.s)
            self.states[vid] = CarState(float(x), float(y), float(h), init.speed)
            self.s[vid] = init.s
        self.tick = 0
        self.controls = {vid: Control(vid, 0, 0.0, 0.0) for vid in self.ids}
        self.collisions: list[tuple[int, str, str]] = []  # (tick, a, b), each pair once per contact
        self._in_contact: set[tuple[str, str]] = set()
        self.late: list[tuple[int, str]] = []  # (tick, vehicle) whose control was missing and held
        self._footprints: tuple[tuple, np.ndarray] | None = None  # (the states they are of, their corners)

    @property
    def t(self) -> float:
        return self.tick * self.dt

    def fleet(self) -> Fleet:
        st = [self.states[v] for v in self.ids]
        return Fleet(
            ids=self.ids,
            x=np.array([s.x for s in st]), y=np.array([s.y for s in st]),
            heading=np.array([s.heading for s in st]), speed=np.array([s.speed for s in st]),
            length=self._lengths, width=self._widths,
        )

    def sensor_frames(self) -> dict[str, SensorFrame]:
        """Every vehicle's SensorFrame for the current tick: own noisy state and local sensing map."""
        fleet = self.fleet()
        own = own_state_noise(fleet, self.rng)
        batch = sense(fleet, self.occluders, self.scenario.sensor, self.rng)
        frames = {}
        for k, det in enumerate(batch):
            vid = det.observer
            i = fleet.index_of(vid)
            pose = (float(own[i, 0]), float(own[i, 1]), float(own[i, 2]))
            smap = to_sensing_map(det, vid, self.tick, self.t, pose, self.scenario.sensor)
            frames[vid] = SensorFrame(vid, self.tick, self.t, OwnState(*pose, max(float(own[i, 3]), 0.0)), smap)
        return frames

    def step(self, controls: dict[str, Control]) -> None:
        """Apply one Control per vehicle (a missing one holds the last) and advance one physics tick."""
        for vid in self.ids:
            c = controls.get(vid)
            if c is None:
                self.late.append((self.tick, vid))
            else:
                self.controls[vid] = c
        for vid in self.ids:
            c = self.controls[vid]
            self.states[vid] = step_car(self.states[vid], c.acc, c.steer, self.dt)
            st = self.states[vid]
            self.s[vid] = self.routes[vid].project((st.x, st.y), self.s[vid])[0]
        self.tick += 1
        self._check_collisions()

    def _check_collisions(self) -> None:
        fleet = self.fleet()
        corners = self.footprints()
        reach = fleet.radius[:, None] + fleet.radius[None, :]
        dist = np.hypot(fleet.x[:, None] - fleet.x[None, :], fleet.y[:, None] - fleet.y[None, :])
        now = set()
        for i, j in zip(*np.nonzero(np.triu(dist < reach, 1))):
            if boxes_overlap(corners[i], corners[j]):
                now.add((self.ids[i], self.ids[j]))
        for pair in sorted(now - self._in_contact):
            self.collisions.append((self.tick, *pair))
        self._in_contact = now

    def ego_collided(self) -> bool:
        ego = self.scenario.ego.id
        return any(ego in pair for pair in self._in_contact)

    @property
    def contacts(self) -> tuple[tuple[str, str], ...]:
        """The pairs of road users whose footprints overlap now (ids in the scenario's order within a pair)."""
        return tuple(sorted(self._in_contact))

    def footprints(self) -> np.ndarray:
        """Every vehicle's footprint now, in ``ids``' order: ``(N, 4, 2)`` corners [m] (read-only; computed once
        per set of states, which are immutable: the collision check and the metrics share them)."""
        states = tuple(self.states[v] for v in self.ids)
        if self._footprints is None or any(a is not b for a, b in zip(self._footprints[0], states)):
            fleet = self.fleet()
            corners = box_corners(fleet.x, fleet.y, fleet.heading, fleet.length, fleet.width)
            corners.flags.writeable = False
            self._footprints = (states, corners)
        return self._footprints[1]

    def footprint_gaps(self, vid: str) -> dict[str, float]:
        """The footprint gap [m] from ``vid`` to every other road user (negative: they overlap, by that much)."""
        corners = self.footprints()
        i = self.ids.index(vid)
        others = [k for k in range(len(self.ids)) if k != i]
        gaps = footprint_gaps(corners[i], corners[others])
        return {self.ids[k]: float(g) for k, g in zip(others, gaps)}

    def clearance(self, a: str, b: str) -> float:
        """Gap [m] from ``a`` to ``b``: bumper to bumper along the route when they share one, else the footprint
        gap (negative when the footprints overlap)."""
        if self.specs[a].route == self.specs[b].route:
            return self.s[b] - self.s[a] - 0.5 * (self.specs[a].length + self.specs[b].length)
        corners = self.footprints()
        return footprint_gap(corners[self.ids.index(a)], corners[self.ids.index(b)])

    def truth(self) -> GroundTruth:
        vehicles = []
        for vid in self.ids:
            st, spec = self.states[vid], self.specs[vid]
            intention = "NONE" if spec.role == "ego" else self.trial.vehicles[vid].intention_at(self.t).name
            vehicles.append(VehicleTruth(vid, spec.role, st.x, st.y, st.heading, st.speed, spec.length, spec.width,
                                         intention, spec.route))
        contacts = tuple(sorted(self._in_contact))
        return GroundTruth(self.tick, self.t, tuple(vehicles), contacts)
