"""The ego's footprint gaps to every road user over a run, and the contacts: hazard clearance and hazard BOC.

The ego–IOV gap of MOC and BOC is one number per step along a shared route. The hazard a scenario poses (a
vehicle crossing at a junction, say) need not be on the ego's route, and the IOV need not stop for it; these
metrics measure the ego against it directly, footprint to footprint (:func:`~cpod_common.world.geometry.
footprint_gap`: negative while they overlap):

- **clearance by road user**: per other road user, the smallest footprint gap over the run [m];
- **hazard clearance**: that of the hazard the situation audit chose (a collision's is negative);
- **hazard BOC**: per hazard, the ego's footprint gap to it at the first DECELERATE of its braking episode
  that leads to the hazard (the episode rule of :func:`~cpod_common.runner.metrics.braking_clearance`), with
  the onset at the IOV's first sight of the hazard, else at the ego's own first sight: what BOC measures,
  whether or not the IOV stops. NaN when neither saw the hazard, or the ego never brakes after;
- **collision pairs**: every pair of road users that touched in the run, ``"a-b"`` with ``a < b``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable


@dataclass
class FootprintLog:
    """Fed once per step (after it) with the ego's footprint gaps and the world's contacts."""

    ego: str
    gaps: dict[str, list[float | None]] = field(default_factory=dict)  # road user -> gap after step 0, 1, ... [m]
    steps: int = 0
    pairs: set[tuple[str, str]] = field(default_factory=set)  # every pair in contact at some step, ids sorted

    def observe(self, gaps: dict[str, float], contacts: Iterable[tuple[str, str]] = ()) -> None:
        """One step: the footprint gap from the ego to every other road user after it [m], and the pairs of road
        users whose footprints overlap then."""
        for vid, gap in gaps.items():
            series = self.gaps.setdefault(vid, [None] * self.steps)  # a road user met late has no gaps before
            series.append(float(gap))
        for series in self.gaps.values():
            if len(series) <= self.steps:
                series.append(None)
        self.steps += 1
        for a, b in contacts:
            self.pairs.add((min(a, b), max(a, b)))

    def least(self, vid: str) -> float:
        """The smallest footprint gap to ``vid`` over the run [m]; NaN when never measured."""
        values = [g for g in self.gaps.get(vid, []) if g is not None]
        return min(values) if values else math.nan

    def clearance_by_user(self) -> dict[str, float]:
        return {vid: self.least(vid) for vid in sorted(self.gaps)}

    def series(self, vid: str, steps: int) -> list[float | None]:
        """The gaps to ``vid`` for steps 0 .. ``steps`` − 1 (None where not measured)."""
        got = self.gaps.get(vid, [])
        return (got + [None] * steps)[:steps]

    def collision_pairs(self) -> list[str]:
        return [f"{a}-{b}" for a, b in sorted(self.pairs)]

    def collided_with(self) -> list[str]:
        """The road users the ego touched, sorted."""
        return sorted({b if a == self.ego else a for a, b in self.pairs if self.ego in (a, b)})
