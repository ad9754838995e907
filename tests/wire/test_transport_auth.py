"""Zenoh user/password login flags: --user, --password-file, CPOD_ZENOH_USER, CPOD_ZENOH_PASSWORD(_FILE).

No session is opened: these check the parsed flags and the ``zenoh.Config`` they build."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from cpod_common.wire.transport import ServiceParser, UsageError, add_transport_args, resolve, zenoh_config

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def no_cpod_env(monkeypatch):
    for k in ("CPOD_ZENOH_USER", "CPOD_ZENOH_PASSWORD", "CPOD_ZENOH_PASSWORD_FILE"):
        monkeypatch.delenv(k, raising=False)


def parsed(*argv):
    p = ServiceParser(prog="t")
    add_transport_args(p)
    return resolve(p.parse_args(list(argv)))


def usrpwd(args) -> dict:
    return json.loads(zenoh_config(args).get_json("transport/auth/usrpwd"))


@pytest.fixture
def pw_file(tmp_path):
    f = tmp_path / "iov.password"
    f.write_text("s3cret-Pass_word\nignored second line\n")
    return f


def test_no_login_by_default():
    a = parsed()
    assert (a.user, a.password) == (None, None)
    assert usrpwd(a)["user"] is None and usrpwd(a)["password"] is None


def test_user_and_password_file_reach_the_zenoh_config(pw_file):
    a = parsed("--user", "iov", "--password-file", str(pw_file))
    assert usrpwd(a)["user"] == "iov" and usrpwd(a)["password"] == "s3cret-Pass_word"


def test_environment_variables(monkeypatch, pw_file):
    monkeypatch.setenv("CPOD_ZENOH_USER", "ego")
    monkeypatch.setenv("CPOD_ZENOH_PASSWORD_FILE", str(pw_file))
    assert (parsed().user, parsed().password) == ("ego", "s3cret-Pass_word")
    monkeypatch.delenv("CPOD_ZENOH_PASSWORD_FILE")
    monkeypatch.setenv("CPOD_ZENOH_PASSWORD", "literal")
    assert parsed().password == "literal"


def test_a_flag_beats_its_variable(monkeypatch, pw_file, tmp_path):
    other = tmp_path / "other"
    other.write_text("other\n")
    monkeypatch.setenv("CPOD_ZENOH_USER", "ego")
    monkeypatch.setenv("CPOD_ZENOH_PASSWORD_FILE", str(other))
    a = parsed("--user", "iov", "--password-file", str(pw_file))
    assert (a.user, a.password) == ("iov", "s3cret-Pass_word")


@pytest.mark.parametrize("argv, env, named", [
    (["--user", "iov"], {}, "--user"),                                       # no password
    (["--password-file", "PW"], {}, "--password-file"),                       # no user
    ([], {"CPOD_ZENOH_PASSWORD": "x"}, "CPOD_ZENOH_PASSWORD"),                # no user
    ([], {"CPOD_ZENOH_USER": "iov"}, "CPOD_ZENOH_USER"),                      # no password
    (["--user", "a:b", "--password-file", "PW"], {}, "--user"),               # not a user name
    (["--user", "iov", "--password-file", "/nonexistent.pw"], {}, "--password-file"),
    (["--user", "iov", "--password-file", "EMPTY"], {}, "--password-file"),
    (["--user", "iov"], {"CPOD_ZENOH_PASSWORD_FILE": "/nonexistent.pw"}, "CPOD_ZENOH_PASSWORD_FILE"),
    (["--user", "iov"], {"CPOD_ZENOH_PASSWORD_FILE": "PW", "CPOD_ZENOH_PASSWORD": "x"}, "CPOD_ZENOH_PASSWORD_FILE"),
    (["--user", "iov"], {"CPOD_ZENOH_PASSWORD": "two\nlines"}, "CPOD_ZENOH_PASSWORD"),
])
def test_a_bad_login_names_the_flag(monkeypatch, tmp_path, pw_file, argv, env, named):
    empty = tmp_path / "empty"
    empty.write_text("\n")
    subst = {"PW": str(pw_file), "EMPTY": str(empty)}
    for k, v in env.items():
        monkeypatch.setenv(k, subst.get(v, v))
    with pytest.raises(UsageError) as e:
        parsed(*[subst.get(x, x) for x in argv])
    assert str(e.value).startswith(named + ":"), str(e.value)
    assert "s3cret" not in str(e.value)  # never the password itself


def test_a_service_exits_2_with_one_line_naming_the_flag():
    r = subprocess.run([sys.executable, "-m", "services.v2v_bridge", "--user", "v2v_bridge"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60,
                       env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)})
    assert r.returncode == 2
    assert "--user" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
