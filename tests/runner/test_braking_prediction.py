"""``python -m cpod_common.runner.braking_prediction``: the prediction error of observed vehicles' speeds and the
braking detector's record, on the driver model (no planner mode): the bookkeeping on hand-made traces, the shadow
ego's search inputs, bad flags, and a short real run."""

import math

import numpy as np
import pytest

from cpod_common.planning.ego_agent import EgoAgent
from cpod_common.runner import braking_prediction as bp
from cpod_common.world.truth import World

DT = 0.1
STEP_TICKS = 5  # 0.5 s model steps


def trace(truth, decisions, ticks=None, has_column=True) -> bp.Trace:
    n = len(next(iter(truth.values())))
    ticks = list(range(0, n, STEP_TICKS)) if ticks is None else ticks
    return bp.Trace(DT, STEP_TICKS, bp.HORIZON_STEPS, truth, ticks,
                    [bp.VehicleDecision(*d) for d in decisions], has_column)


def test_rms_and_bias_per_horizon_and_subset_leave_out_horizons_past_the_end():
    truth = {"a": [10.0] * 60}  # ticks 0..59
    st = bp.PredictionStats()
    st.add_trace(trace(truth, [
        (0, "a", (11.0, 9.0, 10.0), False, False),   # errors +1, -1, 0 at 1, 2, 3 s
        (5, "a", (10.0, 12.0, 10.0), True, True),    # 0, +2, 0; counted among the braking ones too
        (40, "a", (13.0, 0.0, 0.0), False, False),   # tick 50 is in the trial; 60 and 70 are not
    ]))
    e = st.errors["all"]
    assert list(e.n) == [3, 2, 2]
    np.testing.assert_allclose(e.rms(), [math.sqrt((1 + 0 + 9) / 3), math.sqrt((1 + 4) / 2), 0.0])
    np.testing.assert_allclose(e.bias(), [(1 + 0 + 3) / 3, (-1 + 2) / 2, 0.0])
    b = st.errors["braking"]
    assert list(b.n) == [1, 1, 1]
    np.testing.assert_allclose(b.rms(), [0.0, 2.0, 0.0])
    np.testing.assert_allclose(b.bias(), [0.0, 2.0, 0.0])
    assert list(st.errors["braking by the defaults"].n) == list(b.n)  # no reference given: its own
    other = bp.PredictionStats()
    other.add_trace(trace(truth, [(0, "a", (11.0, 9.0, 10.0), False, False)]), reference={(0, "a")})
    assert list(other.errors["braking"].n) == [0, 0, 0] and list(other.errors["braking by the defaults"].n) == [1, 1, 1]
    assert list(st.errors["truly braking"].n) == [0, 0, 0]  # the speed never falls
    assert np.isnan(st.errors["truly braking"].rms()).all()
    # the constant speed is never braking: the braking column at tick 5 is the one false alarm in 2 decisions
    # that have the 0.5 s of history (tick 0 has none)
    assert (st.false_alarms, st.not_braking) == (1, 2) and st.false_alarm_share == 0.5


def braking_truth(onset: int, end: int, n: int = 80, v0: float = 10.0, rate_mps2: float = 1.0) -> list[float]:
    """Constant ``v0``, then falling at ``rate_mps2`` from tick ``onset`` to ``end``, then constant."""
    v = [v0] * n
    for k in range(onset + 1, n):
        v[k] = v0 - rate_mps2 * DT * (min(k, end) - onset)
    return v


def test_truly_braking_is_a_fall_of_an_eighth_of_a_metre_per_second_over_half_a_second():
    v = braking_truth(20, 40)
    assert bp.truly_braking(v, 3, DT) is None  # not 0.5 s of history yet
    assert bp.truly_braking(v, 20, DT) is False
    assert bp.truly_braking(v, 22, DT) is True  # 0.2 m/s off in the last 0.5 s
    assert bp.truly_braking(v, 43, DT) is True and bp.truly_braking(v, 44, DT) is False  # 0.2, then 0.1 m/s off
    slow = [10.0 - 0.02 * k for k in range(40)]  # 0.2 m/s² falls only 0.1 m/s in 0.5 s: not braking
    assert bp.truly_braking(slow, 30, DT) is False
    assert bp.braking_onsets(v, DT) == [(20, 40)]  # 2 m/s off: an onset
    assert bp.braking_onsets(braking_truth(20, 25), DT) == []  # 0.5 m/s off: too little to count


def test_the_delay_runs_from_each_true_onset_to_the_first_decision_with_a_braking_column():
    truth = {"seen": braking_truth(20, 40), "missed": braking_truth(22, 40), "late": braking_truth(20, 40),
             "hidden": braking_truth(20, 40), "calm": [10.0] * 80}
    decisions = []
    for k in range(0, 80, STEP_TICKS):
        pred = (10.0, 10.0, 10.0)
        seen = 30 <= k <= 40
        decisions.append((k, "seen", pred, seen, seen))  # onset 20 (a decision), column from 30: 1.0 s
        decisions.append((k, "missed", pred, False, False))  # onset 22, observed at 25, never a column
        decisions.append((k, "calm", pred, k == 10, k == 10))  # a false alarm, and no onset
        if k >= 25:
            hidden = k <= 40
            decisions.append((k, "hidden", pred, hidden, hidden))  # not observed at tick 20: not counted
        # the column comes only after the episode's end (40) and its 1 s window: not this onset's detection
        decisions.append((k, "late", pred, k == 55, k == 55))
    st = bp.PredictionStats()
    t = trace(truth, decisions)
    st.add_trace(t)
    delays = bp.onset_delays(t)
    assert sorted(delays) == [pytest.approx(1.0), math.inf, math.inf]  # seen; late and missed never
    assert st.detected == 1 and len(st.delays_s) == 3 and st.median_delay_s == math.inf
    assert st.false_alarms == 1 + 1  # calm at tick 10; late at tick 55 (its speed stopped falling at 40)
    # without a column (brake_hold_s = 0) the detector's record is not reported; the errors still are
    none = bp.PredictionStats()
    none.add_trace(trace(truth, [(d[0], d[1], d[2], d[3], False) for d in decisions], has_column=False))
    assert not none.has_column and none.false_alarms == 0 and none.detected == 0
    assert "no braking column" in bp.render_stats("x", [bp.Setting("defaults")], {bp.Setting("defaults"): none})
    merged = bp.PredictionStats()
    merged.merge(st)
    merged.merge(st)
    assert merged.false_alarms == 4 and len(merged.delays_s) == 6 and list(merged.errors["all"].n) == [
        2 * int(n) for n in st.errors["all"].n]


def test_set_gives_one_row_per_value_of_a_model_field():
    rows = bp.settings_of([bp.parse_set("brake_hold_s=0,1,inf"), bp.parse_set("brake_z=2.5")])
    assert [r.label for r in rows] == ["defaults", "brake_hold_s=0", "brake_hold_s=1", "brake_hold_s=inf",
                                       "brake_z=2.5"]
    assert rows[3].overrides == (("brake_hold_s", math.inf),)


def test_rows_equal_to_the_defaults_are_computed_once(single_lane):
    rows = bp.settings_of([bp.parse_set("brake_hold_s=0,inf")])
    same = bp.distinct(single_lane, rows)
    assert same[rows[2]] == rows[0] and same[rows[1]] == rows[1]  # inf is the default
    assert "brake_hold_s" not in single_lane.planner.get("model", {})  # the scenario itself is left as it was
    assert rows[1].scenario(single_lane).planner["model"]["brake_hold_s"] == 0.0


def test_the_shadow_searches_from_what_a_planning_ego_searches_from(single_lane):
    """The first decision's inputs, fed the same frame: the shadow's are the cpwo ego's, particle for particle."""
    drawn = single_lane.draw(2)
    frame = World(single_lane, drawn).sensor_frames()["ego"]
    ego = EgoAgent(single_lane, drawn.vehicles["ego"], mode="cpwo", seed=2)
    shadow = bp.ShadowEgo(single_lane, drawn.vehicles["ego"], mode="cpwo", seed=2)
    ego.act(frame)
    shadow.act(frame)
    assert ego.last_decision is not None and shadow.last_decision is None  # the shadow never searched
    np.testing.assert_array_equal(ego.last_search.particles, shadow.last_search.particles)
    assert ego.last_search.config == shadow.last_search.config


def run(argv) -> int:
    with pytest.raises(SystemExit) as e:
        raise SystemExit(bp.main(argv))
    return e.value.code


def test_bad_flags_are_named_in_one_line(capsys):
    for argv, named in ((["--seeds", "two"], "--seeds"), (["--seeds", "5-2"], "--seeds"),
                        (["--set", "brake_hold"], "--set"), (["--set", "warp=1"], "'warp'"),
                        (["--set", "brake_z=2,high"], "'high'"), (["--set", "brake_z=nan"], "brake_z"),
                        (["--set", "step_s=1"], "step_s"),
                        (["--scenario", "/nonexistent/road.toml"], "road.toml"),
                        (["--scenario", "single_lane", "--scenario", "nowhere"], "nowhere")):
        assert run(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "braking_prediction: error:" in err and named in err, (argv, err)


def test_a_short_real_run_gives_finite_numbers_and_the_same_again(capsys, single_lane):
    rows = bp.settings_of([bp.parse_set("brake_hold_s=0")])
    stats, same, _ = bp.scenario_stats(single_lane, range(2), rows)
    default, off = stats[rows[0]], stats[rows[1]]
    for st in (default, off):
        for name in bp.SUBSETS:
            e = st.errors[name]
            assert (e.n > 0).all() and np.isfinite(e.rms()).all() and np.isfinite(e.bias()).all(), name
    # the same vehicle-decisions either way: the settings change the prediction, not what the ego observed
    assert list(default.errors["all"].n) == list(off.errors["all"].n)
    assert list(default.errors["braking"].n) == list(off.errors["braking"].n)
    assert default.has_column and not off.has_column
    assert 0 <= default.false_alarms <= default.not_braking and len(default.delays_s) >= 1
    # a braking IOV goes on braking: the term predicts it better than the speed alone, 2 s ahead
    assert default.errors["braking"].rms()[1] < off.errors["braking"].rms()[1]
    argv = ["--scenario", "single_lane", "--seeds", "0", "--set", "brake_hold_s=0"]
    assert bp.main(argv) == 0
    out = capsys.readouterr().out
    assert "single_lane:" in out and "brake_hold_s=0  no braking column" in out
    assert bp.main(argv) == 0
    assert capsys.readouterr().out == out  # deterministic
