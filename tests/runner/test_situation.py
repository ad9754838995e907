"""The situation audit's pure logic: braking episodes and the IOV's event from its true speed, first sights and the
information lead."""

import math

from cpod_common.runner.situation import SituationAudit, braking_episodes, find_iov_event

DT = 0.1


def ramp(*segments):
    """A speed series from (steps, acceleration [m/s²]) segments, starting at 6 m/s, floored at 0."""
    v = [6.0]
    for steps, acc in segments:
        for _ in range(steps):
            v.append(max(v[-1] + acc * DT, 0.0))
    return v


def test_braking_episodes_merge_short_gaps_and_end_at_the_lowest_speed():
    v = ramp((10, 0.0), (5, -2.0), (2, 0.0), (5, -2.0), (10, 0.0))
    assert braking_episodes(v, DT) == [(10, 22)]  # a 0.2 s pause inside one episode
    v = ramp((10, 0.0), (5, -2.0), (6, 0.0), (5, -2.0))
    assert braking_episodes(v, DT) == [(10, 15), (21, 26)]


def test_the_event_is_the_first_big_enough_braking_that_ends_after_the_first_sight():
    # a small early slowing (0.4 m/s off), then a stop for the obstacle first seen at tick 20
    v = ramp((5, 0.0), (4, -1.0), (15, 0.0), (30, -3.0), (10, 0.0))
    event = find_iov_event(v, DT, first_sight_tick=20)
    assert (event.onset_tick, event.event_tick) == (24, 43)  # 5.6 m/s off at 3 m/s², standing from tick 43
    assert abs(event.speed_drop_mps - 5.6) < 1e-9
    assert find_iov_event(v, DT, first_sight_tick=None) is None
    assert find_iov_event(ramp((50, 0.0)), DT, first_sight_tick=3) is None  # it never brakes


def test_an_iov_braking_before_it_sees_shows_as_an_onset_before_the_first_sight():
    v = ramp((5, 0.0), (30, -1.0), (10, 0.0))  # braking from tick 5, obstacle first seen at tick 20
    event = find_iov_event(v, DT, first_sight_tick=20)
    assert event.onset_tick == 5 < 20


def test_first_sights_and_the_information_lead():
    audit = SituationAudit("ego", "iov", ("hidden",), DT)
    for k in range(60):
        audit.observe_maps(k, ["iov"] + (["hidden"] if k >= 45 else []), ["ego"] + (["hidden"] if k >= 20 else []))
    for v in ramp((22, 0.0), (20, -3.0), (18, 0.0)):
        audit.observe_iov_speed(v)
    s = audit.summary()
    assert s["obstacle"] == "hidden"
    assert (s["iov_first_sight_s"], s["ego_first_sight_s"], s["info_lead_s"]) == (2.0, 4.5, 2.5)
    assert (s["iov_brake_onset_s"], s["iov_event_s"]) == (2.2, 4.2)
    assert s["first_seen_by_ego_s"] == {"hidden": 4.5, "iov": 0.0}


def test_an_obstacle_the_ego_never_sees_has_an_infinite_lead_and_one_nobody_sees_none():
    audit = SituationAudit("ego", "iov", ("front",), DT)
    audit.observe_maps(0, ["iov"], ["front"])
    assert audit.summary()["info_lead_s"] == math.inf
    nobody = SituationAudit("ego", "iov", ("front",), DT)
    nobody.observe_maps(0, ["iov"], [])
    assert nobody.summary()["info_lead_s"] is None and nobody.summary()["iov_first_sight_s"] is None


def reacts(speeds, iov_sight, ego_sight, ticks=80):
    audit = SituationAudit("ego", "iov", ("hidden",), DT)
    for k in range(ticks):
        audit.observe_maps(k, ["hidden"] if ego_sight is not None and k >= ego_sight else [],
                           ["hidden"] if iov_sight is not None and k >= iov_sight else [])
    for v in speeds:
        audit.observe_iov_speed(v)
    return audit.summary()["iov_reacts_before_ego_sight"]


def test_whether_the_iovs_motion_gives_the_hazard_away_before_the_ego_sees_it():
    stops = ramp((22, 0.0), (20, -3.0), (38, 0.0))  # brakes from tick 22, 6 m/s off
    assert reacts(stops, iov_sight=20, ego_sight=45) is True  # onset 22 in [20, 45)
    assert reacts(stops, iov_sight=20, ego_sight=None) is True  # the ego never sees it
    assert reacts(stops, iov_sight=22, ego_sight=45) is True  # an onset at the first sight counts
    assert reacts(stops, iov_sight=20, ego_sight=22) is False  # the ego sees it as the IOV starts braking
    assert reacts(stops, iov_sight=30, ego_sight=50) is False  # braking before its own sight: for something else
    assert reacts(ramp((22, 0.0), (3, -3.0), (55, 0.0)), iov_sight=20, ego_sight=45) is False  # 0.9 m/s off: no event
    assert reacts(ramp((80, 0.0)), iov_sight=20, ego_sight=45) is False  # it drives on
    assert reacts(stops, iov_sight=None, ego_sight=45) is None  # the IOV never saw it
