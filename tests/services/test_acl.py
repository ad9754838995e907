"""The deployment's Zenoh access control (deploy/zenoh/router.json5), over real processes on loopback.

A Python Zenoh router runs with the very config and credentials that compose gives the zenohd container, as a
process of its own. Each probe is another process (``python -m tests.services.test_acl PROBE PORT RUN_ID``;
no Zenoh session opens in the pytest process) with several client sessions, each logged in as one user
through the services' own flags (``--user``, ``--password-file``). Every "nothing arrives" is paired with a
message that does arrive on the same session, sent after it on the same path (samples from one session
arrive in order), so an ACL that let the forbidden one through would fail the test.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from .support import PY, ROOT, env, router_process, run_id

CONFIG = ROOT / "deploy" / "zenoh" / "router.json5"
CREDENTIALS = ROOT / "deploy" / "zenoh" / "credentials.txt"
SECRETS = ROOT / "deploy" / "zenoh" / "secrets"
N = 5  # messages of each kind


@pytest.fixture(scope="module")
def router():
    with router_process("--config", str(CONFIG)) as port:
        yield port


def probe(name: str, port: int, tmp_path=None) -> dict:
    args = [PY, "-m", "tests.services.test_acl", name, str(port), run_id("acl")]
    if tmp_path is not None:
        args.append(str(tmp_path))
    r = subprocess.run(args, cwd=ROOT, env=env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"probe {name} failed:\n{r.stdout}\n{r.stderr}"
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_vehicle_cannot_put_on_another_vehicles_keys(router):
    got = probe("forge", router)
    # the iov's own keys get through ...
    assert got["world"]["control/iov"] == ["iov"] * N
    assert got["bridge"]["tx/iov"] == ["iov"] * N
    # ... its forgeries do not: only the true owner's messages arrive
    assert got["world"]["control/ego"] == ["ego"] * N
    assert got["world"]["decision/ego"] == ["ego"] * N
    assert got["ego"]["sensors/ego"] == ["world"] * N
    assert got["ego"]["tick"] == ["world"] * N
    assert got["ego"]["rx/ego/iov"] == ["v2v_bridge"] * N
    assert got["bridge"]["tx/hidden"] == ["hidden"] * N
    # the forged Control was matched at the iov (the world subscribes to vehicle/*/control), so it did leave
    # the iov's session: the router's ingress rule dropped it
    assert got["iov_matched"]["control/ego"] is True
    # a forged liveliness token is not seen either: the ego is not "alive" through the iov
    assert "alive/iov/iov/proof" in got["world"]["alive"]
    assert "alive/ego/ego/proof" not in got["world"]["alive"]


def test_a_vehicle_cannot_read_the_ground_truth(router):
    got = probe("snoop", router)
    assert got["iov"]["tick"] == N  # the same session, the same path, sent after each truth
    assert got["iov"]["truth"] == 0
    assert got["iov"]["sensors/iov"] == N
    assert got["iov"]["sensors/ego"] == 0  # nor another vehicle's sensors
    assert got["iov_all"] == 0  # a subscription to the whole run gets nothing at all
    assert got["ego"]["truth"] == 0
    assert got["bridge"]["truth"] == N  # the bridge (the channel) does get it


def test_a_wrong_password_cannot_connect(router, tmp_path):
    got = probe("login", router, tmp_path)
    assert got["iov/right"] == "opened"
    assert got["iov/wrong"] == "refused"
    assert got["nobody/any"] == "refused"
    assert got["anonymous"] == "refused"



def test_a_service_with_a_wrong_password_says_so_in_one_line(router, tmp_path):
    wrong = tmp_path / "wrong.password"
    wrong.write_text("not-the-password\n")
    r = subprocess.run([PY, "-m", "services.iov", "--vehicle", "iov", "--mode", "client",
                        "--connect", f"tcp/127.0.0.1:{router}", "--user", "iov", "--password-file", str(wrong),
                        "--run-id", run_id("acl")], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 3, r.stderr
    errors = [line for line in r.stderr.splitlines() if "error" in line.lower() or "Traceback" in line]
    assert len(errors) == 1 and errors[0].startswith("cpod-iov: error: cannot open a Zenoh session"), r.stderr
    assert "user 'iov'" in errors[0] and "not-the-password" not in r.stderr

def test_the_router_rejects_a_dictionary_that_is_not_there(tmp_path):
    bad = tmp_path / "router.json5"
    bad.write_text(CONFIG.read_text().replace('"credentials.txt"', '"missing.txt"'))
    r = subprocess.run([PY, "-m", "cpod_common.wire.router", "--config", str(bad)], cwd=ROOT, env=env(),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--config" in r.stderr and "missing.txt" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_every_acl_user_has_a_password_and_every_vehicle_a_user():
    import zenoh

    from cpod_common.world import scenarios

    acl = json.loads(zenoh.Config.from_file(str(CONFIG)).get_json("access_control"))
    users = {u for s in acl["subjects"] for u in s["usernames"]}
    creds = dict(line.split(":", 1) for line in CREDENTIALS.read_text().splitlines())
    assert set(creds) == users
    for user in users:
        assert (SECRETS / f"{user}.password").read_text().strip() == creds[user], user
    vehicles = {v.id for v in scenarios.load("t_junction").vehicles}
    assert vehicles | {"world", "v2v_bridge"} == users


# ------------------------------------------------------------------------------------------ probes
def _open(port: int, user: str | None, password_file: str | None = None):
    """A client session through the services' own flags."""
    import zenoh

    from cpod_common.wire.transport import ServiceParser, add_transport_args, resolve, zenoh_config

    p = ServiceParser(prog="acl-probe")
    add_transport_args(p)
    argv = ["--mode", "client", "--connect", f"tcp/127.0.0.1:{port}"]
    if user is not None:
        argv += ["--user", user, "--password-file", password_file or str(SECRETS / f"{user}.password")]
    return zenoh.open(zenoh_config(resolve(p.parse_args(argv))))


def _wait(done, timeout=10.0, grace=0.3):
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(grace)  # anything that should not have arrived has had its chance too


def _wait_matched(pubs, timeout=10.0):
    deadline = time.monotonic() + timeout
    while not all(p.matching_status.matching for p in pubs) and time.monotonic() < deadline:
        time.sleep(0.02)
    if not all(p.matching_status.matching for p in pubs):
        raise SystemExit("the legitimate publishers never matched their subscribers")


def _probe_forge(port: int, keys) -> dict:
    users = ("world", "v2v_bridge", "ego", "iov", "hidden")
    s = {u: _open(port, u) for u in users}
    got: dict[str, dict[str, list]] = {"world": {"alive": []}, "bridge": {}, "ego": {}}

    def sub(who, tag, session, key):
        got[who][tag] = []
        return session.declare_subscriber(key, lambda smp: got[who][tag].append(smp.payload.to_bytes().decode()))

    subs = [sub("world", "control/iov", s["world"], keys.control("iov")),
            sub("world", "control/ego", s["world"], keys.control("ego")),
            sub("world", "decision/ego", s["world"], keys.decision("ego")),
            sub("bridge", "tx/iov", s["v2v_bridge"], keys.v2v_tx("iov")),
            sub("bridge", "tx/hidden", s["v2v_bridge"], keys.v2v_tx("hidden")),
            sub("ego", "sensors/ego", s["ego"], keys.sensors("ego")),
            sub("ego", "tick", s["ego"], keys.tick()),
            sub("ego", "rx/ego/iov", s["ego"], keys.v2v_rx("ego", "iov")),
            # history: the tokens already there too, as the world's own subscriber takes them. Without it, a token
            # the router took before this declaration reached it was never delivered (seen once, under load)
            s["world"].liveliness().declare_subscriber(
                keys.alive_all(), lambda smp: got["world"]["alive"].append(str(smp.key_expr).split("/", 2)[2]),
                history=True)]
    forged = {"control/ego": keys.control("ego"), "decision/ego": keys.decision("ego"),
              "sensors/ego": keys.sensors("ego"), "tick": keys.tick(), "rx/ego/iov": keys.v2v_rx("ego", "iov"),
              "tx/hidden": keys.v2v_tx("hidden")}
    attacker = {tag: s["iov"].declare_publisher(key) for tag, key in forged.items()}
    own = {"control/iov": s["iov"].declare_publisher(keys.control("iov")),
           "tx/iov": s["iov"].declare_publisher(keys.v2v_tx("iov"))}
    legit = {"control/ego": ("ego", keys.control("ego")), "decision/ego": ("ego", keys.decision("ego")),
             "sensors/ego": ("world", keys.sensors("ego")), "tick": ("world", keys.tick()),
             "rx/ego/iov": ("v2v_bridge", keys.v2v_rx("ego", "iov")), "tx/hidden": ("hidden", keys.v2v_tx("hidden"))}
    legit_pubs = {tag: (who, s[who].declare_publisher(key)) for tag, (who, key) in legit.items()}
    # a token's last chunk is its owner's proof (cpod_common.wire.liveliness); the ACL alone decides here
    tokens = [s["iov"].liveliness().declare_token(keys.alive("ego", "ego", "proof")),  # forged
              s["iov"].liveliness().declare_token(keys.alive("iov", "iov", "proof"))]
    _wait_matched(list(own.values()) + [p for _, p in legit_pubs.values()])
    matched = {tag: bool(p.matching_status.matching) for tag, p in attacker.items()}
    for _ in range(N):
        for tag, pub in attacker.items():  # the forgery first, then the owner's message
            pub.put(b"iov")
            s["iov"].put(forged[tag], b"iov")  # and without a declared publisher
        for who, pub in legit_pubs.values():
            pub.put(who.encode())
        for pub in own.values():
            pub.put(b"iov")
    _wait(lambda: all(len(v) >= N for d in got.values() for k, v in d.items() if k != "alive")
          and "alive/iov/iov/proof" in got["world"]["alive"])
    del subs, tokens
    for session in s.values():
        session.close()
    return {**got, "iov_matched": matched}


def _probe_snoop(port: int, keys) -> dict:
    s = {u: _open(port, u) for u in ("world", "v2v_bridge", "ego", "iov")}
    s["iov_all"] = _open(port, "iov")  # a second session of the same user, which asks for everything
    got = {"iov": {"tick": 0, "truth": 0, "sensors/iov": 0, "sensors/ego": 0}, "ego": {"truth": 0},
           "bridge": {"truth": 0}, "iov_all": 0}

    def count(who, tag):
        def cb(_sample):
            got[who][tag] += 1
        return cb

    def count_all(_sample):
        got["iov_all"] += 1

    subs = [s["iov"].declare_subscriber(keys.truth(), count("iov", "truth")),
            s["iov"].declare_subscriber(keys.tick(), count("iov", "tick")),
            s["iov"].declare_subscriber(keys.sensors("iov"), count("iov", "sensors/iov")),
            s["iov"].declare_subscriber(keys.sensors("ego"), count("iov", "sensors/ego")),
            s["ego"].declare_subscriber(keys.truth(), count("ego", "truth")),
            s["v2v_bridge"].declare_subscriber(keys.truth(), count("bridge", "truth")),
            s["iov_all"].declare_subscriber(keys.all(), count_all)]
    w = s["world"]
    truth, tick = w.declare_publisher(keys.truth()), w.declare_publisher(keys.tick())
    sensors = {v: w.declare_publisher(keys.sensors(v)) for v in ("ego", "iov")}
    _wait_matched([truth, tick, sensors["iov"]])  # nobody may subscribe to the ego's sensors here
    for _ in range(N):
        truth.put(b"truth")
        sensors["ego"].put(b"frame")
        sensors["iov"].put(b"frame")
        tick.put(b"tick")
    _wait(lambda: got["iov"]["tick"] >= N and got["bridge"]["truth"] >= N and got["iov"]["sensors/iov"] >= N)
    del subs
    for session in s.values():
        session.close()
    return got


def _probe_login(port: int, folder: str) -> dict:
    from pathlib import Path

    wrong = Path(folder) / "wrong.password"
    wrong.write_text("not-the-password\n")
    out = {}
    for tag, user, pw_file in (("iov/right", "iov", None), ("iov/wrong", "iov", str(wrong)),
                               ("nobody/any", "nobody", str(wrong)), ("anonymous", None, None)):
        try:
            _open(port, user, pw_file).close()
            out[tag] = "opened"
        except Exception as e:  # zenoh.ZError: "Unable to connect to any of [...]"
            out[tag] = "refused" if "Unable to connect" in str(e) else f"error: {e}"
    return out


def _main(argv: list[str]) -> int:
    import os

    from cpod_common.wire.keys import Keys

    name, port, rid = argv[0], int(argv[1]), argv[2]
    keys = Keys(rid)
    if name == "forge":
        result = _probe_forge(port, keys)
    elif name == "snoop":
        result = _probe_snoop(port, keys)
    elif name == "login":
        result = _probe_login(port, argv[3])
    else:
        raise SystemExit(f"unknown probe {name!r}")
    print(json.dumps(result), flush=True)
    os._exit(0)  # do not wait on Zenoh's threads at interpreter exit


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
