"""The run manifest: what one trial is, so that services started apart cannot run different trials together.

A service started by hand with another seed, another scenario file or another cpod would otherwise complete
the run with no warning and wrong metrics. The world answers queries on ``{ns}/world/manifest`` with its
:class:`~cpod_common.wire.messages.RunManifest`: the scenario's name and content digest, the seed, the clock, and
the versions of cpod, of the message schema and of Zenoh. Every other service asks with its own before it
declares its liveliness token (:func:`agree_with_world`): on any difference it refuses with one line naming
both values (exit 2) and the world logs the refusal and names it when it gives up waiting. The world writes
its manifest into ``results.json``.
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
import tomllib

from ..wire.keys import Keys
from ..wire.messages import SCHEMA_VERSION, MessageError, RunManifest, decode_as, encode
from ..wire.transport import EXIT_USAGE, Startup, ask
from .versions import cpod_version, distribution_version

ASK_TIMEOUT_S = 1.0  # one query for the world's manifest waits this long for the answer [s]
IDENTITY = ("service", "vehicle")  # who sends it: the only fields that may differ
_NOT_ID = re.compile(r"[^A-Za-z0-9_.-]")


def scenario_digest(scenario) -> str:
    """sha256 of the scenario's content as parsed (comments and layout do not count), hex."""
    data = tomllib.loads(scenario.path.read_text(encoding="utf-8"))
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _version(text: str) -> str:
    return _NOT_ID.sub("_", text)[:64] or "unknown"


def manifest_of(service: str, vehicle: str, args, scenario) -> RunManifest:
    """This service's manifest, from its resolved flags (``run_id``, ``seed``, ``clock``) and its scenario."""
    versions = {"cpod": cpod_version(), "messages": str(SCHEMA_VERSION),
                "eclipse-zenoh": distribution_version("eclipse-zenoh")}
    return RunManifest(service, vehicle, args.run_id, scenario.name, scenario_digest(scenario), int(args.seed),
                       getattr(args, "clock", "lockstep"), float(scenario.sim.dt),
                       {k: _version(v) for k, v in versions.items()})


def differences(run: RunManifest, mine: RunManifest) -> list[tuple[str, object, object]]:
    """(field, the run's value, this one's) for every field that differs, but who sends it."""
    out = []
    for name in RunManifest.__dataclass_fields__:
        if name in IDENTITY:
            continue
        a, b = getattr(run, name), getattr(mine, name)
        if name == "versions":
            out += [(f"versions.{k}", a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        elif a != b:
            out.append((name, a, b))
    return out


def describe(diffs, theirs: str, mine: str) -> str:
    """``seed: world 3, here 0; scenario: ...``: every difference with both values."""
    def shown(v):
        return "none" if v is None else v[:12] if isinstance(v, str) and len(v) == 64 else v

    return "; ".join(f"{name}: {theirs} {shown(a)}, {mine} {shown(b)}" for name, a, b in diffs)


def as_dict(m: RunManifest) -> dict:
    return {name: getattr(m, name) for name in RunManifest.__dataclass_fields__}


def agree_with_world(session, mine: RunManifest, startup: Startup, prog: str, connect=()) -> RunManifest:
    """Ask the world for the run's manifest (with this service's own) until it answers: the run's manifest when
    they agree; otherwise one line naming both values and exit 2. ``connect``: the endpoints, for the hint. Says every few seconds that it waits; after
    the startup timeout, gives up with the hint (exit 3); exits 0 when stopped while waiting."""
    key = Keys(mine.run_id).manifest()
    payload = encode(mine)
    while True:
        for data in ask(session, key, payload, min(ASK_TIMEOUT_S, max(startup.left(), 0.05))):
            try:
                run = decode_as(data, RunManifest)
            except MessageError as e:
                print(f"{prog}: error: the world's run manifest does not decode ({e})", file=sys.stderr)
                sys.exit(EXIT_USAGE)
            diffs = differences(run, mine)
            if diffs:
                print(f"{prog}: error: {mine.service}/{mine.vehicle} refuses run {mine.run_id!r}: its manifest differs "
                      f"from the world's: {describe(diffs, 'world', 'here')}", file=sys.stderr, flush=True)
                sys.exit(EXIT_USAGE)
            return run
        if startup.stopping.is_set():
            sys.exit(0)
        if startup.left() <= 0:
            via = f"the same Zenoh router ({', '.join(connect)})" if connect else "the same Zenoh network"
            startup.give_up(f"no world answered on {key} within {startup.timeout_s:g} s",
                            f"start cpod-world with the same --run-id ({mine.run_id!r}) on {via}")
        startup.waiting(f"the world of run {mine.run_id!r} (its run manifest on {key})")
        startup.pause(0.2)
