"""The ego service (``cpod-ego``): the ego's agent in the vehicle loop of :mod:`services.iov.service`.

It differs from an obstacle vehicle in its agent (through ``make_agent``, by ``--ego-mode``), in its
Decision messages, and in counting the V2V bytes it receives: at the end of the run it writes
``<out>/ego.json`` (``v2v_bytes`` and the maps received); the world takes its mode and rejections from it, and
``v2v_bytes_ego`` from the ego's RxStats (``vehicle/ego/received``).
"""

from __future__ import annotations

import json
import os
import sys

from cpod_common.wire import signing
from cpod_common.runner.recording import (EgoRecording, RecordedAgent, add_recording_args, close_recording, open_recording,
                                   recording_options)
from cpod_common.runner.service_agents import EGO_MODES, AgentUnavailable, default_ego_mode, make_agent
from cpod_common.runner.run_manifest import agree_with_world, manifest_of
from cpod_common.wire.transport import Startup, log, open_session, parse_or_exit, writable_out_dir
from services.iov.service import VehicleNode, await_bridge, build_parser as vehicle_parser, load_trial

SERVICE = "ego"
EGO_REPORT = "ego.json"


def build_parser():
    p = vehicle_parser("cpod-ego", ego=True)
    p.add_argument("--ego-mode", default=None,
                   help=f"decision mode: {', '.join(EGO_MODES)} [CPOD_EGO_MODE; default cpod once the planner "
                        f"imports, else driver]")
    add_recording_args(p)
    return p


def main(argv=None) -> int:
    # config
    parser = build_parser()
    args = parse_or_exit(parser, argv)
    mode = args.ego_mode or os.environ.get("CPOD_EGO_MODE") or default_ego_mode()
    if mode not in EGO_MODES:
        where = "--ego-mode" if args.ego_mode else "CPOD_EGO_MODE"
        print(f"cpod-ego: error: {where}: invalid mode {mode!r} (choose from {', '.join(EGO_MODES)})", file=sys.stderr)
        return 2
    scenario, trial = load_trial("cpod-ego", args)
    try:
        agent = make_agent(scenario, trial, scenario.ego.id, mode, args.seed)
    except AgentUnavailable as e:
        print(f"cpod-ego: error: --ego-mode: {e}", file=sys.stderr)
        return 2
    # recording (Rerun): the extended map, belief cubes and decisions, logged as the agent acts
    out = writable_out_dir(args, "cpod-ego")
    record, connect = recording_options(args)
    rec = open_recording(SERVICE, args.run_id, out, record=record, connect=connect)
    if rec is not None:
        agent = RecordedAgent(agent, EgoRecording(rec, scenario))
    keyring = signing.service_keyring("cpod-ego", args, scenario, scenario.ego.id)
    # session, the run's manifest, wiring
    startup = Startup("cpod-ego", args.startup_timeout_s)
    session = open_session(args, "cpod-ego", startup)
    agree_with_world(session, manifest_of(SERVICE, scenario.ego.id, args, scenario), startup, "cpod-ego",
                     args.connect)
    await_bridge(session, args, scenario, keyring, startup)
    node = VehicleNode(SERVICE, args, session, scenario, agent, latency_probe=args.latency_probe, keyring=keyring)
    # loop
    try:
        code = node.run()
        # shutdown: the byte count for the world's results, before the session closes
        if node.done_tick is not None and out is not None:
            out.mkdir(parents=True, exist_ok=True)
            tmp = out / (EGO_REPORT + ".tmp")
            tmp.write_text(json.dumps({**node.report(), "mode": mode, "ticks": node.done_tick}))
            tmp.replace(out / EGO_REPORT)  # the world polls for the file: it appears whole
        if node.done_tick is not None:
            node.linger()
        else:
            log(SERVICE, "stopped before the end of the run")
        return code
    finally:
        node.write_latency(out)
        node.close()
        close_recording(rec)
