"""Run metrics (paper §V-B): braking and minimal obstacle clearance, the hazard's clearance, collisions, progress.

A :class:`RunRecorder` is fed once per tick by the engine (the in-process Simulation or the world service) and
turns the run into a summary, with its :class:`~cpod_common.runner.situation.SituationAudit`. The definitions:

- **MOC**, minimal obstacle clearance: the smallest ego–IOV bumper-to-bumper gap over the run [m].
- **BOC**, braking obstacle clearance, as the paper defines it: "when the IOV is stopping for the coming
  obstacle vehicle, the distance between the ego vehicle and IOV when the ego vehicle decides to decelerate"
  [m]. The IOV's stopping (or yielding) event comes from the ground truth (the audit's ``iov_event``: the
  IOV's braking episode for the obstacle, from its onset to its lowest speed). BOC is the ego–IOV gap at the
  first DECELERATE of the ego's braking episode that leads into that event (:func:`braking_clearance`): the
  one in progress when the IOV starts braking, which may have begun before (that is what cooperative
  perception can buy), or else the first that begins after it. A braking the ego has ended before the IOV
  starts braking (released by an ACCELERATE, or followed by more than ``PAUSE_S`` without a DECELERATE) is
  unrelated and does not count. NaN when the IOV has no such event, or the ego never brakes after it. For a planning ego DECELERATE is its decision (not what its speed
  governor does); for a driver-model ego, a command under -0.5 m/s².
- **hazard clearance** and **hazard BOC**, footprint to footprint, to the hazards whether or not the IOV stops
  for them, and the collision pairs: :mod:`cpod_common.runner.hazard_clearance`.
- **progress**: **time to goal**, simulated time until the ego reaches its goal [s], NaN if it does not;
  **distance**, the ego's arc length along its route from its start to the run's end [m]; **mean speed**,
  that distance over the run's simulated time [m/s]. Caution has a price, and these show it.

The clearance of a step is the gap after it: the gap at a decision is the one 0.1 s after it is taken.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

from .hazard_clearance import FootprintLog
from .situation import SituationAudit

DECELERATE_BELOW = -0.5  # a driver-model ego's command under this counts as DECELERATE [m/s²]
RELEASE_ABOVE = 0.2  # ... and over this as a release of the brake [m/s²]
PAUSE_S = 1.0  # a braking episode survives this long without a DECELERATE (not when the ego accelerates) [s]
STANDING_MPS = 0.5  # below this the ego is standing: its braking episode lasts while it stands [m/s]
STILL_MPS = 0.1  # "stood still" for the end of a run that is resolved [m/s]


def braking_clearance(onset_step: int | None, braking: list[bool], releasing: list[bool], standing: list[bool],
                      clearance: list[float | None], dt: float, pause_s: float = PAUSE_S) -> float:
    """BOC: the clearance at the first step of the ego's braking episode that leads into the IOV's event.

    Per step ``k`` of the run: ``braking[k]`` (DECELERATE in force), ``releasing[k]`` (ACCELERATE in force),
    ``standing[k]`` (the ego is standing after it) and ``clearance[k]`` (the ego–IOV gap after it). An episode
    begins at a braking step and goes on through braking steps, standing steps and steps at most ``pause_s``
    after its last braking step; an ACCELERATE ends it. The episode that leads into the event is the one in
    progress at ``onset_step`` (the IOV's braking onset), or else the first that begins after it. NaN when
    there is none.
    """
    if onset_step is None:
        return math.nan
    pause = int(round(pause_s / dt))
    episodes: list[tuple[int, int]] = []  # (first step, last step)
    start = last_brake = None
    for k in range(len(braking)):
        if start is not None and (releasing[k] or (not braking[k] and not standing[k] and k - last_brake > pause)):
            episodes.append((start, k - 1))
            start = None
        if braking[k]:
            if start is None:
                start = k
            last_brake = k
    if start is not None:
        episodes.append((start, len(braking) - 1))
    for first, last in episodes:
        if first <= onset_step <= last + 1 or first > onset_step:
            gap = clearance[first]
            return math.nan if gap is None else float(gap)
    return math.nan


@dataclass
class RunRecorder:
    ego: str
    iov: str | None
    obstacles: tuple[str, ...]
    dt: float
    hazards: tuple[str, ...] | None = None  # the road users the audit chooses its obstacle from; None: obstacles
    audit: SituationAudit = field(init=False)
    footprints: FootprintLog = field(init=False)
    moc: float = math.inf
    goal_tick: int | None = None
    active_steps: int = 0
    decision_steps: int = 0
    v2v_bytes: int = 0
    still_since: int | None = None  # the tick from which the ego and the IOV have both stood still
    # per step k (the command applied over [k, k+1], the state after it)
    braking: list[bool] = field(default_factory=list)
    releasing: list[bool] = field(default_factory=list)
    standing: list[bool] = field(default_factory=list)
    clearance: list[float | None] = field(default_factory=list)
    start_s: float = math.nan  # the ego's arc length along its route at tick 0 [m]
    last_s: float = math.nan  # ... after the latest step [m]

    def __post_init__(self):
        self.hazards = tuple(self.obstacles if self.hazards is None else self.hazards)
        self.audit = SituationAudit(self.ego, self.iov, self.hazards, self.dt)
        self.footprints = FootprintLog(self.ego)

    def start(self, iov_speed: float | None, ego_s: float | None = None) -> None:
        """The IOV's true speed [m/s] and the ego's arc length along its route [m] at tick 0 (before any step)."""
        if iov_speed is not None:
            self.audit.observe_iov_speed(iov_speed)
        if ego_s is not None:
            self.start_s = self.last_s = float(ego_s)

    def observe_maps(self, tick: int, own_maps: dict) -> None:
        """Every vehicle's own local SensingMap of ``tick`` (``{vehicle: map}``), for the situation audit."""
        ids = (lambda vid: [o.id for o in own_maps[vid].objects] if vid in own_maps else [])
        self.audit.observe_maps(tick, ids(self.ego), ids(self.iov) if self.iov is not None else [])

    def observe(self, tick: int, clearance: float | None, ego_acc: float, decision: tuple[str, str] | None,
                new_decision: bool, at_goal: bool, ego_speed: float = math.nan,
                iov_speed: float | None = None) -> None:
        """One step, ending at ``tick``: the ego–IOV gap after it [m], the ego's commanded acceleration, its
        decision in force (``(a_acc, a_cpod)``, None for a driver-model ego), made on this step if
        ``new_decision``, and the ego's and the IOV's true speeds after it [m/s]."""
        if clearance is not None:
            self.moc = min(self.moc, clearance)
        if new_decision:
            self.decision_steps += 1
            self.active_steps += decision[1] == "ACTIVE"
        if decision is not None:
            self.braking.append(decision[0] == "DECELERATE")
            self.releasing.append(decision[0] == "ACCELERATE")
        else:
            self.braking.append(ego_acc < DECELERATE_BELOW)
            self.releasing.append(ego_acc > RELEASE_ABOVE)
        self.standing.append(ego_speed < STANDING_MPS)
        self.clearance.append(clearance)
        if iov_speed is not None:
            self.audit.observe_iov_speed(iov_speed)
        still = ego_speed < STILL_MPS and (iov_speed is None or iov_speed < STILL_MPS)
        self.still_since = (self.still_since if self.still_since is not None else tick) if still else None
        if at_goal and self.goal_tick is None:
            self.goal_tick = tick

    def observe_footprints(self, gaps: dict[str, float], ego_s: float,
                           contacts: Iterable[tuple[str, str]] = ()) -> None:
        """After each step: the footprint gap from the ego to every other road user [m] (``World.footprint_gaps``),
        the ego's arc length along its route [m], and the pairs of road users in contact (``World.contacts``)."""
        self.footprints.observe(gaps, contacts)
        self.last_s = float(ego_s)

    def boc(self) -> float:
        event = self.audit.iov_event()
        return braking_clearance(None if event is None else event.onset_tick, self.braking, self.releasing,
                                 self.standing, self.clearance, self.dt)

    def hazard_boc(self, hazard: str) -> float:
        """The ego's footprint gap to ``hazard`` at the first DECELERATE of its braking episode that leads to it
        (:mod:`cpod_common.runner.hazard_clearance`); NaN when nobody saw it or the ego never brakes after."""
        onset = self.audit.first_by_iov.get(hazard) if self.iov is not None else None
        if onset is None:
            onset = self.audit.first_by_ego.get(hazard)
        return braking_clearance(onset, self.braking, self.releasing, self.standing,
                                 self.footprints.series(hazard, len(self.braking)), self.dt)

    def end(self, world, goal_s: float, resolve_after_s: float | None) -> str | None:
        """Why the run ends now, or None: ``collision``, ``goal``, ``resolved`` (the ego has stood still behind
        a stopped IOV for ``resolve_after_s``), ``time_limit``. The one end rule of both engines."""
        if world.ego_collided():
            return "collision"
        if world.s[self.ego] >= goal_s:
            return "goal"
        if (resolve_after_s is not None and self.still_since is not None
                and (world.tick - self.still_since) * self.dt >= resolve_after_s - 1e-9):
            return "resolved"
        if world.t >= world.scenario.sim.max_time - 1e-9:
            return "time_limit"
        return None

    def summary(self, collisions: int) -> dict:
        hazard = self.audit.obstacle()
        by_hazard = {h: self.hazard_boc(h) for h in self.hazards}
        distance = self.last_s - self.start_s
        sim_s = len(self.braking) * self.dt
        return {
            "boc_m": self.boc(),
            "moc_m": self.moc if math.isfinite(self.moc) else math.nan,
            "collisions": collisions,
            "time_to_goal_s": self.goal_tick * self.dt if self.goal_tick is not None else math.nan,
            "active_share": self.active_steps / self.decision_steps if self.decision_steps else 0.0,
            "v2v_bytes": self.v2v_bytes,
            "hazard": hazard,
            "hazard_clearance_m": self.footprints.least(hazard) if hazard is not None else math.nan,
            "hazard_boc_m": by_hazard.get(hazard, math.nan),
            "hazard_boc_by_user_m": by_hazard,
            "clearance_by_user_m": self.footprints.clearance_by_user(),
            "distance_m": distance,
            "mean_speed_mps": distance / sim_s if sim_s > 0 else math.nan,
            "collision_pairs": self.footprints.collision_pairs(),
            "collided_with": self.footprints.collided_with(),
            "situation": self.audit.summary(),
        }
