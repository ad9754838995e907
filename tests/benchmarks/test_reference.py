"""The reference tool: its log figures, and the hook it adds to a checkout (the C++ build itself is not run here)."""

import numpy as np
import pytest

from benchmarks import reference

STEP = """-----------------------------------Round 0 Step {i}-----------------------------------
INFO: Time (CPU s): path / expansion / backup / total = 0.01 / 0.9 / 0.003 / {cpu}
INFO: Trials: no. / max length = {trials} / 21
"""


def log(steps, total=None):
    text = "".join(STEP.format(i=i, cpu=c, trials=n) for i, (c, n) in enumerate(steps))
    return text + ("" if total is None else f"Total discounted reward = {total}\nTotal undiscounted reward = 7\n")


def test_a_log_gives_all_trials_over_all_trial_loop_seconds():
    fig = reference.parse_log(log([(1.0, 600), (0.5, 100)], total=-4.25))
    assert (fig.steps, fig.trials, fig.returns) == (2, 700, [-4.25])
    assert fig.trials_per_cpu_second == pytest.approx(700 / 1.5)  # not the mean of the steps' rates (466.7)
    both = fig + reference.parse_log(log([(2.0, 100)], total=3.0))
    assert both.trials_per_cpu_second == pytest.approx(800 / 3.5) and both.returns == [-4.25, 3.0]


@pytest.mark.parametrize("text, names", [("no statistics here\n", "-v 3"),
                                         (log([(1.0, 5)]).replace("backup / total", "backup"), "1 'Trials' lines")])
def test_a_log_without_its_statistics_is_refused_by_name(text, names):
    with pytest.raises(reference.ReferenceError, match=names):
        reference.parse_log(text, "game007.log")


def fake_checkout(root):
    (root / "include" / "despot").mkdir(parents=True)
    for rel, include_after, function, _ in reference.PATCHES:
        path = root / rel
        path.parent.mkdir(parents=True)
        path.write_text(f"{include_after}\nusing namespace std;\n\n{function}\treturn NULL;\n}}\n")
    return root


def test_the_hook_goes_first_in_the_start_state_functions_once(tmp_path):
    root = fake_checkout(tmp_path)
    assert len(reference.patch(root)) == 2
    for rel, include_after, function, ret in reference.PATCHES:
        text = (root / rel).read_text()
        assert text.startswith(include_after + "#include <cpod_start_states.h>\n")
        assert function + reference.HOOK_CALL + ret + "\treturn NULL;" in text
    assert (root / "include" / "cpod_start_states.h").read_text() == reference.HOOK.read_text()
    before = [(root / rel).read_text() for rel, *_ in reference.PATCHES]
    assert reference.patch(root) == []  # a second patch changes nothing
    assert [(root / rel).read_text() for rel, *_ in reference.PATCHES] == before


def test_a_checkout_of_another_layout_is_refused_by_name(tmp_path):
    with pytest.raises(reference.ReferenceError, match="not a checkout"):
        reference.patch(tmp_path)
    root = fake_checkout(tmp_path)
    rel, _, function, _ = reference.PATCHES[1]
    (root / rel).write_text((root / rel).read_text().replace(function, "State* Other() const {\n"))
    with pytest.raises(reference.ReferenceError, match="CreateStartState.*found it 0 times"):
        reference.patch(root)


def test_a_start_state_file_of_another_problem_is_refused_before_anything_runs(tmp_path, capsys):
    from benchmarks import start_states
    from cpod_common.planning.pomdp.problems import Tag

    tag = Tag()
    path = tmp_path / "tag.txt"
    start_states.write(path, "tag", tag, [tag.sample_initial_state(np.random.default_rng(0))])
    assert reference.main(["run", str(tmp_path), "--problem", "rocksample", "--start-states", str(path)]) == 2
    assert "start states of tag, not of rocksample(7,8)" in capsys.readouterr().err
