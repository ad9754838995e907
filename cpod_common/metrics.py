"""Run metrics (paper §V-B): braking and minimal obstacle clearance, collisions, time to goal, ACTIVE share.

A :class:`RunRecorder` is fed once per tick, after the world has stepped, and turns the run into a summary.
The definitions:
- **MOC**, minimal obstacle clearance: the smallest ego–IOV bumper-to-bumper gap over the run [m].
- **BOC**, braking obstacle clearance: the ego–IOV gap at the ego's first DECELERATE once the IOV's
  interaction with an obstacle vehicle has begun, that is once an obstacle appears in the IOV's sensing
  map [m]; NaN when the ego never decelerates after that. For a planning ego DECELERATE is its decision
  (not what its speed governor does); for a driver-model ego, a command under -0.5 m/s².
- **time to goal**: simulated time until the ego reaches its goal [s]; NaN if it does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DECELERATE_BELOW = -0.5  # a commanded acceleration under this counts as DECELERATE [m/s²]


@dataclass
class RunRecorder:
    ego: str
    iov: str | None
    obstacles: tuple[str, ...]
    dt: float
    interaction_tick: int | None = None
    boc: float = math.nan
    moc: float = math.inf
    goal_tick: int | None = None
    active_steps: int = 0
    decision_steps: int = 0
    v2v_bytes: int = 0

    def observe_iov_map(self, tick: int, iov_map_ids) -> None:
        """Note the IOV's local map of this tick: the interaction begins when an obstacle is in it."""
        if self.interaction_tick is None and any(o in iov_map_ids for o in self.obstacles):
            self.interaction_tick = tick

    def observe(self, tick: int, clearance: float | None, ego_acc: float, decision: tuple[str, str] | None,
                new_decision: bool, at_goal: bool) -> None:
        """One tick: the ego–IOV gap [m], the ego's commanded acceleration, and its decision in force
        (``(a_acc, a_cpod)``, None for a driver-model ego), which was made on this tick if ``new_decision``."""
        if clearance is not None:
            self.moc = min(self.moc, clearance)
        if new_decision:
            self.decision_steps += 1
            self.active_steps += decision[1] == "ACTIVE"
        decelerating = decision[0] == "DECELERATE" if decision is not None else ego_acc < DECELERATE_BELOW
        if (math.isnan(self.boc) and self.interaction_tick is not None and decelerating
                and clearance is not None):
            self.boc = clearance
        if at_goal and self.goal_tick is None:
            self.goal_tick = tick

    def summary(self, collisions: int) -> dict:
        return {
            "boc_m": self.boc,
            "moc_m": self.moc if math.isfinite(self.moc) else math.nan,
            "collisions": collisions,
            "time_to_goal_s": self.goal_tick * self.dt if self.goal_tick is not None else math.nan,
            "active_share": self.active_steps / self.decision_steps if self.decision_steps else 0.0,
            "v2v_bytes": self.v2v_bytes,
        }
