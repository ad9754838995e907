"""Each observed vehicle's acceleration, estimated from its recent speeds: what lets the planner predict that a
braking vehicle goes on braking.

The paper's obstacle state is ``(x, y, θ, v, ι)`` (§IV-B-2): a vehicle's speed then follows its intention's target,
so a NORMAL leader that brakes for something the ego cannot see is predicted to speed up again, until the
intention belief catches up seconds later. A driver reads brake lights and a shrinking gap at once. Here the ego
keeps, per vehicle, the speeds it observed over the last ``window_s`` (its own map every tick, the IOV's map when
one is merged) and fits their slope by least squares, with its standard error from the speeds' noise
(:meth:`AccelerationEstimator.estimate`). :func:`observed_braking` turns it into the model's braking column: where
the slope over the last second shows braking beyond doubt (under ``-(min_mps2 + z · σ)``), the slope over the last
half second (a driver's braking builds up: the longer fit lags it), else 0. The windows, the threshold and how
long the prediction lets the braking go on were chosen by how well they predict observed vehicles' speeds 1-3 s
ahead on development seeds, comparing no planner modes (``docs/prediction.md``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

WINDOW_S = 1.0  # the speeds of the last second tell whether a vehicle brakes [s]
RECENT_S = 0.5  # and those of the last half second how hard [s]
MIN_SPAN_S = 0.25  # fewer than this between the first and last sample: no estimate [s]
MIN_SAMPLES = 3
DEFAULT_SPEED_VAR = 0.04  # a sample without a variance: the shipped sensor's 0.2 m/s noise [(m/s)²]


@dataclass(frozen=True)
class Acceleration:
    """A least-squares slope of a vehicle's observed speeds: ``mean`` and its standard error ``std`` [m/s²]."""

    mean: float
    std: float
    samples: int


class AccelerationEstimator:
    """Per vehicle id, the speeds observed in the last ``window_s`` and their fitted slope."""

    def __init__(self, window_s: float = WINDOW_S):
        if not window_s > 0:
            raise ValueError(f"window_s must be positive, got {window_s}")
        self.window_s = window_s
        self._samples: dict[str, deque] = {}

    def observe(self, t: float, vid: str, speed: float, speed_var: float | None = None) -> None:
        """One speed reading of ``vid`` at time ``t`` [s]; a reading at a time already held replaces nothing (the
        same map merged twice counts once), and a non-finite one is ignored."""
        if not (math.isfinite(t) and math.isfinite(speed)):
            return
        var = DEFAULT_SPEED_VAR if speed_var is None or not math.isfinite(speed_var) or speed_var <= 0 else speed_var
        q = self._samples.setdefault(vid, deque())
        if any(abs(t0 - t) < 1e-9 for t0, _, _ in q):
            return
        q.append((t, float(speed), float(var)))
        if len(q) > 1 and q[-2][0] > t:  # out of order (an IOV map older than the own frames): keep time order
            q = self._samples[vid] = deque(sorted(q))
        while q and q[0][0] < t - self.window_s - 1e-9:
            q.popleft()

    def forget_before(self, t: float) -> None:
        """Drop every sample older than the window before ``t``, and the vehicles left with none."""
        for vid in list(self._samples):
            q = self._samples[vid]
            while q and q[0][0] < t - self.window_s - 1e-9:
                q.popleft()
            if not q:
                del self._samples[vid]

    def estimate(self, vid: str, now: float | None = None, window_s: float | None = None) -> Acceleration | None:
        """The weighted least-squares slope of the held speeds (weights 1/variance), or None with too few
        samples; ``now``: only samples within ``window_s`` (default: the estimator's window) before it count."""
        q = self._samples.get(vid)
        if not q:
            return None
        window = self.window_s if window_s is None else min(window_s, self.window_s)
        if now is None:
            now = q[-1][0]
        rows = [s for s in q if now - window - 1e-9 <= s[0] <= now + 1e-9]
        if len(rows) < MIN_SAMPLES or rows[-1][0] - rows[0][0] < MIN_SPAN_S:
            return None
        w = [1.0 / var for _, _, var in rows]
        sw = sum(w)
        t_bar = sum(wi * t for wi, (t, _, _) in zip(w, rows)) / sw
        v_bar = sum(wi * v for wi, (_, v, _) in zip(w, rows)) / sw
        stt = sum(wi * (t - t_bar) ** 2 for wi, (t, _, _) in zip(w, rows))
        if stt <= 0:
            return None
        slope = sum(wi * (t - t_bar) * (v - v_bar) for wi, (t, v, _) in zip(w, rows)) / stt
        return Acceleration(float(slope), float(math.sqrt(1.0 / stt)), len(rows))


def observed_braking(estimator: AccelerationEstimator, vid: str, now: float, min_mps2: float, z: float,
                     max_mps2: float) -> float:
    """The braking [m/s², ≤ 0] the model lets ``vid`` go on with: where the slope of its last ``WINDOW_S`` of
    speeds is below ``-(min_mps2 + z · std)`` (braking beyond the noise), the stronger of that slope and the slope
    of its last ``RECENT_S``, clipped at ``-max_mps2``; else 0."""
    est = estimator.estimate(vid, now)
    if est is None or not est.mean < -(min_mps2 + z * est.std):
        return 0.0
    recent = estimator.estimate(vid, now, RECENT_S)
    rate = est.mean if recent is None else min(est.mean, recent.mean)
    return max(min(rate, 0.0), -max_mps2)
