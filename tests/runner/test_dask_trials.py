"""``cpod sweep --scheduler``: the tiny sweep's trials on a ``dask.distributed.LocalCluster`` of 2 worker processes
give the CSVs of the local pool byte for byte, also when a worker is killed mid-sweep (its tasks run again)."""

import os
import signal
import time

import pytest

from cpod_common.runner.service_agents import ego_agent_import_error
from tests.conftest import SWEEP_CSVS, sweep_argv, sweep_cli

distributed = pytest.importorskip("distributed", reason="cpod[dask] is not installed")
pytestmark = pytest.mark.skipif(ego_agent_import_error() is not None, reason="the ego's planner does not import")


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        with distributed.Client(c) as client:
            yield c, client


def test_the_same_csvs_on_a_local_cluster(cluster, small_sweep_scenario, tiny_sweep, tmp_path):
    c, _ = cluster
    out = tmp_path / "dask"
    r = sweep_cli(*sweep_argv(small_sweep_scenario, out, "--scheduler", c.scheduler_address))
    assert r.returncode == 0, r.stderr
    for name in SWEEP_CSVS:
        assert (out / name).read_bytes() == (tiny_sweep / name).read_bytes(), name


def test_a_killed_worker_costs_only_its_tasks(cluster, small_sweep_scenario, tiny_sweep, tmp_path):
    c, client = cluster
    out = tmp_path / "killed"
    pids = client.run(os.getpid)
    proc = sweep_cli(*sweep_argv(small_sweep_scenario, out, "--scheduler", c.scheduler_address), popen=True)
    deadline = time.monotonic() + 240
    victim = None
    while victim is None and time.monotonic() < deadline and proc.poll() is None:
        rows = (out / "journal.csv").read_text().count("\n") - 1 if (out / "journal.csv").is_file() else 0
        busy = [w for w, keys in client.processing().items() if keys]
        if rows >= 2 and busy:  # mid-sweep, and a worker is running a trial
            victim = busy[0]
        time.sleep(0.05)
    assert victim is not None, "the sweep never got going"
    os.kill(pids[victim], signal.SIGKILL)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    for name in SWEEP_CSVS:
        assert (out / name).read_bytes() == (tiny_sweep / name).read_bytes(), name
    assert (out / "journal.csv").read_text().count("\n") == 25  # every trial once, however often it ran
    assert pids[victim] not in client.run(os.getpid).values()  # the worker was gone (its nanny started another)


def test_an_unreachable_scheduler_is_one_line(small_sweep_scenario, tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = sweep_cli(*sweep_argv(small_sweep_scenario, tmp_path / "none", "--scheduler", f"tcp://127.0.0.1:{port}"))
    assert r.returncode == 1 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith(f"cpod: error: --scheduler tcp://127.0.0.1:{port}: cannot connect")
