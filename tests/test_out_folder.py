"""--out on a path that cannot be a folder, and an eval folder reused: one line naming it, exit 2."""

import subprocess
import sys
from pathlib import Path

import pytest

from cpod_common.out_folder import OutFolderError, is_empty, writable_folder

ROOT = Path(__file__).resolve().parents[1]


def cpod(*args, **kw):
    return subprocess.run([sys.executable, "-m", "cpod_common.runner.cli", *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, **kw)


@pytest.fixture
def a_file(tmp_path) -> Path:
    f = tmp_path / "a_file"
    f.write_text("not a folder\n")
    return f


def test_writable_folder_makes_the_folder_or_names_the_problem(tmp_path, a_file):
    assert writable_folder(tmp_path / "x" / "y").is_dir()
    with pytest.raises(OutFolderError, match=r"^--out .*a_file: is a file, not a folder$"):
        writable_folder(a_file)
    with pytest.raises(OutFolderError, match=r"a_file/sub: cannot be made: .*a_file is a file, not a folder$"):
        writable_folder(a_file / "sub")
    with pytest.raises(OutFolderError, match=r"^CPOD_OUT /proc/cpod-nope/x: cannot be made: "):
        writable_folder(Path("/proc/cpod-nope/x"), "CPOD_OUT")
    assert is_empty(tmp_path / "missing") and not is_empty(tmp_path)


@pytest.mark.parametrize("command", [
    ["run", "--in-process", "--ego-mode", "driver", "--quiet"],
    ["eval", "--modes", "driver", "--trials", "1", "--quiet"],
    ["keygen", "--scenario", "t_junction"],
])
@pytest.mark.parametrize("where", ["file", "under_file", "proc"])
def test_out_that_cannot_be_a_folder_is_one_line_exit_2(command, where, a_file):
    out = {"file": a_file, "under_file": a_file / "sub", "proc": Path("/proc/cpod-nope/out")}[where]
    r = cpod(*command, "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith(f"cpod: error: --out {out}: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr


def test_a_service_refuses_an_out_it_cannot_write_at_once(a_file):
    r = subprocess.run([sys.executable, "-m", "services.world", "--mode", "peer", "--startup-timeout-s", "1"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT,
                       env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "CPOD_OUT": str(a_file)})
    assert r.returncode == 2 and r.stderr == f"cpod-world: error: CPOD_OUT {a_file}: is a file, not a folder\n"


def test_eval_refuses_a_folder_with_files_unless_forced(tmp_path):
    out = tmp_path / "eval"
    out.mkdir()
    (out / "traces").mkdir()
    stale = out / "traces" / "driver-7.json"  # an earlier eval's trace, of a trial this one does not run
    stale.write_text("{}")
    keep = out / "notes.txt"
    keep.write_text("mine")
    r = cpod("eval", "--modes", "driver", "--trials", "1", "--quiet", "--out", str(out))
    assert r.returncode == 2 and "not empty" in r.stderr and "--force" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = cpod("eval", "--modes", "driver", "--trials", "1", "--quiet", "--out", str(out), "--force")
    assert r.returncode == 0, r.stderr
    assert not stale.exists() and keep.read_text() == "mine"  # only the eval's own files are replaced
    assert sorted(p.name for p in (out / "traces").iterdir()) == ["driver-0.json"]
