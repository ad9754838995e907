"""Particle belief: normalised weights, Bayes-correct marginals, and recovery from depletion."""

import logging

import numpy as np
import pytest

from cpod_common.planning.pomdp.belief import ParticleBelief, systematic_resample
from cpod_common.planning.pomdp.problems.rocksample import OBS_GOOD, SAMPLE, RockSample
from cpod_common.planning.pomdp.problems.tag import NORTH, Tag
from cpod_common.planning.pomdp.problems.tiger import HEAR_LEFT, HEAR_RIGHT, LISTEN, OPEN_LEFT, Tiger


def test_weights_stay_normalised_and_match_bayes():
    model = RockSample(7, 8)
    rng = np.random.default_rng(0)
    belief = ParticleBelief.from_model(model, rng)
    assert len(belief.states) >= 2500
    check_rock0 = SAMPLE + 1
    eff = model.efficiency[model.start_cell, 0]
    p = 0.5
    for obs in (OBS_GOOD, OBS_GOOD, 0, OBS_GOOD):
        belief.update(check_rock0, obs, rng)
        assert belief.weights.sum() == pytest.approx(1.0)
        assert np.all(belief.weights >= 0)
        like_good = eff if obs == OBS_GOOD else 1 - eff
        p = p * like_good / (p * like_good + (1 - p) * (1 - like_good))
        p_belief = belief.weights[(belief.states[:, 1] & 1) == 1].sum()
        assert p_belief == pytest.approx(p, abs=0.03)  # resampling noise only


def test_tiger_update_is_exact_and_normalised():
    model = Tiger()
    rng = np.random.default_rng(1)
    belief = ParticleBelief.from_model(model, rng)
    for obs in (HEAR_LEFT, HEAR_RIGHT, HEAR_LEFT):
        belief.update(LISTEN, obs, rng)
        assert belief.weights.sum() == pytest.approx(1.0)
    assert belief.weights[belief.states[:, 0] == 0].sum() == pytest.approx(0.85)
    belief.update(OPEN_LEFT, 2, rng)  # the tiger is re-placed: back to about 1/2
    assert belief.weights[belief.states[:, 0] == 0].sum() == pytest.approx(0.5, abs=0.05)


def test_zero_likelihood_uses_model_recovery(caplog):
    model = Tag()
    rng = np.random.default_rng(2)
    # every particle has the robot in cell 20; then report the robot in cell 0, far away
    states = np.column_stack([np.full(100, 20), rng.integers(0, 29, 100)])
    belief = ParticleBelief(model, states, np.full(100, 0.01))
    with caplog.at_level(logging.WARNING):
        belief.update(NORTH, 0, rng)
    assert belief.last_recovery == "model" and belief.num_recoveries == 1
    assert "depleted" in caplog.text
    assert belief.weights.sum() == pytest.approx(1.0)
    assert np.all(model.observation_likelihood(belief.states, NORTH, 0) == 1.0)


def test_zero_likelihood_replays_history_then_resets():
    model = RockSample(7, 8)
    rng = np.random.default_rng(3)
    rock = 0
    rx, ry = model.rock_xy[rock]
    # the rover stands on rock 0 (perfect sensor) and all particles say it is bad
    states = np.column_stack([np.full(64, ry * 7 + rx), np.arange(64) * 2])
    belief = ParticleBelief(model, states, np.full(64, 1 / 64))
    belief.update(SAMPLE + 1 + rock, OBS_GOOD, rng)  # impossible for every particle
    assert belief.last_recovery == "history"  # from the start cell the report is merely unlikely
    assert belief.weights.sum() == pytest.approx(1.0)
    belief.update(LISTEN if False else SAMPLE + 1, 7, rng)  # an observation key no state can emit
    assert belief.last_recovery == "reset"
    assert belief.num_recoveries == 2
    assert belief.weights.sum() == pytest.approx(1.0)


def test_systematic_resample_counts():
    rng = np.random.default_rng(4)
    idx = systematic_resample(np.array([0.5, 0.25, 0.25]), 8, rng)
    assert np.bincount(idx, minlength=3).tolist() == [4, 2, 2]
