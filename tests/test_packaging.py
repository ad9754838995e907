"""A normal install: ``pip wheel .``, installed in a fresh venv, lists the shipped scenarios and runs one.

The fresh venv gets only the wheel (``--no-deps``); the dependencies come from this venv's site-packages
through a ``.pth`` file, whose folders Python adds after the venv's own, so ``cpod_common`` is imported from
the wheel and never from this source tree (a ``.pth`` in an added folder, like the editable install's, is
not read). The wheel is built from a copy of the sources, so the build leaves nothing in the tree.
"""

import json
import shutil
import subprocess
import sys
import sysconfig
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEP_TIMEOUT_S = 900  # a guard against a hang only: the whole test takes ~35 s idle; a step ran past 300 s under load
COPY_IGNORE = shutil.ignore_patterns(".venv", ".git", "runs", "build", "*.egg-info", "__pycache__", ".pytest_cache",
                                     ".hypothesis", "*.rrd")


def test_every_package_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("cpod_common", "services", "benchmarks")
             for p in (ROOT / top).rglob("__init__.py")}
    assert found <= listed, f"not in pyproject's packages (not installed): {sorted(found - listed)}"


def test_a_wheel_in_a_fresh_venv_lists_the_scenarios_and_runs_a_trial(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=COPY_IGNORE)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", ".", "-w", str(tmp_path / "dist")],
                       cwd=src, capture_output=True, text=True, timeout=STEP_TIMEOUT_S)
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("cpod-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--quiet", "--no-deps", str(wheel)],
                       capture_output=True, text=True, timeout=STEP_TIMEOUT_S)
    assert r.returncode == 0, r.stderr[-2000:]
    (site / "cpod-deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "elsewhere"  # not the source tree: nothing to import from the working directory
    work.mkdir()
    cpod = venv / "bin" / "cpod"
    r = subprocess.run([cpod, "scenarios"], cwd=work, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    shipped = {p.stem for p in (ROOT / "scenarios").glob("*.toml")}
    listed = {line.split()[0]: line.split()[-1] for line in r.stdout.splitlines()[1:]}
    assert set(listed) == shipped
    assert all(Path(path).is_relative_to(site) for path in listed.values()), listed
    r = subprocess.run([cpod, "run", "--in-process", "--scenario", "t_junction", "--ego-mode", "cpod", "--seed", "1",
                        "--quiet", "--out", str(work / "run")], cwd=work, capture_output=True, text=True,
                       timeout=STEP_TIMEOUT_S)
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads((work / "run" / "results.json").read_text())
    assert res["scenario"] == "t_junction" and res["mode"] == "cpod" and res["ticks"] > 100
    assert res["end_reason"] == "goal" and res["collisions"] == 0
