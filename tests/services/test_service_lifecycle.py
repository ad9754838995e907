"""Each service on its own: it starts, waits for its peers, and stops cleanly on SIGTERM; bad flags fail fast."""

import subprocess
import time

import pytest

from .support import PY, ROOT, env, free_ports, run_id, stop, wait_listening

SERVICES = {
    "world": ["-m", "services.world"],
    "v2v_bridge": ["-m", "services.v2v_bridge"],
    "ego": ["-m", "services.ego", "--ego-mode", "driver"],
    "iov": ["-m", "services.iov", "--vehicle", "iov"],
    "router": ["-m", "cpod_common.wire.router"],
}


@pytest.mark.parametrize("name", sorted(SERVICES))
def test_starts_alone_and_stops_cleanly_on_sigterm(name, tmp_path):
    (port,) = free_ports(1)
    args = ["--listen", f"tcp/127.0.0.1:{port}"]
    if name != "router":  # a router serves every run: it takes no run flags; a peer needs no router
        args += ["--mode", "peer", "--run-id", run_id(name), "--seed", "0"]
    if name in ("world", "ego", "iov"):
        args += ["--out", str(tmp_path)]
    proc = subprocess.Popen([PY, *SERVICES[name], *args],
                            cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_listening(port, proc)
        time.sleep(0.3)  # well into its wait for peers
        code, took = stop(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == 0, proc.stderr.read()
    assert took < 5.0


def _run(*args, **env_extra):
    return subprocess.run([PY, *args], cwd=ROOT, env=env(**env_extra), capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args, env_extra, named", [
    (["--mode", "tourist"], {}, "--mode"),
    (["--connect", "not-an-endpoint"], {}, "--connect"),
    ([], {"CPOD_SEED": "minus"}, "CPOD_SEED"),
    ([], {"CPOD_CLOCK": "sundial"}, "CPOD_CLOCK"),
    (["--run-id", "a/b"], {}, "--run-id"),
    (["--config", "/nonexistent.json5"], {}, "--config"),
])
def test_a_bad_flag_fails_with_one_line_naming_it(args, env_extra, named):
    r = _run("-m", "services.v2v_bridge", *args, **env_extra)
    assert r.returncode == 2
    assert named in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_iov_rejects_a_vehicle_that_is_not_an_obstacle():
    r = _run("-m", "services.iov", "--vehicle", "ego")
    assert r.returncode == 2 and "--vehicle" in r.stderr and "iov, hidden" in r.stderr


def test_world_names_the_services_missing_after_the_startup_timeout(tmp_path):
    (port,) = free_ports(1)
    r = _run("-m", "services.world", "--mode", "peer", "--run-id", run_id("lonely"), "--listen", f"tcp/127.0.0.1:{port}",
             "--startup-timeout-s", "1", "--out", str(tmp_path), "--quiet")
    assert r.returncode == 3
    for missing in ("ego/ego", "iov/iov", "iov/hidden", "v2v_bridge/v2v_bridge"):
        assert missing in r.stderr


@pytest.mark.parametrize("args, env_extra, named", [
    ([], {"CPOD_STARTUP_TIMEOUT_S": "soon"}, "CPOD_STARTUP_TIMEOUT_S"),
    (["--startup-timeout-s", "0"], {}, "--startup-timeout-s"),
    ([], {"CPOD_START_DELAY_S": "-1"}, "CPOD_START_DELAY_S"),
    (["--start-delay-s", "inf"], {}, "--start-delay-s"),
])
def test_the_worlds_own_durations_fail_with_one_line_naming_them(args, env_extra, named):
    r = _run("-m", "services.world", *args, **env_extra)
    assert r.returncode == 2
    assert named in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
