"""BOC as the paper defines it (§V-B), on hand-built traces: the ego's braking episode that leads into the IOV's
stopping event, whether it begins before the IOV brakes, after it, never, or follows an unrelated brake."""

import math

import pytest

from cpod_common.runner.metrics import braking_clearance

DT = 0.1
PERIOD = 5  # steps per decision (0.5 s)


def trace(decisions: str, standing_from: int | None = None):
    """Per-step flags from one letter per decision (A, D, C), and a clearance that falls 0.1 m a step from 20 m."""
    steps = [c for c in decisions for _ in range(PERIOD)]
    braking = [c == "D" for c in steps]
    releasing = [c == "A" for c in steps]
    standing = [standing_from is not None and k >= standing_from for k in range(len(steps))]
    clearance = [20.0 - 0.1 * k for k in range(len(steps))]
    return braking, releasing, standing, clearance


def boc(decisions: str, onset_step: int | None, standing_from: int | None = None) -> float:
    return braking_clearance(onset_step, *trace(decisions, standing_from), DT)


def test_an_ego_that_brakes_before_the_iov_counts_from_its_first_decelerate():
    # DECELERATE at decision 2 (step 10), a CONSTANT, then DECELERATE on; the IOV starts braking at step 30
    assert boc("CCDCDDDDCC", onset_step=30) == pytest.approx(20.0 - 1.0)


def test_an_ego_that_brakes_after_the_iov_counts_from_its_reaction():
    assert boc("CCCCCCCDDDCC", onset_step=20) == pytest.approx(20.0 - 3.5)


def test_an_ego_that_never_brakes_has_no_boc():
    assert math.isnan(boc("CCCACCCCCC", onset_step=20))


def test_no_event_no_boc():
    assert math.isnan(boc("CCDDDDCC", onset_step=None))


def test_an_unrelated_early_brake_released_by_an_accelerate_does_not_count():
    # a brake at decision 1, released at decision 2; the ego brakes again for the IOV at decision 7
    assert boc("CDACCCCDDDCC", onset_step=30) == pytest.approx(20.0 - 3.5)


def test_an_early_brake_followed_by_a_long_pause_does_not_count_but_a_short_one_does():
    # three CONSTANT decisions (1.5 s > the 1 s pause) after the first DECELERATE end its episode
    assert boc("DCCCDDDC", onset_step=20) == pytest.approx(20.0 - 2.0)
    # two CONSTANT decisions (1 s) keep it
    assert boc("DCCDDDC", onset_step=20) == pytest.approx(20.0)


def test_standing_still_keeps_the_episode():
    # the ego brakes early, stops (standing from step 15) and waits with CONSTANT until the IOV brakes at step 40
    assert boc("DDDCCCCCCDC", onset_step=40, standing_from=15) == pytest.approx(20.0)
    # the same without standing: the long pause ends the early episode; the DECELERATE at decision 9 counts
    assert boc("DDDCCCCCCDC", onset_step=40) == pytest.approx(20.0 - 4.5)
