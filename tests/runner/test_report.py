"""``cpod report``: the figures of an eval folder, the Fig. 5 fallback re-run, and its one-line errors."""

import json
import sys
from pathlib import Path

import pytest

from cpod_common.runner.evaluation import EvalConfig, evaluate
from cpod_common.runner.service_agents import ego_agent_import_error

from .test_evaluation import small_scenario

pytestmark = pytest.mark.skipif(ego_agent_import_error() is not None, reason="the ego's planner does not import")
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """2 trials of cpod and cpwo, 4 s simulated, in this process."""
    base = tmp_path_factory.mktemp("report")
    evaluate(EvalConfig(str(small_scenario(base, max_time_s=4.0)), ("cpod", "cpwo"), 2, 3, 1, False, base / "eval"))
    return base / "eval"


def test_report_writes_every_figure(folder, capsys):
    pytest.importorskip("matplotlib")
    from cpod_common.runner import eval_cli

    assert eval_cli.main(["report", str(folder), "--trial", "1", "--mode", "cpwo"]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(folder / n) for n in ("fig6_boc_moc.png", "bytes_per_mode.png", "safety_progress.png",
                                                 "fig5_cpwo-1.png")]
    for p in printed:
        assert Path(p).read_bytes()[:8] == PNG


def test_fig5_re_runs_a_trial_without_trace(folder):
    pytest.importorskip("matplotlib")
    from cpod_common.runner.report import report

    saved = (folder / "traces" / "cpod-1.json").read_bytes()
    (folder / "traces" / "cpod-1.json").unlink()
    paths = report(folder, trial=1, mode="cpod")
    assert paths[-1] == folder / "fig5_cpod-1.png" and paths[-1].read_bytes()[:8] == PNG
    assert (folder / "traces" / "cpod-1.json").read_bytes() == saved  # the same trial, deterministically


@pytest.mark.parametrize("args, reason", [
    (["--mode", "cpw"], "'cpw' was not evaluated"),
    (["--trial", "5"], "--trial: 5 is out of range"),
])
def test_report_bad_arguments(folder, args, reason, capsys):
    pytest.importorskip("matplotlib")
    from cpod_common.runner import eval_cli

    assert eval_cli.main(["report", str(folder), *args]) == 2
    err = capsys.readouterr().err
    assert reason in err and len(err.strip().splitlines()) == 1


def test_report_on_a_folder_without_data(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from cpod_common.runner import eval_cli

    assert eval_cli.main(["report", str(tmp_path)]) == 2
    assert "not a `cpod eval` folder" in capsys.readouterr().err


def test_report_without_matplotlib(folder, monkeypatch, capsys):
    from cpod_common.runner import eval_cli

    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib raises ImportError
    assert eval_cli.main(["report", str(folder)]) == 2
    err = capsys.readouterr().err.strip()
    assert "install cpod[plots]" in err and len(err.splitlines()) == 1


def test_summary_of_the_folder(folder):
    s = json.loads((folder / "summary.json").read_text())
    assert s["args"]["engine"] == "in-process" and s["args"]["seeds"] == [3, 4]


@pytest.fixture
def broken(folder, tmp_path) -> Path:
    """A copy of the eval folder, to break."""
    import shutil

    copy = tmp_path / "eval"
    shutil.copytree(folder, copy)
    return copy


@pytest.mark.parametrize("name, damage, problem", [
    ("traces/cpod-0.json", lambda t: t[: len(t) // 2], "not the trace of a `cpod eval` trial (not JSON: "),
    ("traces/cpod-0.json", lambda t: json.dumps({**json.loads(t), "ticks": 3}), "(ticks is int)"),
    ("summary.json", lambda t: t[:40], "not the summary.json of a `cpod eval` (not JSON: "),
    ("summary.json", lambda t: json.dumps({k: v for k, v in json.loads(t).items() if k != "args"}), "(no args)"),
    ("summary.json", lambda t: json.dumps({**json.loads(t), "modes": {"cpod": {"moc_m": {}}, "cpwo": {}}}),
     "(no modes.cpod.boc_m)"),
    ("trials.csv", lambda t: t.replace("scenario,", "place,", 1), "not the trials.csv of a `cpod eval` (missing 'scenario')"),
])
def test_report_on_a_corrupt_file_names_it_in_one_line(broken, name, damage, problem, capsys):
    pytest.importorskip("matplotlib")
    from cpod_common.runner import eval_cli

    path = broken / name
    path.write_text(damage(path.read_text()))
    assert eval_cli.main(["report", str(broken), "--trial", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cpod: error: {path}: ") and problem in err and len(err.strip().splitlines()) == 1, err
