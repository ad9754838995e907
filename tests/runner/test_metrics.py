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


# ------------------------------------------------------------------------------------------ the whole recorder
from cpod_common.runner.metrics import RunRecorder  # noqa: E402


def drive(rec: RunRecorder, decisions: str, *, iov_speeds=None, ego_sees=None, iov_sees=None, gaps=None,
          ego_step_m: float = 0.5, contacts=None, goal_at: int | None = None) -> RunRecorder:
    """Feed ``rec`` one step per letter of ``decisions`` (one a step): the maps of tick k (``ego_sees`` and
    ``iov_sees``: {vehicle: first tick}), then the step, ending at tick k + 1, with the IOV's speed
    ``iov_speeds[k + 1]``, the footprint gaps ``gaps(k)`` and the contacts ``contacts.get(k, ())``."""
    n = len(decisions)
    iov_speeds = iov_speeds or [6.0] * (n + 1)
    rec.start(iov_speeds[0], ego_s=10.0)
    for k, c in enumerate(decisions):
        rec.observe_maps(k, {"ego": _map([v for v, t in (ego_sees or {}).items() if k >= t]),
                             "iov": _map([v for v, t in (iov_sees or {}).items() if k >= t])})
        rec.observe(k + 1, 20.0 - 0.1 * k, 0.0, ({"D": "DECELERATE", "A": "ACCELERATE"}.get(c, "CONSTANT"), "DEACTIVE"),
                    k % PERIOD == 0, goal_at is not None and k + 1 >= goal_at, 6.0, iov_speeds[k + 1])
        rec.observe_footprints(gaps(k) if gaps else {}, 10.0 + ego_step_m * (k + 1), (contacts or {}).get(k, ()))
    return rec


def _map(ids):
    from types import SimpleNamespace

    return SimpleNamespace(objects=[SimpleNamespace(id=v) for v in ids])


def recorder(hazards=None) -> RunRecorder:
    return RunRecorder("ego", "iov", ("hidden",), DT, hazards=hazards)


def test_a_hazard_the_iov_never_stops_for_has_a_hazard_boc_and_no_paper_boc():
    # the IOV sees the crossing car at tick 20 and drives on at 6 m/s; the ego sees it at tick 40 and brakes
    # from step 25 (its 6th decision), its footprint gap to it falling 0.2 m a step from 30 m
    rec = drive(recorder(), "C" * 25 + "D" * 30, iov_sees={"hidden": 20}, ego_sees={"hidden": 40},
                gaps=lambda k: {"iov": 5.0, "hidden": 30.0 - 0.2 * k})
    s = rec.summary(0)
    assert math.isnan(s["boc_m"])  # the paper's: the IOV has no stopping event
    assert s["hazard"] == "hidden" and s["situation"]["iov_event_s"] is None
    assert s["hazard_boc_m"] == pytest.approx(30.0 - 0.2 * 25) == s["hazard_boc_by_user_m"]["hidden"]
    assert s["hazard_clearance_m"] == pytest.approx(30.0 - 0.2 * 54)
    assert s["clearance_by_user_m"] == {"hidden": pytest.approx(30.0 - 0.2 * 54), "iov": 5.0}
    assert s["situation"]["iov_reacts_before_ego_sight"] is False  # nothing in its motion gives the car away


def test_the_hazard_boc_counts_from_the_egos_own_sight_when_the_iov_never_saw_it():
    gaps = (lambda k: {"iov": 5.0, "hidden": 30.0 - 0.2 * k})
    # an early brake released before the ego's sight at tick 30 does not count; the one from step 35 does
    rec = drive(recorder(), "DDDDDA" + "C" * 29 + "D" * 10, ego_sees={"hidden": 30}, gaps=gaps)
    assert rec.summary(0)["hazard_boc_m"] == pytest.approx(30.0 - 0.2 * 35)
    assert rec.summary(0)["situation"]["iov_reacts_before_ego_sight"] is None
    # nobody sees it: no onset, no hazard BOC, though the ego brakes
    assert math.isnan(drive(recorder(), "D" * 20, gaps=gaps).summary(0)["hazard_boc_m"])
    # seen, and the ego never brakes after: none either
    assert math.isnan(drive(recorder(), "D" * 5 + "A" * 20, ego_sees={"hidden": 10}, gaps=gaps).summary(0)["hazard_boc_m"])


def test_an_ego_that_never_reaches_its_goal_still_shows_its_progress():
    rec = drive(recorder(), "C" * 100, ego_step_m=0.5)
    s = rec.summary(0)
    assert math.isnan(s["time_to_goal_s"])
    assert s["distance_m"] == pytest.approx(50.0)  # 100 steps of 0.5 m
    assert s["mean_speed_mps"] == pytest.approx(50.0 / 10.0)  # over 10 s simulated
    done = drive(recorder(), "C" * 40, goal_at=30).summary(0)
    assert done["time_to_goal_s"] == pytest.approx(3.0) and done["distance_m"] == pytest.approx(20.0)


def test_collision_pairs_are_named_once_each_and_the_egos_touches_listed():
    contacts = {5: [("iov", "hidden")], 6: [("iov", "hidden")], 7: [("hidden", "ego"), ("iov", "hidden")],
                9: [("ego", "hidden")]}
    rec = drive(recorder(), "C" * 12, contacts=contacts,
                gaps=lambda k: {"iov": 3.0, "hidden": -0.4 if k in (7, 9) else 1.0})
    s = rec.summary(2)
    assert s["collision_pairs"] == ["ego-hidden", "hidden-iov"]
    assert s["collided_with"] == ["hidden"]
    assert s["hazard_clearance_m"] == pytest.approx(-0.4)  # a collision's clearance is negative
    clean = drive(recorder(), "C" * 12, gaps=lambda k: {"iov": 3.0, "hidden": 1.0}).summary(0)
    assert clean["collision_pairs"] == [] and clean["collided_with"] == []


def test_the_audit_chooses_its_hazard_among_the_hazards_given():
    gaps = (lambda k: {"iov": 5.0, "hidden": 30.0 - 0.2 * k, "crossing": 12.0 - 0.1 * k})
    # the IOV sees the crossing car (a hazard that is no obstacle) before the obstacle
    rec = drive(recorder(hazards=("hidden", "crossing")), "C" * 10 + "D" * 10,
                iov_sees={"crossing": 3, "hidden": 8}, gaps=gaps)
    s = rec.summary(0)
    assert s["hazard"] == "crossing" == s["situation"]["obstacle"]
    assert s["hazard_clearance_m"] == pytest.approx(12.0 - 0.1 * 19)
    assert s["hazard_boc_by_user_m"] == {"hidden": pytest.approx(30.0 - 0.2 * 10), "crossing": pytest.approx(11.0)}
    # by default the hazards are the obstacles
    assert recorder().hazards == ("hidden",)
    assert drive(recorder(), "C" * 5, iov_sees={"crossing": 0}, gaps=gaps).summary(0)["hazard"] == "hidden"


def test_the_hazards_are_the_vehicles_marked_so_else_the_obstacles(t_junction):
    from types import SimpleNamespace as V

    from cpod_common.runner.simulation import hazards_of

    assert hazards_of(t_junction) == ("hidden",)  # a file without the hazard key: its obstacles (the loader's default)
    marked = V(vehicles=[V(id="ego", role="ego", hazard=False), V(id="iov", role="iov", hazard=False),
                         V(id="front", role="obstacle", hazard=False), V(id="walker", role="obstacle", hazard=True)])
    assert hazards_of(marked) == ("walker",)
