"""The situation audit of one trial: who could see what, and when (DESIGN §7).

A trial tests the paper's claim only if cooperative perception can buy something: the IOV sees the obstacle
vehicle before the ego's own sensors do, and then reacts to it (it stops, or slows to give way) in a way the
ego could foresee from the IOV's map. The audit reads the world's own local sensing maps and ground truth,
never what an agent believes:

- per vehicle, the first time it is in the ego's own local map and in the IOV's local map;
- the *obstacle* (the run's hazard): among the hazards (by default the obstacle vehicles), the one the IOV saw
  first;
- the IOV's *event* for it, from the IOV's true speed: the first braking episode that ends after the IOV first
  saw the obstacle and takes at least :data:`EVENT_DROP_MPS` off its speed: the paper's "when the IOV is
  stopping for the coming obstacle vehicle" (§V-B), to which its BOC refers. Its start is the IOV's *braking
  onset*; its end (the IOV's lowest speed of the episode: standstill, or the slowest point of a yield) is the
  *event* time;
- the *information lead*: the ego's own first sight of the obstacle minus the IOV's, infinite when the ego's
  own sensors never saw it in the trial;
- whether the IOV *reacts before the ego's own sight*: it has a braking episode taking at least
  :data:`EVENT_DROP_MPS` off its speed whose onset lies at or after its own first sight of the obstacle and
  before the ego's own first sight (or the ego never saw it). This is what the ego could learn only from the
  IOV's map; when it is False, the IOV's own motion does not give the hazard away before the ego sees it.

An onset before the IOV's first sight would mean the IOV brakes for something else (a lower speed limit, say)
that runs into the event: the scenario would not pose the question cleanly, and a test checks that it does not
happen in the shipped scenarios.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

BRAKE_MPS2 = 0.25  # the IOV is braking while its true speed falls faster than this [m/s²]
BRAKE_GAP_S = 0.3  # braking runs separated by at most this are one episode [s]
EVENT_DROP_MPS = 1.0  # an episode is an event when it takes at least this much off the IOV's speed [m/s]


@dataclass(frozen=True)
class IovEvent:
    """The IOV's stopping (or yielding) event, as ticks of the trial (tick k is time k·dt)."""

    onset_tick: int  # the first tick of its braking episode
    event_tick: int  # the tick at which the episode's lowest speed is reached
    speed_drop_mps: float


def braking_episodes(speeds: list[float], dt: float, brake: float = BRAKE_MPS2,
                     gap_s: float = BRAKE_GAP_S) -> list[tuple[int, int]]:
    """Braking episodes of a speed series sampled every ``dt``: ``(start, end)`` ticks, where the speed falls
    faster than ``brake`` over every step from ``start`` to ``end`` (runs at most ``gap_s`` apart merged);
    the lowest speed of an episode is at tick ``end``."""
    gap = int(round(gap_s / dt))
    runs: list[list[int]] = []
    for k in range(len(speeds) - 1):
        if (speeds[k + 1] - speeds[k]) / dt < -brake:
            if runs and k - runs[-1][1] <= gap:
                runs[-1][1] = k + 1
            else:
                runs.append([k, k + 1])
    return [(a, b) for a, b in runs]


def find_iov_event(speeds: list[float], dt: float, first_sight_tick: int | None,
                   drop: float = EVENT_DROP_MPS) -> IovEvent | None:
    """The IOV's event for an obstacle it first saw at ``first_sight_tick`` (see the module docstring)."""
    if first_sight_tick is None:
        return None
    for start, end in braking_episodes(speeds, dt):
        lost = speeds[start] - speeds[end]
        if end > first_sight_tick and lost >= drop:
            return IovEvent(start, end, float(lost))
    return None


@dataclass
class SituationAudit:
    """Fed every tick by the engine (in-process or the world service); :meth:`summary` at the end."""

    ego: str
    iov: str | None
    hazards: tuple[str, ...]  # the road users the obstacle is chosen from, in the scenario's order
    dt: float
    first_by_ego: dict[str, int] = field(default_factory=dict)  # vehicle -> first tick in the ego's own map
    first_by_iov: dict[str, int] = field(default_factory=dict)  # vehicle -> first tick in the IOV's own map
    iov_speeds: list[float] = field(default_factory=list)  # the IOV's true speed at tick 0, 1, ... [m/s]

    def observe_maps(self, tick: int, ego_map_ids: Iterable[str], iov_map_ids: Iterable[str]) -> None:
        """The ids in the ego's and the IOV's own local sensing maps of ``tick``."""
        for vid in ego_map_ids:
            self.first_by_ego.setdefault(vid, tick)
        for vid in iov_map_ids:
            self.first_by_iov.setdefault(vid, tick)

    def observe_iov_speed(self, speed: float) -> None:
        """The IOV's true speed at the next tick (tick 0 first, then after every step)."""
        self.iov_speeds.append(float(speed))

    def obstacle(self) -> str | None:
        """The hazard the IOV saw first (ties in the scenario's order), else the first hazard."""
        seen = [(self.first_by_iov[o], i, o) for i, o in enumerate(self.hazards) if o in self.first_by_iov]
        if seen:
            return min(seen)[2]
        return self.hazards[0] if self.hazards else None

    def iov_event(self) -> IovEvent | None:
        obstacle = self.obstacle()
        if self.iov is None or obstacle is None:
            return None
        return find_iov_event(self.iov_speeds, self.dt, self.first_by_iov.get(obstacle))

    def iov_reacts_before_ego_sight(self) -> bool | None:
        """Whether the IOV brakes (by EVENT_DROP_MPS or more) for the obstacle it saw before the ego's own sensors
        see it (see the module docstring); None when the IOV never saw the obstacle."""
        obstacle = self.obstacle()
        iov_sight = self.first_by_iov.get(obstacle) if obstacle is not None and self.iov is not None else None
        if iov_sight is None:
            return None
        ego_sight = self.first_by_ego.get(obstacle, math.inf)
        v = self.iov_speeds
        return any(iov_sight <= start < ego_sight and v[start] - v[end] >= EVENT_DROP_MPS
                   for start, end in braking_episodes(v, self.dt))

    def summary(self) -> dict:
        """Times in seconds from the start; None where a thing never happened (the lead: inf if the ego's own
        sensors never saw the obstacle the IOV saw, None if the IOV never saw it)."""
        def t(tick):
            return None if tick is None else round(tick * self.dt, 6)

        obstacle = self.obstacle()
        ego_sight = self.first_by_ego.get(obstacle) if obstacle else None
        iov_sight = self.first_by_iov.get(obstacle) if obstacle else None
        event = self.iov_event()
        if iov_sight is None:
            lead = None
        elif ego_sight is None:
            lead = math.inf
        else:
            lead = round((ego_sight - iov_sight) * self.dt, 6)
        return {
            "obstacle": obstacle,
            "ego_first_sight_s": t(ego_sight),
            "iov_first_sight_s": t(iov_sight),
            "iov_brake_onset_s": t(event.onset_tick) if event else None,
            "iov_event_s": t(event.event_tick) if event else None,
            "info_lead_s": lead,
            "iov_reacts_before_ego_sight": self.iov_reacts_before_ego_sight(),
            "first_seen_by_ego_s": {v: t(k) for v, k in sorted(self.first_by_ego.items())},
            "first_seen_by_iov_s": {v: t(k) for v, k in sorted(self.first_by_iov.items())},
        }
