"""Every command's flags as a user meets them: --version, defaults in --help, one-line errors, the router's
own flags, cpod scenarios' columns and the deprecated --mode of cpod run."""

import argparse
import subprocess
import sys

import pytest

from cpod_common.runner import cli
from cpod_common.wire import router
from cpod_common.runner.versions import cpod_version
from services.ego.service import build_parser as ego_parser
from services.iov.service import build_parser as iov_parser
from services.v2v_bridge.service import build_parser as bridge_parser
from services.world.service import build_parser as world_parser


def cpod(*args):
    return subprocess.run([sys.executable, "-m", "cpod_common.runner.cli", *args], capture_output=True, text=True,
                          timeout=120)


def parsers():
    """Every parser a user can reach: cpod and its subcommands, each service, the router."""
    top = cli.build_parser()
    found = [("cpod", top)]
    for action in top._actions:
        if isinstance(action, argparse._SubParsersAction):
            found += [(f"cpod {name}", p) for name, p in action.choices.items()]
    return found + [("cpod-world", world_parser()), ("cpod-iov", iov_parser()), ("cpod-ego", ego_parser()),
                    ("cpod-v2v-bridge", bridge_parser()), ("cpod-router", router.build_parser())]


def test_version_names_cpod_and_the_parts_it_runs_on():
    r = cpod("--version")
    assert r.returncode == 0
    line = r.stdout.strip()
    assert line.startswith(f"cpod {cpod_version()} (") and "eclipse-zenoh 1.10.2" in line and "rerun-sdk 0.41.0" in line


@pytest.mark.parametrize("name,parser", parsers(), ids=[n for n, _ in parsers()])
def test_every_help_shows_every_default(name, parser):
    text = " ".join(parser.format_help().split())
    for a in parser._actions:
        if not a.option_strings or a.default in (None, False, argparse.SUPPRESS) or a.help == argparse.SUPPRESS:
            continue
        assert "default" in a.help or f"(default: {a.default})" in text, f"{name} {a.option_strings[0]}: no default"


def test_the_router_offers_no_run_flags():
    text = router.build_parser().format_help()
    assert "--listen" in text and "--config" in text
    for flag in ("--run-id", "--scenario", "--seed"):
        assert flag not in text


def test_a_bad_flag_is_one_line_naming_it():
    for args in (["--bogus"], ["run", "--seed", "minus"], ["eval", "--trials", "0"], ["run", "--ego-mode", "x"]):
        r = cpod(*args)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)


def test_scenarios_columns_line_up():
    r = cpod("scenarios")
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert lines[0].split() == ["name", "description", "file"]
    starts = {line.rindex(line.split()[-1]) for line in lines[1:]}  # every file column begins at one place
    assert len(lines) >= 4 and len(starts) == 1 and lines[0].index("file") == starts.pop()


def test_run_mode_still_works_with_a_deprecation_line(tmp_path):
    r = cpod("run", "--in-process", "--mode", "driver", "--seed", "1", "--quiet", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "--mode is deprecated, use --ego-mode" in r.stderr
    r = cpod("run", "--in-process", "--mode", "driver", "--ego-mode", "cpwo", "--out", str(tmp_path))
    assert r.returncode == 2 and "disagree" in r.stderr
