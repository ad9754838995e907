"""``python -m cpod_common.runner.map_value``: the map's value at every decision of a trial, searched beside the
trial (which decides as it would without it); bad flags get an error that names them."""

import argparse
import dataclasses

import pytest

from cpod_common.planning.map_value import MapValue
from cpod_common.runner import map_value
from cpod_common.runner.service_agents import make_agents
from cpod_common.runner.simulation import Simulation
from cpod_common.world import scenarios


def test_seed_ranges_and_their_errors():
    assert list(map_value.seed_range("3")) == [3]
    assert list(map_value.seed_range("0-2")) == [0, 1, 2]
    for bad in ("x", "5-2", "1-y"):
        with pytest.raises(argparse.ArgumentTypeError, match=repr(bad)):
            map_value.seed_range(bad)


def exit_code(argv) -> int:
    with pytest.raises(SystemExit) as e:
        raise SystemExit(map_value.main(argv))
    return e.value.code


def test_bad_flags_are_named_in_one_line(capsys):
    for argv, named in ((["--seeds", "two"], "--seeds"), (["--seeds", "5-2"], "--seeds"),
                        (["--trials", "0"], "--trials"), (["--trials", "many"], "--trials"),
                        (["--search-seeds", "1"], "--search-seeds"), (["--search-seeds", "six"], "--search-seeds"),
                        (["--occlusion", "psychic"], "psychic"),
                        (["--scenario", "/nonexistent/road.toml"], "road.toml")):
        assert exit_code(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "map_value: error:" in err and named in err, err


def test_the_value_is_searched_beside_the_trial_which_decides_as_without_it():
    sc = scenarios.load("single_lane")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, max_time=2.5))
    rows = map_value.trial_values(sc, 3, trials=60, search_seeds=2)
    drawn = sc.draw(3)
    plain = Simulation(sc, 3, agents=make_agents(sc, drawn, "cpod", 3), trial=drawn).run().decisions
    assert [(r.t, r.a_acc, r.a_cpod) for r in rows] == [(d.t, d.a_acc, d.a_cpod) for d in plain]
    assert len(rows) >= 5 and all(isinstance(r.value, MapValue) for r in rows)  # an IOV ahead at every decision
    assert all(len(r.value.seeds) == 2 and r.value.trials == 60 and r.seconds > 0.0 for r in rows)


def row(t, active, deactive):
    return map_value.DecisionValue(t, "CONSTANT", "DEACTIVE", MapValue((0, 1, 2), active, deactive, 400), 1.5)


def test_a_decision_is_flagged_where_its_mean_exceeds_the_price_by_two_standard_errors():
    sure = row(4.0, (1.0, 1.1, 0.9), (0.0, 0.0, 0.0))  # +1.0 +- 0.058
    unsure = row(4.5, (0.0, 0.6, 1.2), (0.0, 0.0, 0.0))  # +0.6 +- 0.35: above the price, not by 2 SE
    below = row(5.0, (0.0, 0.01, -0.01), (0.0, 0.0, 0.0))
    assert map_value.above_price(sure.value, 0.5) and not map_value.above_price(unsure.value, 0.5)
    line = map_value.decision_line(7, sure, 0.5)
    assert line.startswith("seed 7 t=  4.0 CONSTANT") and "+1.000 ± 0.058" in line and line.endswith("ABOVE")
    assert "seeds +1.000 +1.100 +0.900" in line and "price 0.5" in line
    assert "ABOVE" not in map_value.decision_line(7, unsure, 0.5)
    pinned = map_value.DecisionValue(5.5, "CONSTANT", "DEACTIVE", None, 0.0)
    assert map_value.decision_line(7, pinned, 0.5).endswith("no IOV to ask")
    summary = map_value.trial_line(7, [sure, unsure, below, pinned], 0.5)
    assert summary == ("seed 7: largest +1.000 ± 0.058 at t=4.0 s; 1 of 3 decisions with an IOV above the price "
                       "by 2 SE (4 decisions); 1.50 s a decision")
    assert map_value.trial_line(7, [pinned], 0.5) == "seed 7: no decision had an IOV to ask (1 decisions)"
