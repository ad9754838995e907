"""``python -m cpod_common.runner.traffic_prior``: the occluded-traffic prior by the likelihood of the unseen
traffic on the driver model (no planner, no mode): the closed-form density, the weights, the switch rate, the
window it counts in (the one the planner draws from), bad flags, and a short real run."""

import dataclasses
import math
import re
import tomllib

import numpy as np
import pytest

from cpod_common.planning.occluded_traffic import STEP_M
from cpod_common.runner import traffic_prior as tp
from cpod_common.world import scenarios
from cpod_common.world.intention import Intention

S, H, N, A = (int(i) for i in (Intention.STOPPING, Intention.HESITATING, Intention.NORMAL, Intention.AGGRESSIVE))


def evidence(decisions) -> tp.LaneEvidence:
    ev = tp.LaneEvidence("road")
    for mass, unseen in decisions:
        ev.add(mass, unseen)
    return ev


def profile(w, counts, mass, alpha):
    """The weights' objective, written out: Σ (n + α) log w − N log Σ w G."""
    return float((counts + alpha) @ np.log(w) - counts.sum() * math.log(w @ mass))


def test_the_density_for_fixed_weights_is_n_over_the_expected_mass():
    ev = evidence([((100.0, 100.0, 100.0, 100.0), [(N, 1.0), (S, 0.5)]),
                   ((50.0, 0.0, 150.0, 50.0), [(N, 0.8)]),
                   ((0.0, 0.0, 0.0, 0.0), [])])
    assert ev.decisions == 3 and ev.n == 3 and list(ev.counts) == [1, 0, 2, 0] and ev.floored == 0
    assert list(ev.mass_m) == [150.0, 100.0, 250.0, 150.0]
    w = np.array([0.2, 0.1, 0.6, 0.1])
    rho = tp.density_for(w, ev.n, ev.mass_m)
    assert rho == pytest.approx(1000.0 * 3 / (0.2 * 150 + 0.1 * 100 + 0.6 * 250 + 0.1 * 150))  # [1/km]
    best = ev.log_likelihood(rho, w)
    assert best == pytest.approx(3 * math.log(rho / 1000) + math.log(0.2) + 2 * math.log(0.6)
                                 + math.log(0.5) + math.log(0.8) - rho / 1000 * 205.0)
    assert all(ev.log_likelihood(rho * f, w) < best for f in (0.5, 0.9, 1.1, 2.0))
    assert tp.density_for(w, 0, ev.mass_m) == 0.0  # nothing unseen ever: no stream


def test_all_unseen_vehicles_stopping_give_stopping_the_weight():
    mass = np.array([400.0, 400.0, 400.0, 400.0])
    counts = np.array([30, 0, 0, 0])
    w = tp.fit_weights(counts, mass, pseudo_count=1.0)
    assert w.sum() == pytest.approx(1.0) and w[S] > 0.85 and np.all(w[[H, N, A]] > 0)  # never seen: small, not 0
    assert tp.fit_weights(counts, mass, pseudo_count=0.0)[S] == 1.0
    assert tp.density_for(w, 30, mass) == pytest.approx(1000.0 * 30 / 400.0)  # the fields are alike: N / G


def test_the_weights_maximise_the_profile_and_without_pseudo_counts_are_n_over_g():
    mass = np.array([120.0, 300.0, 900.0, 40.0])
    counts = np.array([4, 1, 20, 0])
    rate = counts / mass
    assert np.allclose(tp.fit_weights(counts, mass, 0.0), rate / rate.sum())  # each intention's n_ι / G_ι
    rng = np.random.default_rng(0)
    for alpha in (0.5, 1.0, 3.0):
        w = tp.fit_weights(counts, mass, alpha)
        best = profile(w, counts, mass, alpha)
        assert all(profile(other, counts, mass, alpha) < best for other in rng.dirichlet(np.ones(4), 300))
        assert all(profile(other, counts, mass, alpha) < best
                   for other in (w + 1e-3 * d for d in np.eye(4) - 0.25) )  # and near it, every way
    ev = evidence([(mass, [(N, 1.0)] * 20 + [(S, 1.0)] * 4 + [(H, 0.0)])])  # one at a cleared point: floored
    assert ev.floored == 1 and math.isfinite(ev.log_likelihood(10.0, (0.2, 0.1, 0.6, 0.1)))
    assert ev.log_likelihood(10.0, (0.2, 0.0, 0.8, 0.0)) == -math.inf  # an intention seen but weighed 0


def test_the_switch_rate_counts_the_known_switch(single_lane):
    trial = single_lane.draw(0)
    front = dataclasses.replace(trial.vehicles["front"], switch_time=1.2, switch_to=Intention.STOPPING)
    trial = dataclasses.replace(trial, vehicles={**trial.vehicles, "front": front})
    assert tp.switch_counts(trial, ["iov", "front"], 3.0, 0.5) == (1, 12)
    assert tp.switch_counts(trial, ["iov", "front"], 1.0, 0.5) == (0, 4)  # not yet
    short = dataclasses.replace(single_lane, sim=dataclasses.replace(single_lane.sim, max_time=3.0))
    one = tp.trial_evidence(tp.BeliefParts(short), 0, trial=trial)  # the whole trial on the driver model
    assert (one.switches, one.vehicle_steps) == (1, 12)


def test_the_window_is_the_one_the_planner_draws_from(t_junction):
    """The field's mass the tool counts gives the planner's own existence probability, 1 - exp(-Λ)."""
    parts = tp.BeliefParts(t_junction)
    belief = parts.belief()
    ego = t_junction.network.routes[t_junction.ego.route]
    for s in (40.0, 60.0, 75.0):
        x, y, _ = ego.point_at(s)
        belief.update(0.5, [parts.unseen.view_of(ego.id, s, [])])
        lane = belief.lanes[0]
        near = tp._window(lane, t_junction.network, ego.id, s, (float(x), float(y)), 100.0)
        mass = lane.f[:, near].sum(axis=1) * STEP_M
        (h,) = belief.sample(np.random.default_rng(0), 4, s, (float(x), float(y)), 100.0)
        spec = t_junction.traffic[0]
        lam = spec.density_per_km / 1000.0 * float(np.asarray(spec.intentions) @ mass)
        assert h.existence == pytest.approx(1.0 - math.exp(-lam)) and 0.0 < h.existence < 1.0


def exit_code(argv) -> int:
    with pytest.raises(SystemExit) as e:
        raise SystemExit(tp.main(argv))
    return e.value.code


def test_bad_flags_are_named_in_one_line(capsys, tmp_path):
    text = (scenarios.resolve("single_lane")).read_text()
    bare = tmp_path / "no_traffic.toml"
    bare.write_text(re.sub(r"\[\[traffic\]\]\n(.+\n)+", "", text))
    for argv, named in ((["--seeds", "two"], "--seeds"), (["--seeds", "5-2"], "--seeds"),
                        (["--reach-m", "0"], "--reach-m"), (["--reach-m", "far"], "--reach-m"),
                        (["--pseudo-count", "-1"], "--pseudo-count"), (["--pseudo-count", "nan"], "--pseudo-count"),
                        (["--scenario", "/nonexistent/road.toml"], "road.toml"),
                        (["--scenario", str(bare)], "no [[traffic]]")):
        assert exit_code(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "traffic_prior: error:" in err and named in err, (argv, err)


def test_a_short_real_run_gives_a_finite_density_and_a_snippet_the_loader_takes(capsys, single_lane):
    assert tp.main(["--scenario", "single_lane", "--seeds", "0-2"]) == 0
    out = capsys.readouterr().out
    prior = tp.traffic_prior(single_lane, range(3))
    (fit,) = prior.lanes
    ev = fit.evidence
    # the IOV hides the front vehicle for the whole trial, within reach until it has driven on: nearly one a decision
    assert 0.8 * ev.decisions < ev.n <= ev.decisions and ev.decisions > 60
    assert 0.5 * fit.current[0] < fit.density_per_km < 2.0 * fit.current[0]  # near the 100 seeds' fit in the file
    assert 0.0 < prior.switch_rate < 0.1 and prior.switches == 6  # the front's stop and its start again, a trial
    assert f"density {fit.density_per_km:.2f} /km" in out
    snippet = out[out.index("# chosen by the likelihood"):]
    assert "development seeds 0-2 (python -m cpod_common.runner.traffic_prior --scenario single_lane --seeds 0-2)" \
        in snippet
    raw = tomllib.loads(scenarios.resolve("single_lane").read_text())
    raw.update(tomllib.loads(snippet))
    chosen = scenarios.from_data(raw, scenarios.resolve("single_lane"))
    assert chosen.traffic[0].density_per_km == pytest.approx(fit.density_per_km, abs=0.05)
    assert chosen.planner["model"]["intention_switch"] == pytest.approx(prior.switch_rate, abs=1e-4)
    assert tp.main(["--scenario", "single_lane", "--seeds", "0-2"]) == 0
    assert capsys.readouterr().out == out  # deterministic
    few = tp.traffic_prior(single_lane, range(1), reach_m=5.0)  # the front is never within 5 m: no stream
    assert few.lanes[0].evidence.n == 0 and few.lanes[0].density_per_km == 0.0
