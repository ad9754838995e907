"""Who may do what on a run's Zenoh router: the users, their passwords, and the access-control list.

One Zenoh user per identity of the run (cpod_common.wire.roster: ``world``, ``v2v_bridge`` and every vehicle),
each logging in with its own password (Zenoh's ``transport/auth/usrpwd``). The access-control list
(Zenoh's ``access_control``) denies everything by default and lets each user use only the keys of its role,
so that a vehicle may publish only on its own keys and cannot read the ground truth, and nobody but a
service of the run may declare its liveliness token. ``cpod run`` starts a router with this list for each
run (``ns`` = the run's own ``cpod/<run_id>``); the compose deployment's ``deploy/zenoh/router.json5`` is
:func:`deployment_config` rendered by :func:`render_json5` (for any run id, ``cpod/*``), and
``python -m cpod_common.runner.access_control`` writes it again. docs/deployment.md has the table.

Flows are seen from the router: ``ingress`` is what a user sends (its puts, its subscriber and token
declarations), ``egress`` what the router forwards to it (the samples it subscribed to, and the subscriber
declarations its publishers need to know they are matched: a Zenoh client sends a sample only when it knows
that some subscriber wants it). A message passes only if an allow rule's key expression includes its key.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import sys
from pathlib import Path

from ..wire import roster

DEPLOYMENT_NS = "cpod/*"  # the deployment's rules hold for any run id
PASSWORD_BYTES = 24  # 32 URL-safe characters: never a ':' (the dictionary's separator) nor a newline
DEPLOY_FILE = Path(__file__).resolve().parents[2] / "deploy" / "zenoh" / "router.json5"


def _rule(rid: str, flow: str, messages, keys) -> dict:
    return {"id": rid, "permission": "allow", "flows": [flow], "messages": list(messages), "key_exprs": list(keys)}


def rule_groups(scenario, ns: str = DEPLOYMENT_NS, latency_probe: bool = False) -> list[tuple[str, list[dict]]]:
    """The rules, in groups with what each is for: (comment, rules). ``latency_probe``: also the benchmark's
    raw map key, vehicle to vehicle (``services.iov --latency-probe``; never in a deployment)."""
    alive = f"{ns}/alive"
    groups = [
        ("liveliness (every service): watch who is alive", [
            _rule("every service: watch tokens", "ingress", ["declare_liveliness_subscriber", "liveliness_query"],
                  [f"{alive}/**"]),
            _rule("every service: see tokens", "egress", ["liveliness_token"], [f"{alive}/**"])]),
        ("the run manifest: every service but the world asks the world's queryable, with its own manifest", [
            _rule("manifest: ask", "ingress", ["query"], [f"{ns}/world/manifest"]),
            _rule("manifest: answered", "egress", ["reply", "declare_queryable"], [f"{ns}/world/manifest"])]),
    ]
    world_out = [f"{ns}/world/tick", f"{ns}/world/truth", f"{ns}/vehicle/*/sensors"]
    world_in = [f"{ns}/vehicle/*/control", f"{ns}/vehicle/*/decision", f"{ns}/vehicle/*/received", f"{ns}/v2v/stats",
                f"{ns}/v2v/uplink"]
    groups.append(("world", [
        _rule("world: put", "ingress", ["put"], world_out),
        _rule("world: matched", "egress", ["declare_subscriber"], world_out),
        _rule("world: subscribe", "ingress", ["declare_subscriber"], world_in),
        _rule("world: receive", "egress", ["put"], world_in),
        _rule("world: token", "ingress", ["liveliness_token"], [f"{alive}/world/world/*"]),
        _rule("world: manifest", "ingress", ["declare_queryable", "reply"], [f"{ns}/world/manifest"]),
        _rule("world: manifest asked", "egress", ["query"], [f"{ns}/world/manifest"])]))
    bridge_out = [f"{ns}/v2v/rx/*/*", f"{ns}/v2v/stats", f"{ns}/v2v/uplink"]
    bridge_in = [f"{ns}/world/tick", f"{ns}/world/truth", f"{ns}/vehicle/*/control", f"{ns}/v2v/tx/*",
                 f"{ns}/v2v/request/*"]
    groups.append(("V2V bridge (the radio channel; part of the environment: it takes the link range from the "
                   "true positions)", [
        _rule("bridge: put", "ingress", ["put"], bridge_out),
        _rule("bridge: matched", "egress", ["declare_subscriber"], bridge_out),
        _rule("bridge: subscribe", "ingress", ["declare_subscriber"], bridge_in),
        _rule("bridge: receive", "egress", ["put"], bridge_in),
        _rule("bridge: token", "ingress", ["liveliness_token"], [f"{alive}/v2v_bridge/v2v_bridge/*"])]))
    every_in = ([f"{ns}/world/tick", f"{ns}/v2v/stats", f"{ns}/v2v/uplink"]
                + ([f"{ns}/bench/raw/*"] if latency_probe else []))
    # the world and the bridge subscribe to vehicle/*/control, the bridge to v2v/request/*: a vehicle's
    # publishers on those keys are matched only once that declaration reaches it (it learns that someone
    # listens, nothing more)
    matched = [f"{ns}/vehicle/*/control", f"{ns}/v2v/request/*"] + ([f"{ns}/bench/raw/*"] if latency_probe else [])
    groups.append(("every vehicle", [
        _rule("every vehicle: subscribe", "ingress", ["declare_subscriber"], every_in),
        _rule("every vehicle: receive", "egress", ["put"], every_in),
        _rule("every vehicle: matched", "egress", ["declare_subscriber"], matched)]))
    for m in roster.members(scenario)[2:]:
        v = m.id
        own = [f"{ns}/vehicle/{v}/control", f"{ns}/vehicle/{v}/decision", f"{ns}/vehicle/{v}/received",
               f"{ns}/v2v/tx/{v}", f"{ns}/v2v/request/{v}"] + ([f"{ns}/bench/raw/{v}"] if latency_probe else [])
        mine = [f"{ns}/vehicle/{v}/sensors", f"{ns}/v2v/rx/{v}/*"]
        groups.append((f"vehicle {v} (service {m.service})", [
            _rule(f"vehicle {v}: put", "ingress", ["put"], own),
            _rule(f"vehicle {v}: matched", "egress", ["declare_subscriber"], own),
            _rule(f"vehicle {v}: subscribe", "ingress", ["declare_subscriber"], mine),
            _rule(f"vehicle {v}: receive", "egress", ["put"], mine),
            _rule(f"vehicle {v}: token", "ingress", ["liveliness_token"], [f"{alive}/{m.service}/{v}/*"])]))
    return groups


def access_control(scenario, ns: str = DEPLOYMENT_NS, latency_probe: bool = False) -> dict:
    """Zenoh's ``access_control`` section for a run of ``scenario`` under ``ns``."""
    groups = rule_groups(scenario, ns, latency_probe)
    ids = lambda prefix: [r["id"] for _, rules in groups for r in rules if r["id"].startswith(prefix)]  # noqa: E731
    vehicles = roster.members(scenario)[2:]
    subjects = [{"id": roster.WORLD, "usernames": [roster.WORLD]}, {"id": roster.BRIDGE, "usernames": [roster.BRIDGE]}]
    subjects += [{"id": f"vehicle {m.id}", "usernames": [m.id]} for m in vehicles]
    policies = [
        {"id": roster.WORLD, "subjects": [roster.WORLD], "rules": ids("every service") + ids("world:")},
        {"id": roster.BRIDGE, "subjects": [roster.BRIDGE],
         "rules": ids("every service") + ids("manifest:") + ids("bridge:")},
        {"id": "every vehicle", "subjects": [f"vehicle {m.id}" for m in vehicles],
         "rules": ids("every service") + ids("manifest:") + ids("every vehicle:")}]
    policies += [{"id": f"vehicle {m.id}", "subjects": [f"vehicle {m.id}"], "rules": ids(f"vehicle {m.id}:")}
                 for m in vehicles]
    return {"enabled": True, "default_permission": "deny", "rules": [r for _, rules in groups for r in rules],
            "subjects": subjects, "policies": policies}


def router_config(scenario, listen: list[str], dictionary_file: str, ns: str = DEPLOYMENT_NS,
                  latency_probe: bool = False) -> dict:
    """A router's whole Zenoh config: logins from ``dictionary_file`` and the access control of the run."""
    return {"mode": "router", "listen": {"endpoints": list(listen)}, "scouting": {"multicast": {"enabled": False}},
            "transport": {"shared_memory": {"enabled": False}, "auth": {"usrpwd": {"dictionary_file": dictionary_file}}},
            "access_control": access_control(scenario, ns, latency_probe)}


def users(scenario) -> list[str]:
    return roster.ids(scenario)


# ------------------------------------------------------------------------------------------ passwords
def new_password() -> str:
    return secrets.token_urlsafe(PASSWORD_BYTES)


def write_private(path: Path, text: str) -> None:
    """``text`` into ``path``, readable by its owner only (0600), whole or not at all."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(text)
    tmp.replace(path)


def write_credentials(folder: Path, passwords: dict[str, str]) -> Path:
    """The router's dictionary ``folder/credentials.txt`` (``user:password`` lines) and one
    ``folder/secrets/<user>.password`` per user (the only file that user's service is given); returns the
    dictionary's path."""
    for user, password in passwords.items():
        write_private(password_file(folder, user), password + "\n")
    dictionary = folder / "credentials.txt"
    write_private(dictionary, "".join(f"{u}:{pw}\n" for u, pw in passwords.items()))
    return dictionary


def password_file(folder: Path, user: str) -> Path:
    return folder / "secrets" / f"{user}.password"


# ------------------------------------------------------------------------------------------ the deployment
DEPLOYMENT_HEADER = """\
// The Zenoh router of the compose deployment (eclipse/zenoh 1.10.2, or `python -m cpod_common.wire.router`).
// Written by `python -m cpod_common.runner.access_control` (cpod_common/runner/access_control.py): edit that and run it
// again, not this file (tests/runner/test_access_control.py checks that the two agree).
//
// Every service and vehicle is a client of this router and logs in with its own user name and password
// (transport/auth/usrpwd; the dictionary is credentials.txt, one `user:password` line each). Access control
// denies everything by default; the policies below allow each user only the keys of its role, so that a
// vehicle may publish only on its own keys and cannot read the ground truth, and only a service may declare
// its own liveliness token (whose last chunk is its signed proof, cpod_common.wire.liveliness).
// docs/deployment.md has the table, how to add a vehicle and how to make new passwords.
//
// Key expressions are those of cpod_common/wire/keys.py, under cpod/<run_id> for any run id (`cpod/*`).
// Flows are seen from the router: `ingress` is what a user sends to the router (its puts, its subscriber
// declarations), `egress` what the router forwards to that user (the samples it subscribed to, and the
// subscriber declarations its publishers need to know they are matched: Zenoh clients only send a sample
// that some subscriber wants). A message is allowed only if an allow rule's key expression includes its key.
"""


def deployment_config(scenario) -> dict:
    return router_config(scenario, ["tcp/0.0.0.0:7447"], "credentials.txt")


WIDTH = 118  # of a line of the rendered file [characters]


def _json5_line(d: dict, indent: str) -> str:
    """``{ key: value, ... },``, wrapped onto further lines (within a list too) when one would be too long."""
    pieces = []  # what must stay on one line; consecutive pieces are separated by ", " (items and list entries)
    for k, v in d.items():
        if isinstance(v, list) and v:
            entries = [json.dumps(e) for e in v]
            entries[0] = f"{k}: [{entries[0]}"
            entries[-1] += "]"
            pieces += entries
        else:
            pieces.append(f"{k}: {json.dumps(v)}")
    lines, line = [], f"{indent}{{ {pieces[0]}"
    for piece in pieces[1:]:
        if len(line) + len(piece) + 3 > WIDTH:  # ", " before it and "," after
            lines.append(line + ",")
            line = f"{indent}  {piece}"
        else:
            line += f", {piece}"
    return "\n".join(lines + [line + " },"])


def _comment(text: str, indent: str) -> list[str]:
    words, lines, line = text.split(), [], f"{indent}// {'-' * 16}"
    for w in words:
        if len(line) + len(w) + 1 > WIDTH:
            lines.append(line)
            line = f"{indent}//"
        line += " " + w
    return lines + [line]


def render_json5(scenario) -> str:
    """``deploy/zenoh/router.json5``: :func:`deployment_config` with the comments that say why."""
    conf = deployment_config(scenario)
    acl = conf["access_control"]
    out = [DEPLOYMENT_HEADER + "{",
           f'  mode: "router",',
           f"  listen: {{ endpoints: {json.dumps(conf['listen']['endpoints'])} }},",
           "  scouting: { multicast: { enabled: false } },",
           "  transport: {",
           "    shared_memory: { enabled: false },",
           "    // relative to the router's working directory: the folder of this file (compose sets working_dir;",
           "    // cpod_common.wire.router resolves it against this file's folder)",
           f"    auth: {{ usrpwd: {{ dictionary_file: {json.dumps(conf['transport']['auth']['usrpwd']['dictionary_file'])} }} }},",
           "  },",
           "  access_control: {",
           "    enabled: true,",
           '    default_permission: "deny",',
           "    rules: ["]
    for comment, rules in rule_groups(scenario):
        out += _comment(comment, "      ")
        out += [_json5_line(r, "      ") for r in rules]
        out.append("")
    out[-1] = "    ],"
    out.append("    subjects: [")
    out += [_json5_line(s, "      ") for s in acl["subjects"]]
    out += ["    ],", "    policies: ["]
    out += [_json5_line(p, "      ") for p in acl["policies"]]
    out += ["    ],", "  },", "}", ""]
    return "\n".join(out)


def main(argv=None) -> int:
    from ..planning.planner_config import load_scenario
    from ..world import scenarios

    p = argparse.ArgumentParser(prog="python -m cpod_common.runner.access_control",
                                description="Write the compose deployment's router config (users, access control).")
    p.add_argument("--scenario", default="t_junction", help="the scenario whose vehicles get a user [%(default)s]")
    p.add_argument("--out", type=Path, default=DEPLOY_FILE, help="where to write it [%(default)s]")
    args = p.parse_args(argv)
    try:
        text = render_json5(load_scenario(args.scenario))
    except (scenarios.ScenarioError, roster.RosterError) as e:
        print(f"{p.prog}: error: --scenario: {e}", file=sys.stderr)
        return 2
    args.out.write_text(text)
    print(f"{args.out}: the router of {args.scenario}'s users; then python deploy/zenoh/make_credentials.py --keep")
    return 0


if __name__ == "__main__":
    sys.exit(main())
