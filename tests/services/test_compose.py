"""docker-compose.yml: it validates against the Compose spec, and every service's command, run here with a
Python Zenoh router in place of zenohd and loopback in place of the router's host, completes the T-junction.

The router runs with the config and credentials that compose mounts into the zenohd container (user/password
auth and access control, docs/deployment.md), and every service logs in with the user and the password file
that compose gives it, so this is also a full run through the access control."""

import json
import subprocess
import sys

import pytest

from .support import PY, ROOT, env, free_ports, run_id, stop, wait_listening

COMPOSE = ROOT / "docker-compose.yml"
SECRETS_DIR = "/run/secrets/"  # where compose mounts a service's secrets


def test_compose_file_validates_against_the_compose_spec():
    pytest.importorskip("check_jsonschema", reason="check-jsonschema is not installed (add it to the dev extra)")
    r = subprocess.run([sys.executable, "-m", "check_jsonschema", "--builtin-schema", "vendor.compose-spec",
                        str(COMPOSE)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def load_compose() -> dict:
    yaml = pytest.importorskip("ruamel.yaml", reason="ruamel.yaml (a check-jsonschema dependency) is not installed")
    return yaml.YAML(typ="safe").load(COMPOSE.read_text())


def test_compose_runs_every_obstacle_vehicle_of_the_t_junction():
    from cpod_common import scenarios

    sc = scenarios.load("t_junction")
    services = load_compose()["services"]
    vehicles = {s["command"][s["command"].index("--vehicle") + 1] for s in services.values()
                if "--vehicle" in s.get("command", [])}
    assert vehicles == {v.id for v in sc.vehicles if v.id != sc.ego.id}
    assert services["router"]["image"] == "eclipse/zenoh:1.10.2"
    assert all(s["environment"]["CPOD_CONNECT"] == "tcp/router:7447" for n, s in services.items() if n != "router")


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
    for name, svc in compose["services"].items():
        if name == "router":
            continue
        e = svc["environment"]
        user, pw_file = e["CPOD_ZENOH_USER"], e["CPOD_ZENOH_PASSWORD_FILE"]
        assert pw_file.startswith(SECRETS_DIR) and pw_file.removeprefix(SECRETS_DIR) in svc["secrets"], name
        secret = (ROOT / compose["secrets"][pw_file.removeprefix(SECRETS_DIR)]["file"]).read_text().splitlines()[0]
        assert users[user] == secret.strip(), f"{name}: its password file does not match {dictionary.name}"
        assert user in subjects, f"{name}: user {user} has no ACL subject (it could do nothing)"
        seen.append(user)
    assert len(set(seen)) == len(seen), f"two services share a user: {seen}"


def test_each_compose_command_runs_locally_against_a_python_router(tmp_path):
    compose = load_compose()
    services = compose["services"]
    config, _ = router_files(compose)
    (port,) = free_ports(1)
    out = tmp_path / "run"
    rid = run_id("compose")
    router = subprocess.Popen([PY, "-m", "cpod_common.router", "--config", str(config),
                               "--listen", f"tcp/127.0.0.1:{port}"],
                              cwd=ROOT, env=env(), stderr=subprocess.PIPE, text=True)
    procs = {}
    try:
        wait_listening(port, router)
        for name, svc in services.items():
            if name == "router":
                continue
            e = {k: str(v) for k, v in svc["environment"].items()}
            e.update(CPOD_CONNECT=e["CPOD_CONNECT"].replace("router", "127.0.0.1").replace("7447", str(port)),
                     CPOD_CLOCK="lockstep", CPOD_RUN_ID=rid, CPOD_OUT=str(out), CPOD_EGO_MODE="probe-always")
            secret = e["CPOD_ZENOH_PASSWORD_FILE"].removeprefix(SECRETS_DIR)
            e["CPOD_ZENOH_PASSWORD_FILE"] = str(ROOT / compose["secrets"][secret]["file"])
            cmd = [PY if c == "python" else c for c in svc["command"]]
            procs[name] = subprocess.Popen(cmd, cwd=ROOT, env=env(**e), stdout=subprocess.DEVNULL,
                                           stderr=subprocess.PIPE, text=True)
        codes = {name: p.wait(120) for name, p in procs.items()}
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        stop(router)
    assert codes == {name: 0 for name in procs}, {n: procs[n].stderr.read()[-500:] for n in procs}
    res = json.loads((out / "results.json").read_text())
    assert res["scenario"] == "t_junction" and res["ticks"] > 50 and res["late"] == []
    # the ego listens to the IOV all run (probe-always): maps went vehicle -> bridge -> vehicle through the ACL
    assert res["v2v_bytes_bridge"] == res["v2v_bytes_ego"] > 0
