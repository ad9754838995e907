"""``python -m cpod_common.runner.map_value``: the map's value at every decision of a trial, searched beside the
trial (which decides as it would without it); bad flags get an error that names them."""

import argparse
import dataclasses

import pytest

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
                        (["--occlusion", "psychic"], "psychic"),
                        (["--scenario", "/nonexistent/road.toml"], "road.toml")):
        assert exit_code(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "map_value: error:" in err and named in err, err


def test_the_value_is_searched_beside_the_trial_which_decides_as_without_it():
    sc = scenarios.load("single_lane")
    sc = dataclasses.replace(sc, sim=dataclasses.replace(sc.sim, max_time=2.5))
    rows = map_value.trial_values(sc, 3, trials=60)
    drawn = sc.draw(3)
    plain = Simulation(sc, 3, agents=make_agents(sc, drawn, "cpod", 3), trial=drawn).run().decisions
    assert [(r[0], r[1], r[2]) for r in rows] == [(d.t, d.a_acc, d.a_cpod) for d in plain]
    assert len(rows) >= 5 and all(isinstance(r[3], float) and isinstance(r[4], float) for r in rows)  # IOV ahead
