"""`cpod run` is closed as a deployment is (issue 16), over real processes and real Zenoh on loopback:

- a stranger (no credentials of the run) cannot open a session at the run's router, and hears nothing;
- an insider (every password of the run folder) that forges and copies liveliness tokens and listens on the
  ego's rx keys changes nothing: the run equals the clean run, the bridge meters only what the ego asked for
  (its signed link requests), so its byte count equals the ego's, and ``attacks_seen`` counts the attacks;
- a vehicle killed before tick 0 fails the start at once: exit 3 within 5 s, and a results.json that says why
  (the world killed: exit 1, and the launcher's results.json says so).

The stranger is ``python -m tests.services.test_closed_run stranger RUN_FOLDER`` (no Zenoh session opens in
the pytest process).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .attack import MODE, SEED, assert_same_run, attacked_run
from .support import PY, ROOT, env, fast_scenario, run_id

STRANGER_MAX_S = 150.0  # the stranger gives up listening after this long, results.json or not


@pytest.fixture(scope="module")
def insider(tmp_path_factory):
    """A run with an insider forging tokens and listening on the ego's rx keys, and a stranger beside it."""
    folder = tmp_path_factory.mktemp("insider")
    stranger = []

    def beside(out: Path):
        stranger.append(subprocess.Popen([PY, "-m", "tests.services.test_closed_run", "stranger", str(out)],
                                         cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                         text=True))

    res, ego, sent, out = attacked_run(folder, "insider", "--tokens", "--listen-rx", beside=beside)
    (proc,) = stranger
    stdout, stderr = proc.communicate(timeout=STRANGER_MAX_S + 30)
    assert proc.returncode == 0, stderr
    return res, ego, sent, out, json.loads(stdout.strip().splitlines()[-1])


def test_a_stranger_cannot_open_a_session_and_hears_nothing(insider):
    *_, got = insider
    assert got["with the iov's password"] == "opened"  # the router did listen: the refusals below are its own
    assert got["no credentials"] == "refused"
    assert got["a wrong password"] == "refused"
    assert got["an unknown user"] == "refused"
    # a peer opens a session of its own, but no link: it hears nothing of the run, however long it listens
    assert got["peer"]["until_results"] and got["peer"]["listened_s"] > 5  # through the run's ticks
    assert got["peer"]["samples"] == 0 and got["peer"]["tokens"] == 0
    # and the run is the clean one: test_forged_tokens_and_a_listener_change_nothing (the same run)


def test_forged_tokens_and_a_listener_change_nothing(runs, insider):
    res, ego, sent, _, _ = insider
    assert sent["sent"]["alive/forged"] > 100 and sent["sent"]["alive/copy"] > 100  # all through the run
    assert sent["ticks"][0] <= 10 and len(sent["genuine_tokens"]) == 5  # it copied every service's token
    clean, clean_ego = runs.get("t_junction", MODE, SEED)
    assert_same_run(res, clean)
    assert res["lost"] == {} and res["events"] == []  # no copy withdrawn made anyone take its owner for gone
    # the bridge meters only what the ego asked for: the two counts agree, and equal the clean run's
    assert res["v2v_bytes_bridge"] == res["v2v_bytes_ego"] == clean["v2v_bytes_bridge"] > 0
    assert [r[1:4] for r in ego["received"]] == [r[1:4] for r in clean_ego["received"]]
    # the listener heard only maps that the ego asked for and got (it listens as the ego: it can eavesdrop
    # on them, the radio is shared), never a map of a tick the ego did not want
    heard = {seq for seq, _ in sent["heard"]["iov"]}
    assert heard and heard <= {r[2] for r in ego["received"] if r[1] == "iov"}
    print("insider sent", sent["sent"], "heard", len(sent["heard"]["iov"]), "bytes bridge/ego",
          res["v2v_bytes_bridge"], res["v2v_bytes_ego"], "attacks_seen", res["attacks_seen"])


def test_the_attacks_are_counted_in_results(insider):
    res, *_ = insider
    seen = res["attacks_seen"]
    assert seen["forged_token"] > 100  # every service refuses every forged token: world, bridge, vehicles
    assert seen["unauthorised_subscription"] > 0  # the listener while the ego had not asked for the IOV's maps
    assert seen["forged_link_request"] == seen["forged_map"] == 0
    for service in ("world", "v2v_bridge", "ego", "iov-iov", "iov-hidden"):
        assert res["rejected"][service].get("alive/forged", 0) > 0, service
    assert res["rejected"]["v2v_bridge"]["subscription/unrequested"] == seen["unauthorised_subscription"]


# ------------------------------------------------------------------------------------------ killed before tick 0
@pytest.mark.parametrize("victim, when", [("iov-iov", "at once"), ("iov-iov", "once every service is up"),
                                          ("world", "once every service is up")])
def test_a_service_killed_before_tick_0_fails_the_start_at_once(tmp_path, victim, when):
    out = tmp_path / "run"
    path = fast_scenario("t_junction", tmp_path)
    proc = subprocess.Popen([PY, "-m", "cpod_common.runner.cli", "run", "--scenario", str(path), "--ego-mode", "driver",
                             "--out", str(out), "--quiet", "--no-recording", "--run-id", run_id("early")],
                            cwd=ROOT, env={**env(), "CPOD_START_DELAY_S": "60"}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        pid = None
        while time.monotonic() < deadline and proc.poll() is None:
            pids = out / "logs" / "pids.txt"
            names = dict(line.split() for line in pids.read_text().splitlines()) if pids.is_file() else {}
            if when == "at once" and "iov-iov" in names:
                time.sleep(1.0)  # about a second after the start: before its token (Python is still importing)
                pid = int(names[victim])
                break
            world_log = out / "logs" / "world.log"
            if when != "at once" and world_log.is_file() and "every service of the run is up" in world_log.read_text():
                pid = int(names[victim])
                break
            time.sleep(0.05)
        assert pid is not None, f"the run did not get there: {proc.poll()}"
        os.kill(pid, signal.SIGKILL)
        killed = time.monotonic()
        stdout, stderr = proc.communicate(timeout=60)
        took = time.monotonic() - killed
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    print(f"{victim} killed {when}: cpod run exited {proc.returncode} {took:.2f} s after the kill")
    assert took < 5.0, (took, stderr)
    res = json.loads((out / "results.json").read_text())
    if victim == "world":  # no world to write the results: the launcher writes them, with its reason
        assert proc.returncode == 1, stderr
        assert res["end_reason"] == "failed" and res["error"].startswith("world was killed by SIGKILL"), res
        assert "world was killed by SIGKILL" in stderr
        return
    assert proc.returncode == 3, stderr
    assert res["end_reason"] == "start_failed" and res["ticks_done"] == 0
    assert res["error"].startswith("the run cannot start: ") and "iov" in res["error"], res["error"]
    assert "iov" in stderr and "cannot start" in stderr


# ------------------------------------------------------------------------------------------ the stranger
def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _stranger(folder: Path) -> dict:
    """Try to join the run of ``folder`` without its credentials; then listen as a peer until it ends."""
    import zenoh

    deadline = time.monotonic() + 60
    while not (folder / "endpoints.json").is_file() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.1)  # written whole by now
    info = json.loads((folder / "endpoints.json").read_text())
    router, rid = info["router"], info["run_id"]
    port = int(router.rsplit(":", 1)[1])
    while not _listening(port) and time.monotonic() < deadline:
        time.sleep(0.05)
    wrong = folder / "stranger-wrong.password"
    wrong.write_text("not-the-password\n")

    def client(user, password):
        conf = zenoh.Config()
        conf.insert_json5("mode", '"client"')
        conf.insert_json5("connect/endpoints", json.dumps([router]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if user is not None:
            conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
            conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
        try:
            zenoh.open(conf).close()
            return "opened"
        except Exception as e:  # zenoh.ZError: "Unable to connect to any of [...]"
            return "refused" if "Unable to connect" in str(e) else f"error: {e}"

    iov_pw = (Path(info["credentials"]) / "secrets" / "iov.password").read_text().strip()
    got = {"with the iov's password": client("iov", iov_pw), "no credentials": client(None, None),
           "a wrong password": client("iov", "not-the-password"), "an unknown user": client("mallory", "x")}
    # a peer: it opens a session of its own and keeps trying to connect; it hears nothing, forges a token and
    # puts a Tick, neither of which reaches anyone
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([router]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    counts = {"samples": 0, "tokens": 0}

    def count(kind):
        def cb(_sample):
            counts[kind] += 1
        return cb

    # only what comes from elsewhere: its own Ticks are not the run's
    sub = session.declare_subscriber(f"cpod/{rid}/**", count("samples"), allowed_origin=zenoh.Locality.REMOTE)
    token = session.liveliness().declare_token(f"cpod/{rid}/alive/iov/iov/{'A' * 86}")
    live = session.liveliness().declare_subscriber(f"cpod/{rid}/alive/**", lambda smp: counts.__setitem__(
        "tokens", counts["tokens"] + (not str(smp.key_expr).endswith("A" * 86))), history=True)  # not its own
    start = time.monotonic()
    while not (folder / "results.json").is_file() and time.monotonic() - start < STRANGER_MAX_S:
        session.put(f"cpod/{rid}/world/tick", b"\x00stranger", allowed_destination=zenoh.Locality.REMOTE)
        time.sleep(0.1)
    got["peer"] = {**counts, "listened_s": round(time.monotonic() - start, 1),
                   "until_results": (folder / "results.json").is_file()}
    del sub, live, token
    return got


if __name__ == "__main__":
    if sys.argv[1:2] == ["stranger"]:
        print(json.dumps(_stranger(Path(sys.argv[2]))), flush=True)
        os._exit(0)  # do not wait on Zenoh's threads at interpreter exit
    raise SystemExit(f"unknown probe {sys.argv[1:2]}")
