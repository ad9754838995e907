"""Services started by hand: they find each other through `cpod router`, say what they wait for, give up with
a hint, announce themselves when up, and refuse to run another trial than the world's (the run manifest); once
the run is on, a world that goes away without ending it ends them too, with an error that says so.

Every service here is a Zenoh client of a real router process on a free loopback port (never the well-known
7447: the machine is shared), as the README's recipe runs them, only with that port in CPOD_CONNECT.
"""

import json
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .support import PY, ROOT, env, fast_scenario, free_ports, router_process, run_id, stop, wait_listening

BIN = Path(sys.executable).parent
README = ROOT / "README.md"
RECIPE_MARK = "<!-- the single-host recipe"


@pytest.fixture
def router():
    with router_process() as port:
        yield port


def start(args, port, folder: Path, **extra):
    e = env(CPOD_CONNECT=f"tcp/127.0.0.1:{port}", CPOD_OUT=str(folder), **extra)
    return subprocess.Popen([PY, "-m", *args], cwd=ROOT, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def finish(proc, timeout=60) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"{proc.args} still running after {timeout} s:\n{err}")
    return proc.returncode, err


def recipe() -> list[str]:
    text = README.read_text()
    block = text[text.index(RECIPE_MARK):]
    block = block[block.index("```sh\n") + 6:]
    return [line.split("#")[0].strip() for line in block[:block.index("```")].splitlines() if line.split("#")[0].strip()]


def test_the_readme_recipe_runs_the_t_junction_over_a_router(tmp_path):
    """Each line of the README's single-host recipe, as written, with the test's port in place of 7447."""
    (port,) = free_ports(1)
    e = env(CPOD_CONNECT=f"tcp/127.0.0.1:{port}", CPOD_RUN_ID=run_id("recipe"))
    background, router, fg, logs = [], None, None, []
    try:
        for line in recipe():
            words = shlex.split(line)
            if words[0] == "export":
                e.update(w.split("=", 1) for w in words[1:])
                continue
            if words[0] == "kill":  # the router, stopped below
                continue
            assert words[0].startswith(".venv/bin/"), line
            cmd = [str(BIN / words[0].removeprefix(".venv/bin/"))] + [w for w in words[1:] if w != "&"]
            if cmd[1:2] == ["router"]:
                cmd += ["--listen", f"tcp/127.0.0.1:{port}"]
            if words[-1] == "&":
                p = subprocess.Popen(cmd, cwd=tmp_path, env=e, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True)
                background.append(p)
                if cmd[1:2] == ["router"]:
                    router = p
                    wait_listening(port, p)
            else:
                fg = subprocess.run(cmd, cwd=tmp_path, env=e, capture_output=True, text=True, timeout=300)
                assert fg.returncode == 0, f"{line}: {fg.stderr[-2000:]}"
                logs.append(fg.stderr)
        assert router is not None and fg is not None
        for p in background:
            if p is not router:
                code, err = finish(p)
                assert code == 0, f"{p.args}: {err[-2000:]}"
                logs.append(err)
    finally:
        for p in background:
            if p.poll() is None:
                stop(p)
    res = json.loads((tmp_path / "runs" / "by-hand" / "results.json").read_text())
    assert res["scenario"] == "t_junction" and res["end_reason"] == "goal" and res["late"] == []
    assert res["manifest"]["seed"] == 0 and res["v2v_bytes_bridge"] == res["v2v_bytes_ego"]
    assert len(logs) == 6 and not any("INSECURE" in log for log in logs)  # keygen and five services


def test_a_service_with_another_seed_refuses_naming_both_values(router, tmp_path):
    rid = run_id("seed")
    world = start(["services.world", "--quiet", "--startup-timeout-s", "6"], router, tmp_path, CPOD_RUN_ID=rid)
    iov = start(["services.iov", "--vehicle", "iov", "--seed", "3"], router, tmp_path, CPOD_RUN_ID=rid)
    code, err = finish(iov)
    assert code == 2, err
    lines = [line for line in err.splitlines() if "error" in line]
    assert lines == ["cpod-iov: error: iov/iov refuses run '%s': its manifest differs from the world's: "
                     "seed: world 0, here 3" % rid], err
    code, err = finish(world)
    assert code == 3
    assert "iov/iov refuses this run: its manifest differs: seed: world 0, iov/iov 3" in err
    assert "iov/iov (it refused: seed: world 0, iov/iov 3)" in err.splitlines()[-1]


def test_a_service_with_another_scenario_file_refuses(router, tmp_path):
    rid = run_id("scenario")
    other = fast_scenario("t_junction", tmp_path)  # the same name, another [planner] table
    world = start(["services.world", "--quiet", "--startup-timeout-s", "4"], router, tmp_path, CPOD_RUN_ID=rid)
    ego = start(["services.ego", "--ego-mode", "driver", "--scenario", str(other)], router, tmp_path, CPOD_RUN_ID=rid)
    code, err = finish(ego)
    assert code == 2 and re.search(r"scenario_sha256: world [0-9a-f]{12}, here [0-9a-f]{12}", err), err
    assert "scenario: world" not in err  # the names agree: only the content differs
    finish(world)


def test_the_bridge_is_up_while_it_waits_for_the_vehicles(router, tmp_path):
    rid = run_id("bridge")
    world = start(["services.world", "--quiet", "--startup-timeout-s", "7"], router, tmp_path, CPOD_RUN_ID=rid)
    bridge = start(["services.v2v_bridge"], router, tmp_path, CPOD_RUN_ID=rid)
    code, err = finish(world)
    assert code == 3
    last = err.strip().splitlines()[-1]
    assert "not up: ego/ego, iov/hidden, iov/iov;" in last and "v2v_bridge" not in last, last
    assert "--run-id " + rid in last
    code, err = finish(bridge)  # the world's closing Tick ends it
    assert code == 0, err
    assert "[v2v_bridge] waiting for ego/ego, iov/hidden, iov/iov before tick 0" in err


def test_waiting_services_say_what_for_and_give_up_with_a_hint(router, tmp_path):
    (nothing,) = free_ports(1)
    t0 = time.monotonic()
    no_router = start(["services.iov", "--vehicle", "iov", "--startup-timeout-s", "6"], nothing, tmp_path,
                      CPOD_RUN_ID=run_id("alone"))
    no_world = start(["services.iov", "--vehicle", "iov", "--startup-timeout-s", "6"], router, tmp_path,
                     CPOD_RUN_ID=run_id("alone"))
    rid = run_id("nobridge")
    world = start(["services.world", "--quiet", "--startup-timeout-s", "8"], router, tmp_path, CPOD_RUN_ID=rid)
    no_bridge = start(["services.iov", "--vehicle", "hidden", "--startup-timeout-s", "6"], router, tmp_path,
                      CPOD_RUN_ID=rid)
    code, err = finish(no_router)
    assert code == 3
    assert f"[cpod-iov] waiting for the Zenoh router at tcp/127.0.0.1:{nothing} (5 s of 6 s)" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"cpod-iov: error: cannot open a Zenoh session --connect tcp/127.0.0.1:{nothing}")
    assert "nothing listens there after 6 s" in last and "cpod router" in last and " at /" not in last
    code, err = finish(no_world)
    assert code == 3
    assert "waiting for the world of run" in err
    last = err.strip().splitlines()[-1]
    assert "no world answered on cpod/" in last and "start cpod-world with the same --run-id" in last
    assert f"tcp/127.0.0.1:{router}" in last
    code, err = finish(no_bridge)
    assert code == 3 and "[cpod-iov] waiting for the V2V bridge (5 s of 6 s)" in err
    assert err.strip().splitlines()[-1].startswith("cpod-iov: error: the V2V bridge did not come up within 6 s")
    assert "start cpod-v2v-bridge with --run-id " + rid in err
    code, err = finish(world)
    assert code == 3 and "v2v_bridge/v2v_bridge" in err.strip().splitlines()[-1]
    assert time.monotonic() - t0 < 30


def test_a_wrong_login_fails_at_once_not_after_the_timeout(tmp_path):
    """A router that listens and refuses the login is no reason to wait: exit 3 at once."""
    with router_process("--config", str(ROOT / "deploy" / "zenoh" / "router.json5")) as port:
        wrong = tmp_path / "wrong"
        wrong.write_text("nope\n")
        t0 = time.monotonic()
        iov = start(["services.iov", "--vehicle", "iov", "--user", "iov", "--password-file", str(wrong)], port,
                    tmp_path, CPOD_RUN_ID=run_id("login"))
        code, err = finish(iov)
        assert code == 3 and time.monotonic() - t0 < 10 and "waiting for" not in err, err


def test_a_world_killed_mid_run_ends_every_service_by_hand_with_an_error(router, tmp_path):
    """Outside `cpod run` nobody stops the others when the world dies: each one notices its token gone, waits
    WORLD_GONE_GRACE_S for a done Tick that never comes, and exits 5 naming the tick, never waiting forever."""
    rid = run_id("worldlost")
    scenario = str(fast_scenario("t_junction", tmp_path))
    world = start(["services.world", "--scenario", scenario], router, tmp_path, CPOD_RUN_ID=rid)
    services = {"bridge": ["v2v_bridge"], "iov": ["iov", "--vehicle", "iov"], "hidden": ["iov", "--vehicle", "hidden"],
                "ego": ["ego", "--ego-mode", "driver"]}
    others = {name: start(["services." + args[0], "--scenario", scenario, *args[1:]], router, tmp_path,
                          CPOD_RUN_ID=rid) for name, args in services.items()}
    try:
        deadline = time.monotonic() + 90
        for line in world.stdout:  # the world's line per simulated second
            if line.split()[:1] == ["2.0"] or time.monotonic() > deadline:
                break
        assert world.poll() is None, "the world ended before t = 2 s"
        world.kill()
        world.wait()
        t_killed = time.monotonic()
        for name, proc in others.items():
            code, err = finish(proc, timeout=30)
            assert code == 5, f"{name}: {err[-2000:]}"
            (line,) = [ln for ln in err.splitlines() if "error:" in ln]
            assert "the world went away at tick " in line and "before the end of the run" in line, f"{name}: {line}"
        assert time.monotonic() - t_killed < 20  # the grace (5 s) and a little more, not a test's timeout
    finally:
        for proc in [world, *others.values()]:
            if proc.poll() is None:
                stop(proc)
