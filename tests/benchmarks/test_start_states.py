"""Start-state files: written from seeds, read back into the same states and games; a wrong file is refused."""

import numpy as np
import pytest

from benchmarks import start_states
from benchmarks.despot import main, run_episode
from cpod_common.planning.pomdp.despot import DespotConfig
from cpod_common.planning.pomdp.problems import LaserTag, RockSample, Tag, Tiger

MODELS = {"rocksample(7,8)": lambda: RockSample(7, 8), "tag": Tag, "lasertag": LaserTag, "tiger": Tiger}


@pytest.mark.parametrize("problem", sorted(MODELS))
def test_states_round_trip_through_a_file(tmp_path, problem):
    model = MODELS[problem]()
    drawn = [model.sample_initial_state(np.random.default_rng([seed, 0])) for seed in range(20)]
    path = tmp_path / "starts.txt"
    start_states.write(path, problem, model, drawn)
    back = start_states.read(path, problem, model)
    assert len(back) == 20 and all(np.array_equal(a, b) for a, b in zip(drawn, back))


def test_lines_are_in_the_problems_coordinates(tmp_path):
    model = RockSample(7, 8)
    path = tmp_path / "rs.txt"
    start_states.write(path, "rocksample(7,8)", model, [np.array([3 * 7 + 0, 0b10000101])])
    assert path.read_text().splitlines()[2] == "0 3 133"  # the rover at (0, 3); rocks 0, 2 and 7 good
    tag = Tag()
    start_states.write(path, "tag", tag, [np.array([tag.floor.cell_at(5, 0), tag.floor.cell_at(9, 4)])])
    assert path.read_text().splitlines()[2] == "5 0 9 4"


def test_a_file_of_another_problem_or_a_bad_line_is_refused(tmp_path):
    model = RockSample(7, 8)
    path = tmp_path / "rs.txt"
    start_states.write(path, "rocksample(7,8)", model, [model.sample_initial_state(np.random.default_rng(0))])
    with pytest.raises(ValueError, match="not of rocksample\\(11,11\\)"):
        start_states.read(path, "rocksample(11,11)", RockSample(11, 11))
    path.write_text(path.read_text() + "9 3 1\n")  # x = 9 is off the 7 x 7 grid
    with pytest.raises(ValueError, match=":4:"):
        start_states.read(path, "rocksample(7,8)", model)
    lt = tmp_path / "lt.txt"
    lt.write_text("# cpod start states: lasertag\n4 0 1 1\n")  # (4, 0) is an obstacle
    with pytest.raises(ValueError, match="free cells"):
        start_states.read(lt, "lasertag", LaserTag())


def test_playing_a_written_file_replays_the_seeds_games(tmp_path, capsys):
    path = tmp_path / "tag.txt"
    assert main(["--problem", "tag", "--write-start-states", str(path), "--runs", "3", "--seed", "4"]) == 0
    model = Tag()
    config = DespotConfig(num_scenarios=50, max_trials=5, pruning_constant=0.01)
    for i, start in enumerate(start_states.read(path, "tag", model)):
        drawn = run_episode(model, config, 4 + i, 6)
        replayed = run_episode(model, config, 4 + i, 6, start)
        assert drawn["discounted"] == replayed["discounted"] and drawn["trials"] == replayed["trials"]
    main(["--problem", "tag", "--start-states", str(path), "--trials", "3", "--steps", "2", "--scenarios", "30"])
    out = capsys.readouterr().out
    assert "3 runs, start states of" in out and "trials per search CPU-second" in out
