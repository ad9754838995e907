"""docker-compose.yml: it validates against the Compose spec, and its own commands, run here with a Python
Zenoh router in place of zenohd and loopback in place of the router's host, make the keys, pass the router's
healthcheck and complete the T-junction, the world last.

The router runs with the config and credentials that compose mounts into the zenohd container (user/password
auth and access control, docs/deployment.md), and every service logs in with the user and the password file
that compose gives it, so this is also a full run through the access control."""

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .support import PY, ROOT, env, free_ports, run_id, stop

COMPOSE = ROOT / "docker-compose.yml"
SECRETS_DIR = "/run/secrets/"  # where compose mounts a service's secrets
RUN_COMMAND = "docker compose up --build --exit-code-from world"  # the documented command


def test_compose_file_validates_against_the_compose_spec():
    pytest.importorskip("check_jsonschema", reason="check-jsonschema is not installed (add it to the dev extra)")
    r = subprocess.run([sys.executable, "-m", "check_jsonschema", "--builtin-schema", "vendor.compose-spec",
                        str(COMPOSE)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def load_compose() -> dict:
    yaml = pytest.importorskip("ruamel.yaml", reason="ruamel.yaml (a check-jsonschema dependency) is not installed")
    return yaml.YAML(typ="safe").load(COMPOSE.read_text())


def test_compose_runs_every_obstacle_vehicle_of_the_t_junction():
    from cpod_common.world import scenarios

    sc = scenarios.load("t_junction")
    compose = load_compose()
    services = run_services(compose)
    vehicles = {s["command"][s["command"].index("--vehicle") + 1] for s in services.values()
                if "--vehicle" in s.get("command", [])}
    assert vehicles == {v.id for v in sc.vehicles if v.id != sc.ego.id}
    assert compose["services"]["router"]["image"] == "eclipse/zenoh:1.10.2"
    assert all(s["environment"]["CPOD_CONNECT"] == "tcp/router:7447" for s in services.values())


def run_services(compose: dict) -> dict:
    """The cpod services of `docker compose up`: not the router, not the ones of a profile (keygen)."""
    return {n: s for n, s in compose["services"].items() if n != "router" and not s.get("profiles")}


def test_one_image_built_once_keys_mounted_and_a_healthy_router_first():
    compose = load_compose()
    services = run_services(compose)
    assert len({s["image"] for s in services.values()}) == 1
    assert [n for n, s in services.items() if "build" in s] == ["world"]  # one build for `up`
    keygen = compose["services"]["keygen"]
    assert keygen["image"] == services["world"]["image"] and keygen["profiles"] == ["setup"]
    for name, svc in services.items():
        assert svc["depends_on"]["router"]["condition"] == "service_healthy", name
        key_dir = svc["environment"]["CPOD_KEY_DIR"]
        mounts = {m.split(":")[1]: m for m in svc["volumes"]}
        assert mounts[key_dir].split(":")[0] == keygen_out(compose) and mounts[key_dir].endswith(":ro"), name
    assert "healthcheck" in compose["services"]["router"]


def keygen_out(compose: dict) -> str:
    """The host folder the keygen service writes its keys to."""
    keygen = compose["services"]["keygen"]
    target = keygen["command"][keygen["command"].index("--out") + 1]
    return next(m.split(":")[0] for m in keygen["volumes"] if m.split(":")[1] == target)


def test_the_documented_command_ends_with_the_worlds_exit_code():
    for doc in (COMPOSE, ROOT / "README.md", ROOT / "docs" / "deployment.md"):
        assert RUN_COMMAND in doc.read_text(), doc
        assert "docker compose run --rm keygen" in doc.read_text(), doc


def test_the_build_context_leaves_out_the_venv_runs_and_keys():
    rules = [line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    assert rules[0] == "*"  # an allow-list: only what the Dockerfile copies
    allowed = {r[1:].rstrip("/") for r in rules if r.startswith("!")}
    copied = {w for line in (ROOT / "Dockerfile").read_text().splitlines() if line.startswith("COPY")
              for w in line.split()[1:-1]}
    assert copied <= allowed and not allowed & {".venv", "runs", "deploy", ".git"}


def host_path(mounts: list[str], target: str):
    """The host file a container path is mounted from (short volume syntax ``source:target[:mode]``)."""
    for m in mounts:
        source, tgt = m.split(":")[:2]
        if tgt == target:
            return (ROOT / source).resolve()
    raise AssertionError(f"nothing is mounted at {target}: {mounts}")


def router_files(compose: dict):
    """(config, dictionary) on this host: what the zenohd container is given."""
    import zenoh

    router = compose["services"]["router"]
    cmd = router["command"]
    config = host_path(router["volumes"], cmd[cmd.index("-c") + 1])
    dictionary = json.loads(zenoh.Config.from_file(str(config)).get_json("transport/auth/usrpwd/dictionary_file"))
    target = dictionary if dictionary.startswith("/") else f"{router['working_dir'].rstrip('/')}/{dictionary}"
    return config, host_path(router["volumes"], target)


def test_compose_logs_every_service_in_with_its_own_user_and_password_file():
    import zenoh

    compose = load_compose()
    config, dictionary = router_files(compose)
    users = dict(line.split(":", 1) for line in dictionary.read_text().splitlines() if line.strip())
    acl = json.loads(zenoh.Config.from_file(str(config)).get_json("access_control"))
    subjects = {u for s in acl["subjects"] for u in (s.get("usernames") or [])}
    assert acl["enabled"] and acl["default_permission"] == "deny"
    seen = []
    for name, svc in run_services(compose).items():
        e = svc["environment"]
        user, pw_file = e["CPOD_ZENOH_USER"], e["CPOD_ZENOH_PASSWORD_FILE"]
        assert pw_file.startswith(SECRETS_DIR) and pw_file.removeprefix(SECRETS_DIR) in svc["secrets"], name
        secret = (ROOT / compose["secrets"][pw_file.removeprefix(SECRETS_DIR)]["file"]).read_text().splitlines()[0]
        assert users[user] == secret.strip(), f"{name}: its password file does not match {dictionary.name}"
        assert user in subjects, f"{name}: user {user} has no ACL subject (it could do nothing)"
        seen.append(user)
    assert len(set(seen)) == len(seen), f"two services share a user: {seen}"


def healthcheck(compose: dict, port: int) -> list[str]:
    """The router's healthcheck command, for a router on ``port`` instead of 7447 (its port, in hex)."""
    test = compose["services"]["router"]["healthcheck"]["test"]
    assert test[0] == "CMD-SHELL" and ":1D17 " in test[1]
    return ["sh", "-c", test[1].replace(":1D17 ", f":{port:04X} ")]


def test_each_compose_command_runs_locally_against_a_python_router(tmp_path):
    compose = load_compose()
    services = run_services(compose)
    config, _ = router_files(compose)
    (port,) = free_ports(1)
    out = tmp_path / "run"
    keys = tmp_path / "keys"
    rid = run_id("compose")
    keygen = compose["services"]["keygen"]["command"]
    cmd = [str(Path(PY).with_name("cpod")) if c == "cpod" else c.replace("/keys", str(keys)) for c in keygen]
    r = subprocess.run(cmd, cwd=ROOT, env=env(), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    health = healthcheck(compose, port)
    assert subprocess.run(health, timeout=30).returncode != 0  # nothing listens yet: not healthy
    router = subprocess.Popen([PY, "-m", "cpod_common.wire.router", "--config", str(config),
                               "--listen", f"tcp/0.0.0.0:{port}"],
                              cwd=ROOT, env=env(), stderr=subprocess.PIPE, text=True)
    procs, ended = {}, {}
    try:
        deadline = time.monotonic() + 30
        while subprocess.run(health, timeout=30).returncode != 0:
            assert router.poll() is None and time.monotonic() < deadline, "the router never became healthy"
            time.sleep(0.2)
        for name, svc in services.items():
            e = {k: str(v) for k, v in svc["environment"].items()}
            e.update(CPOD_CONNECT=e["CPOD_CONNECT"].replace("router", "127.0.0.1").replace("7447", str(port)),
                     CPOD_CLOCK="lockstep", CPOD_RUN_ID=rid, CPOD_OUT=str(out), CPOD_EGO_MODE="probe-always",
                     CPOD_KEY_DIR=str(keys))
            secret = e["CPOD_ZENOH_PASSWORD_FILE"].removeprefix(SECRETS_DIR)
            e["CPOD_ZENOH_PASSWORD_FILE"] = str(ROOT / compose["secrets"][secret]["file"])
            cmd = [PY if c == "python" else c for c in svc["command"]]
            procs[name] = subprocess.Popen(cmd, cwd=ROOT, env=env(**e), stdout=subprocess.DEVNULL,
                                           stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 120
        while len(ended) < len(procs) and time.monotonic() < deadline:
            for name, p in procs.items():
                if name not in ended and p.poll() is not None:
                    ended[name] = time.monotonic()
            time.sleep(0.01)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        stop(router)
    logs = {n: p.stderr.read() for n, p in procs.items()}
    assert {n: p.returncode for n, p in procs.items()} == {name: 0 for name in procs}, {n: l[-500:] for n, l in logs.items()}
    # the world ends first, so `--exit-code-from world` stops no service that still has work to do
    assert min(ended, key=ended.get) == "world", ended
    assert not any("INSECURE" in log for log in logs.values())
    res = json.loads((out / "results.json").read_text())
    assert res["scenario"] == "t_junction" and res["ticks"] > 50 and res["late"] == []
    # the ego listens to the IOV all run (probe-always): maps went vehicle -> bridge -> vehicle through the ACL
    assert res["v2v_bytes_bridge"] == res["v2v_bytes_ego"] > 0
    assert res["rejected"]["total"] == 0


def test_a_compose_service_without_keys_stops_with_one_line_saying_how_to_make_them(tmp_path):
    compose = load_compose()
    svc = run_services(compose)["iov-iov"]
    e = {k: str(v) for k, v in svc["environment"].items()}
    e.update(CPOD_KEY_DIR=str(tmp_path / "empty"), CPOD_ZENOH_PASSWORD_FILE=str(ROOT / "deploy/zenoh/secrets/iov.password"))
    (tmp_path / "empty").mkdir()  # what docker makes of a bind mount whose host folder is missing
    r = subprocess.run([PY if c == "python" else c for c in svc["command"]], cwd=ROOT, env=env(**e),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "CPOD_KEY_DIR" in r.stderr and "docker compose run --rm keygen" in r.stderr and "INSECURE" not in r.stderr
