"""docker-compose.yml: it validates against the Compose spec, and every service's command, run here with a
Python Zenoh router in place of zenohd and loopback in place of the router's host, completes the T-junction."""

import json
import subprocess
import sys

import pytest

from .support import PY, ROOT, env, free_ports, run_id, stop, wait_listening

COMPOSE = ROOT / "docker-compose.yml"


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


def test_each_compose_command_runs_locally_against_a_python_router(tmp_path):
    services = load_compose()["services"]
    (port,) = free_ports(1)
    out = tmp_path / "run"
    rid = run_id("compose")
    router = subprocess.Popen([PY, "-m", "cpod_common.router", "--listen", f"tcp/127.0.0.1:{port}"],
                              cwd=ROOT, env=env(), stderr=subprocess.PIPE, text=True)
    procs = {}
    try:
        wait_listening(port, router)
        for name, svc in services.items():
            if name == "router":
                continue
            e = {k: str(v) for k, v in svc["environment"].items()}
            e.update(CPOD_CONNECT=e["CPOD_CONNECT"].replace("router", "127.0.0.1").replace("7447", str(port)),
                     CPOD_CLOCK="lockstep", CPOD_RUN_ID=rid, CPOD_OUT=str(out), CPOD_EGO_MODE="driver")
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
    assert res["v2v_bytes_bridge"] == res["v2v_bytes_ego"]
