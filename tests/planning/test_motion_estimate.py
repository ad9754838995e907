"""The ego's estimate of each vehicle's acceleration from the speeds it saw, and what counts as braking."""

import math

import numpy as np
import pytest

from cpod_common.planning.motion_estimate import (RECENT_S, WINDOW_S, AccelerationEstimator, observed_braking)


def fed(speeds, dt=0.1, t0=0.0, vid="iov", var=0.04):
    est = AccelerationEstimator()
    for k, v in enumerate(speeds):
        est.observe(t0 + k * dt, vid, v, var)
    return est


def test_a_known_slope_comes_back_within_its_standard_error():
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(400):
        t = np.arange(11) * 0.1
        est = fed(9.0 - 2.0 * t + rng.normal(0.0, 0.2, len(t))).estimate("iov")
        errors.append((est.mean + 2.0) / est.std)
    # the standard error is the spread of the estimate: |z| under 2 in about 95% of draws, not 50% nor 100%
    share = np.mean(np.abs(errors) < 2.0)
    assert 0.9 < share < 0.99
    assert est.std == pytest.approx(0.2 / math.sqrt(np.sum((t - t.mean()) ** 2)), rel=1e-9)


def test_too_few_or_too_close_samples_give_no_estimate_and_old_ones_leave_the_window():
    assert fed([9.0, 8.8]).estimate("iov") is None
    assert fed([9.0, 8.9, 8.8], dt=0.05).estimate("iov") is None  # 0.1 s apart end to end: no slope to speak of
    est = fed([5.0] * 30)  # 3 s of samples: only the last second is held
    assert est.estimate("iov").samples == round(WINDOW_S / 0.1) + 1
    assert est.estimate("nobody") is None


def test_the_same_reading_twice_counts_once_and_a_late_one_is_put_in_order():
    est = fed([9.0, 8.8, 8.6, 8.4])
    est.observe(0.2, "iov", 8.6, 0.04)  # the IOV's map of a tick already held
    assert est.estimate("iov").samples == 4
    est.observe(0.25, "iov", 8.5, 0.04)  # older than the last sample: it slots in
    assert est.estimate("iov").mean == pytest.approx(-2.0, abs=1e-9)


def test_steady_following_is_no_braking_but_a_firm_braking_is_and_its_recent_rate_counts():
    rng = np.random.default_rng(1)
    steady = [fed(9.5 + rng.normal(0.0, 0.2, 11)) for _ in range(200)]
    assert sum(observed_braking(e, "iov", 1.0, 0.0, 2.5, 4.0) < 0 for e in steady) <= 2  # rare false alarms
    # braking that builds up: flat, then -2.5 m/s² over the last half second
    t = np.arange(11) * 0.1
    v = np.where(t < 1.0 - RECENT_S, 9.5, 9.5 - 2.5 * (t - (1.0 - RECENT_S)))
    est = fed(v)
    rate = observed_braking(est, "iov", 1.0, 0.0, 2.5, 4.0)
    assert est.estimate("iov").mean > -2.0  # the last second's fit lags the braking
    assert rate == pytest.approx(-2.5, abs=0.05)  # the last half second has it
    assert observed_braking(fed(10.0 - 6.0 * t), "iov", 1.0, 0.0, 2.5, 4.0) == -4.0  # clipped at the firmest


def test_bad_readings_are_ignored():
    est = fed([9.0, 8.8, 8.6, 8.4])
    est.observe(0.4, "iov", float("nan"))
    est.observe(float("inf"), "iov", 8.0)
    assert est.estimate("iov").samples == 4
    with pytest.raises(ValueError, match="window_s"):
        AccelerationEstimator(0.0)
