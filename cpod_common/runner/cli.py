"""The ``cpod`` console command.

    cpod scenarios                       list the scenarios available by name
    cpod run --scenario t_junction       run one trial and write DIR/results.json
    cpod eval --scenario t_junction      paired trials per mode: DIR/trials.csv, DIR/summary.json
    cpod sweep --vary KEY=LO:HI:N        a paired eval at every point of a grid: DIR/points.csv, DIR/pairs.csv
    cpod frontier --scenario S           safety against bytes of every sharing policy: DIR/frontier.csv
    cpod report DIR                      the figures of an eval, a sweep or a frontier folder
    cpod router                          a Zenoh router on tcp/127.0.0.1:7447, for services started by hand

``cpod run`` starts every service as its own process (world, V2V bridge, ego, one per obstacle vehicle),
each a client of a Zenoh router of the run's own on loopback (per-run passwords and access control:
cpod_common.runner.launcher), waits for the run to end and prints its summary. ``--in-process`` runs
the same agents in the in-process lockstep :class:`~cpod_common.runner.simulation.Simulation` instead (the
reference the distributed lockstep run must match exactly).
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
import time
from pathlib import Path

from . import eval_cli, frontier_cli, run_console, sweep_cli
from ..planning.planner_config import load_scenario
from ..world import scenarios
from ..command_line import OneLineParser, VersionAction
from ..wire.keys import validate_run_id
from .launcher import (RECORDED_SERVICES, Launcher, RunLog, finite_or_null, local_services,
                       recording_outcome)
from ..out_folder import OutFolderError, writable_folder
from ..wire.transport import EXIT_STARTUP, nonneg_int_arg, pos_float_arg
from .service_agents import EGO_MODES, AgentUnavailable, default_ego_mode, make_agents
from .simulation import Simulation
from .versions import version_line

RUN_TIMEOUT_S = 600.0  # a local run that has not finished by then is stopped [s]
SCENARIO_COLUMNS = ("name", "description", "file")


def _run_id(text: str) -> str:
    try:
        return validate_run_id(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid run id {text!r} (1..64 characters of [A-Za-z0-9_.-])") from None


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="cpod", description="Cooperative perception on demand.")
    parser.add_argument("--version", action=VersionAction, version=version_line())
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="list the scenarios available by name")
    run = sub.add_parser("run", help="run one trial of a scenario, every vehicle its own process")
    run.add_argument("--scenario", default="t_junction", help="a scenario name (see `cpod scenarios`) or a TOML path")
    run.add_argument("--ego-mode", choices=EGO_MODES, default=None,
                     help="the ego's decision mode (default: cpod once the planner is there, else driver)")
    run.add_argument("--mode", choices=EGO_MODES, default=None, dest="deprecated_mode",
                     help="deprecated: the same as --ego-mode (a service's --mode is its Zenoh mode)")
    run.add_argument("--seed", type=nonneg_int_arg, default=0, help="selects the trial and seeds all noise")
    run.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                     help="lockstep: deterministic, as fast as the services go; realtime: ticks on the wall clock")
    run.add_argument("--tick-timeout-s", type=pos_float_arg, default=5.0,
                     help="lockstep: how long a tick waits for a vehicle before holding its last command [s]")
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/<run_id>)")
    run.add_argument("--run-id", type=_run_id, default=None, help="the Zenoh namespace cpod/<run_id> (default: generated)")
    run.add_argument("--in-process", action="store_true", help="run the in-process Simulation instead of the services")
    run.add_argument("--quiet", action="store_true", help="print only the summary")
    run.add_argument("--rerun-connect", default=None, metavar="URL",
                     help="also stream the recording live to a running Rerun viewer, "
                          "e.g. rerun+http://127.0.0.1:9876/proxy")
    run.add_argument("--no-recording", action="store_true",
                     help="no Rerun recording (by default DIR/recording.rrd, merged from every service's own .rrd)")
    eval_cli.add_subcommands(sub)  # cpod eval, cpod report
    sweep_cli.add_subcommand(sub)  # cpod sweep
    frontier_cli.add_subcommand(sub)  # cpod frontier
    sub.add_parser("router", add_help=False,  # its own flags: `cpod router --help` (main hands them over)
                   help="a Zenoh router, by default on tcp/127.0.0.1:7447 where every service connects")
    keygen = sub.add_parser("keygen", help="an Ed25519 key pair per service and vehicle: signed maps, link "
                                           "requests and liveliness tokens")
    keygen.add_argument("--scenario", default="t_junction", help="a scenario name or a TOML path")
    keygen.add_argument("--out", type=Path, required=True, help="the key directory: <id>.key and <id>.pub")
    keygen.add_argument("--force", action="store_true", help="replace keys already there")
    keygen.set_defaults(handler=cmd_keygen)
    return parser


def cmd_keygen(args) -> int:
    """``cpod keygen``: fresh keys for every identity of a run of the scenario (docs/security.md)."""
    from ..wire.roster import RosterError, ids
    from ..wire.signing import KeyDirError, generate

    try:
        scenario = load_scenario(args.scenario)
        owners = ids(scenario)
    except (scenarios.ScenarioError, RosterError) as e:
        print(f"cpod: error: --scenario: {e}", file=sys.stderr)
        return 2
    try:
        files = generate(owners, writable_folder(args.out), force=args.force)
    except OutFolderError as e:
        print(f"cpod: error: {e}", file=sys.stderr)
        return 2
    except KeyDirError as e:
        print(f"cpod: error: --out: {e}", file=sys.stderr)
        return 2
    print(f"{len(files) // 2} key pairs for {scenario.name} ({', '.join(owners)}) in {args.out}; give the "
          f"services --key-dir {args.out} (or CPOD_KEY_DIR); each service needs its own .key and every .pub")
    return 0


def cmd_scenarios(_args) -> int:
    found = sorted(scenarios.available().items())
    rows = [(name, load_scenario(path).description, str(path)) for name, path in found]
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(SCENARIO_COLUMNS[:2])]
    for row in [SCENARIO_COLUMNS] + rows:
        print(f"{row[0]:{widths[0]}s}  {row[1]:{widths[1]}s}  {row[2]}".rstrip())
    return 0


def _print_summary(res: dict, sim_dt: float, wall: float, out: Path) -> None:
    def num(key, fmt):
        v = res.get(key)
        return "n/a" if v is None else format(v, fmt)

    print(f"summary: {res['ticks']} ticks ({res['ticks'] * sim_dt:.1f} s simulated in {wall:.2f} s wall), "
          f"collisions {res['collisions']}, MOC {num('moc_m', '.2f')} m, BOC {num('boc_m', '.2f')} m, "
          f"time to goal {num('time_to_goal_s', '.1f')} s, active {num('active_share', '.2f')}, "
          f"V2V bytes {res.get('v2v_bytes_bridge')} (bridge) / {res.get('v2v_bytes_ego')} (ego)")
    print(f"results: {out / 'results.json'}")


def run_in_process(args, scenario, mode: str, out: Path) -> int:
    trial = scenario.draw(args.seed)
    sim = Simulation(scenario, args.seed, agents=make_agents(scenario, trial, mode, args.seed), trial=trial)
    per_second = round(1.0 / scenario.sim.dt)
    ids = sim.world.ids
    log = RunLog()
    if not args.quiet:
        print(f"scenario {scenario.name}, seed {args.seed}: in-process lockstep world, ego mode {mode}")
        print(run_console.header(ids))

    def on_tick(s: Simulation, controls):
        w = s.world
        decision = getattr(s.agents[s.ego], "last_decision", None)
        log.tick(w.tick - 1, controls, decision if decision is not None and decision.tick == w.tick - 1 else None)
        if not args.quiet and w.tick % per_second == 0:
            print(run_console.line(w.t, w, ids, w.clearance(s.ego, s.iov) if s.iov else None, decision))

    wall = time.perf_counter()
    result = sim.run(on_tick)
    wall = time.perf_counter() - wall
    res = log.results(scenario=scenario.name, mode=mode, seed=args.seed, ticks=result.ticks,
                      collisions=result.collisions, metrics=result.metrics, late=result.late,
                      v2v_bytes_bridge=result.metrics["v2v_bytes"], v2v_bytes_ego=result.metrics["v2v_bytes"],
                      end_reason=result.end_reason,
                      extra={"engine": "in-process", "clock": "lockstep", "wall_s": round(wall, 3)})
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(finite_or_null(res), indent=2) + "\n")
    _print_summary(finite_or_null(res), scenario.sim.dt, wall, out)
    return 0


def failed_results(scenario, mode: str, seed: int, run_id: str, reason: str, started: bool = True) -> dict:
    """``results.json`` of a distributed run whose world wrote none: who ran, and the launcher's reason
    (``started``: False when the start failed: no tick was done)."""
    return {"scenario": scenario.name, "mode": mode, "seed": seed, "run_id": run_id, "engine": "distributed",
            "partial": True, "ticks_done": None if started else 0,
            "end_reason": "failed" if started else "start_failed", "error": reason}


def run_distributed(args, scenario, mode: str, run_id: str, out: Path) -> int:
    specs = local_services(scenario, scenario_arg=str(args.scenario), run_id=run_id, seed=args.seed, mode=mode,
                           clock=args.clock, out=out, tick_timeout_s=args.tick_timeout_s,
                           record=not args.no_recording, rerun_connect=args.rerun_connect)
    if args.quiet:
        next(s for s in specs if s.name == "world").argv.append("--quiet")
    if not args.quiet:
        print(f"cpod run: {len(specs)} services ({', '.join(s.name for s in specs)}), run {run_id}, ego mode {mode}, "
              f"logs in {out / 'logs'}", flush=True)
    results = out / "results.json"
    results.unlink(missing_ok=True)
    (out / "ego.json").unlink(missing_ok=True)
    launcher = Launcher(specs, out / "logs")
    wall = time.perf_counter()
    launcher.start()
    code, reason = launcher.wait(RUN_TIMEOUT_S)
    wall = time.perf_counter() - wall
    if code != 0:  # a signal, the ego lost, a failure: keep what there is (docs/faults.md)
        print(f"cpod: error: {reason}", file=sys.stderr, flush=True)
        try:
            res = json.loads(results.read_text())
        except (OSError, ValueError):
            res = None
        if res is None:  # the world wrote none (it was killed, or the start failed first): say why in one anyway
            res = failed_results(scenario, mode, args.seed, run_id, reason, started=code != EXIT_STARTUP)
            results.write_text(json.dumps(res, indent=2) + "\n")
            print(f"results (the run failed, no metrics): {results}", flush=True)
        elif res.get("partial"):
            print(f"partial results: {res['ticks_done']} ticks done ({res.get('end_reason')}): {results}", flush=True)
        if not args.no_recording and any((out / f"{s}.rrd").is_file() for s in RECORDED_SERVICES):
            ok, line = recording_outcome(out)
            print(line if ok else f"cpod: error: {line}", file=sys.stdout if ok else sys.stderr, flush=True)
        return code
    try:
        res = json.loads(results.read_text())
    except (OSError, ValueError) as e:
        print(f"cpod: error: the world wrote no results ({e})", file=sys.stderr)
        return 1
    _print_summary(res, scenario.sim.dt, wall, out)
    for ev in res.get("events") or []:
        print(f"event: tick {ev['tick']}: {ev['kind']} {ev.get('vehicle') or ev.get('service')}")
    if not args.no_recording:
        ok, line = recording_outcome(out)
        print(line if ok else f"cpod: error: {line}", file=sys.stdout if ok else sys.stderr)
        return 0 if ok else 1
    return 0


def cmd_run(args) -> int:
    if args.deprecated_mode is not None:
        print("cpod run: --mode is deprecated, use --ego-mode (the services' --mode is the Zenoh mode)",
              file=sys.stderr)
        if args.ego_mode not in (None, args.deprecated_mode):
            print(f"cpod: error: --mode {args.deprecated_mode} and --ego-mode {args.ego_mode} disagree",
                  file=sys.stderr)
            return 2
    scenario = load_scenario(args.scenario)
    mode = args.ego_mode or args.deprecated_mode or default_ego_mode()
    run_id = args.run_id or f"{scenario.name}-{args.seed}-{mode}-{time.strftime('%Y%m%d-%H%M%S')}-{secrets.token_hex(2)}"
    out = args.out or Path("runs") / run_id
    try:
        writable_folder(out)
    except OutFolderError as e:
        print(f"cpod: error: {e}", file=sys.stderr)
        return 2
    try:
        if args.in_process:
            from ..world.link_model import services_only

            why = services_only(scenario.link)
            if why:
                print(f"cpod: error: --in-process: {scenario.name}: {why}; run without --in-process", file=sys.stderr)
                return 2
            return run_in_process(args, scenario, mode, out)
        make_agents(scenario, scenario.draw(args.seed), mode, args.seed)  # a mode that cannot run fails here, once
        return run_distributed(args, scenario, mode, run_id, out)
    except AgentUnavailable as e:
        print(f"cpod: error: --ego-mode: {e}", file=sys.stderr)
        return 2


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["router"]:
        from ..wire.router import main as router_main

        return router_main(argv[1:], prog="cpod router")
    args = build_parser().parse_args(argv)
    try:
        handler = getattr(args, "handler", None) or {"scenarios": cmd_scenarios, "run": cmd_run}[args.command]
        return handler(args)
    except scenarios.ScenarioError as e:
        print(f"cpod: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
