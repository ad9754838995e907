"""Benchmark of the distributed lockstep run (not a test): ``python -m benchmarks.distributed``.

1. The real-time factor (simulated s per wall s of the world's tick loop) of a full T-junction run, with the
   ego on the driver model and listening to the IOV every tick (``probe-always``: the V2V path is busy), and
   with the planner (``cpod``) when it imports.
2. Its cost against the number of vehicle processes: 3, 6 and 12, from generated T-junctions with more
   obstacle vehicles on the main road.
3. The latency a SensingMap takes through the bridge, against the same payload put straight from the IOV to
   the ego on a raw Zenoh key, in the same run (one-way, CLOCK_MONOTONIC shared by the processes). Both are
   timed at the ego once it has checked the map the same way (envelope, signature, body): the difference is
   what the bridge adds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from cpod_common.world import scenarios
from cpod_common.runner.launcher import Launcher, local_services
from cpod_common.runner.service_agents import ego_agent_import_error

GOAL_RTF = 10.0


def generated_t_junction(n_vehicles: int, folder: Path) -> Path:
    """The T-junction with ``n_vehicles - 3`` extra obstacle vehicles queued on the main road (not connected)."""
    text = scenarios.resolve("t_junction").read_text()
    text = text.replace('name = "t_junction"', f'name = "t_junction_{n_vehicles}"')
    for i in range(n_vehicles - 3):
        text += (f'\n[[vehicles]]\nid = "main{i}"\nrole = "obstacle"\nroute = "main_east"\nconnected = false\n'
                 f'start = {{ s_m = {160.0 + 14.0 * i} }}\nspeed_mps = 9.0\n')
    path = folder / f"t_junction_{n_vehicles}.toml"
    path.write_text(text)
    return path


def run(scenario_arg: str, mode: str, seed: int, out: Path, latency: bool = False) -> tuple[dict, float]:
    scenario = scenarios.load(scenario_arg)
    extra = {"ego": ["--latency-probe"], "iov-iov": ["--latency-probe"]} if latency else None
    specs = local_services(scenario, scenario_arg=scenario_arg, run_id=f"bench-{out.name}-{time.time_ns() % 10**9}",
                           seed=seed, mode=mode, clock="lockstep", out=out, tick_timeout_s=5.0, extra=extra,
                           latency_probe=latency)  # the ACL of the run lets the raw probe key through
    next(s for s in specs if s.name == "world").argv.append("--quiet")
    launcher = Launcher(specs, out / "logs")
    wall = time.perf_counter()
    launcher.start()
    code, reason = launcher.wait(900)
    wall = time.perf_counter() - wall
    if code != 0:
        raise SystemExit(f"benchmark run failed: {reason}")
    return json.loads((out / "results.json").read_text()), wall


def latency_ms(out: Path) -> tuple[list[float], list[float]]:
    tx = {(s, q): t for s, q, t in json.loads((out / "latency-iov.json").read_text())["tx"]}
    ego = json.loads((out / "latency-ego.json").read_text())
    bridged = [1e3 * (t - tx[(s, q)]) for s, q, t in ego["rx"] if (s, q) in tx]
    raw = [1e3 * (t - tx[(s, q)]) for s, q, t in ego["raw"] if (s, q) in tx]
    return bridged, raw


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.distributed", description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--repeat", type=int, default=2, help="runs per configuration (the best is reported)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="cpod-bench-") as tmp:
        tmp = Path(tmp)
        print("1. T-junction, lockstep, every service its own process (5 processes: world, bridge, 3 vehicles)")
        modes = ["driver", "probe-always"] + (["cpod"] if ego_agent_import_error() is None else [])
        for mode in modes:
            best = None
            for r in range(args.repeat):
                res, wall = run("t_junction", mode, args.seed, tmp / f"tj-{mode}-{r}")
                if best is None or res["realtime_factor"] > best[0]["realtime_factor"]:
                    best = (res, wall)
            res, wall = best
            print(f"   ego {mode:13s} {res['sim_s']:5.1f} s simulated in {res['wall_s']:5.2f} s of tick loop "
                  f"({wall:5.2f} s with start-up): real-time factor {res['realtime_factor']:6.1f}x"
                  f"{'  (goal >= 10x: met)' if res['realtime_factor'] >= GOAL_RTF else '  (goal >= 10x: NOT met)'}"
                  f"  V2V {res['v2v_bytes_bridge']} B")
        print("2. cost against the number of vehicle processes (ego probe-always, generated T-junctions)")
        base = None
        for n in (3, 6, 12):
            path = generated_t_junction(n, tmp)
            best = None
            for r in range(args.repeat):
                res, wall = run(str(path), "probe-always", args.seed, tmp / f"n{n}-{r}")
                if best is None or res["realtime_factor"] > best[0]["realtime_factor"]:
                    best = (res, wall)
            res, wall = best
            per_tick_ms = 1e3 * res["wall_s"] / res["ticks"]
            base = base or per_tick_ms
            print(f"   {n:2d} vehicles ({n + 2:2d} processes): {per_tick_ms:6.2f} ms per tick "
                  f"({per_tick_ms / base:4.2f}x of 3), real-time factor {res['realtime_factor']:6.1f}x, "
                  f"start-up + run {wall:5.2f} s")
        print("3. one-way latency of a SensingMap, IOV -> ego, in the same run (ego probe-always)")
        out = tmp / "latency"
        run("t_junction", "probe-always", args.seed, out, latency=True)
        bridged, raw = latency_ms(out)
        mb, mr = statistics.median(bridged), statistics.median(raw)
        q = lambda xs: sorted(xs)[int(0.95 * (len(xs) - 1))]
        print(f"   through the bridge: median {mb:6.3f} ms, p95 {q(bridged):6.3f} ms  ({len(bridged)} maps)")
        print(f"   raw Zenoh put/sub : median {mr:6.3f} ms, p95 {q(raw):6.3f} ms  ({len(raw)} maps)")
        print(f"   ratio bridge/raw  : {mb / mr:5.2f}x (median)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
