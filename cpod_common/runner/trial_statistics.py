"""Statistics of paired trials: means with intervals, shares of trials, and paired comparisons of two modes.

An interval is over the trials where a metric is defined (NaN left out): a BCa bootstrap of the mean for
metrics (:func:`bootstrap_mean`), Wilson's score interval for shares of trials (:func:`wilson`), Student's t
where a caller asks (:func:`mean_ci`). Two modes run on the same seeds are compared trial by trial
(:func:`compare_modes`): the paired difference ``first − second`` of each of :data:`PAIRED_METRICS` with its
interval, and the first's mean as a share of the second's for :data:`SHARE_METRICS`.
"""

from __future__ import annotations

import math
from typing import Callable, Iterable

import numpy as np

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0  # the resampling's own seed: the same trials give the same intervals
# (first, second) pairs of modes compared where both are evaluated: does sharing help (cpw − cpwo)? does
# on-demand sharing keep up with always sharing (cpod − cpw)? what does it buy (cpod − cpwo)? against the fixed
# policies (the rule, a fixed period)?
PAIRS = (("cpw", "cpwo"), ("cpod", "cpw"), ("cpod", "cpwo"), ("cpod", "rule"), ("cpod", "periodic"))
PAIRED_METRICS = ("boc_m", "moc_m", "hazard_clearance_m", "hazard_boc_m", "time_to_goal_s", "mean_speed_mps",
                  "distance_m", "ego_collision", "v2v_bytes")
SHARE_METRICS = ("boc_m", "moc_m", "hazard_clearance_m", "time_to_goal_s", "v2v_bytes")


def _mean_and(values: Iterable[float], interval: Callable) -> dict:
    """Mean, sample std and ``interval(x, mean, std) -> (low, high)`` over the finite values (NaNs left out);
    no interval for fewer than two values."""
    x = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    n = len(x)
    if n == 0:
        return {"n": 0, "mean": None, "std": None, "ci": [None, None]}
    mean = float(x.mean())
    if n == 1:
        return {"n": 1, "mean": mean, "std": None, "ci": [None, None]}
    std = float(x.std(ddof=1))
    lo, hi = interval(x, mean, std)
    return {"n": n, "mean": mean, "std": std, "ci": [lo, hi]}


def mean_ci(values: Iterable[float], confidence: float = CONFIDENCE) -> dict:
    """Mean, sample std and the two-sided Student's t interval (benchmarks.planner's paired differences)."""
    from scipy import stats

    def t(x, mean, std):
        half = float(stats.t.ppf(0.5 + confidence / 2, len(x) - 1)) * std / math.sqrt(len(x))
        return mean - half, mean + half

    return _mean_and(values, t)


def bootstrap_mean(values: Iterable[float], confidence: float = CONFIDENCE) -> dict:
    """Mean, sample std and a BCa bootstrap interval of the mean, resampled from BOOTSTRAP_SEED.

    Unlike Student's t, the interval stays within what the trials can average to: a share within [0, 1],
    bytes at least 0 (a t-interval gave ACTIVE shares of [-0.44, 1.51])."""
    from scipy import stats

    def resampled(x, mean, std):
        if np.ptp(x) == 0.0:  # every trial the same: nothing to resample
            return mean, mean
        for method in ("BCa", "percentile"):  # BCa degenerates on a few distinct values: then percentiles
            ci = stats.bootstrap((x,), np.mean, confidence_level=confidence, n_resamples=BOOTSTRAP_RESAMPLES,
                                 method=method, rng=np.random.default_rng(BOOTSTRAP_SEED)).confidence_interval
            lo, hi = float(ci.low), float(ci.high)
            if math.isfinite(lo) and math.isfinite(hi):
                break
        return max(lo, float(x.min())), min(hi, float(x.max()))

    return _mean_and(values, resampled)


def wilson(k: int, n: int, confidence: float = CONFIDENCE) -> dict:
    """A share of trials (k of n) with its Wilson score interval, which stays within [0, 1]."""
    from scipy import stats

    if n == 0:
        return {"k": 0, "n": 0, "share": None, "ci": [None, None]}
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return {"k": int(k), "n": int(n), "share": k / n, "ci": [float(ci.low), float(ci.high)]}


# ------------------------------------------------------------------------------------------ two modes, paired
def trial_value(row: dict, metric: str) -> float:
    """A trial's value of ``metric`` (NaN where undefined); ``ego_collision`` is 1 when the ego touched anyone."""
    if metric == "ego_collision":
        return 1.0 if row.get("collided_with") else 0.0
    v = row.get(metric)
    return math.nan if v is None else float(v)


def paired_values(first: list[dict], second: list[dict], metric: str) -> list[tuple[float, float]]:
    """``(first, second)`` values of ``metric``, trial by trial, over the trials where both are defined."""
    other = {r["trial"]: r for r in second}
    pairs = [(trial_value(r, metric), trial_value(other[r["trial"]], metric))
             for r in sorted(first, key=lambda r: r["trial"]) if r["trial"] in other]
    return [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]


def mean_share(pairs: list[tuple[float, float]]) -> float | None:
    """The first's mean as a share of the second's (None when there are none, or the second's mean is 0)."""
    if not pairs:
        return None
    b = sum(y for _, y in pairs)
    return sum(x for x, _ in pairs) / b if b != 0.0 else None


def compare_modes(first: list[dict], second: list[dict], metrics: Iterable[str] = PAIRED_METRICS,
                  shares: Iterable[str] = SHARE_METRICS) -> dict:
    """Mode ``first`` against ``second`` (each a mode's rows, paired by ``trial``): per metric the paired
    difference ``first − second`` (:func:`bootstrap_mean`), and per share metric the first's mean as a share of
    the second's, both over the trials where the two are defined."""
    return {"difference": {k: bootstrap_mean(a - b for a, b in paired_values(first, second, k)) for k in metrics},
            "share": {k: mean_share(paired_values(first, second, k)) for k in shares}}
