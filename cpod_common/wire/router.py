"""A Zenoh router in Python (``python -m cpod_common.wire.router``), for tests and machines without ``zenohd``.

``cpod router`` runs it. With no ``--listen`` and no ``--config`` it listens on ``tcp/127.0.0.1:7447``, where
every service connects by default, so ``cpod router`` and the services started with no flag find each other
on one host. It also stands in for the ``eclipse/zenoh`` container of docker-compose.yml: the same transport
flags as every service, ``--mode`` forced to ``router``. It runs until SIGTERM or SIGINT.

``--config deploy/zenoh/router.json5`` runs it with the deployment's user/password auth and access control
(docs/deployment.md); the flags still override the file's endpoints. A relative
``transport/auth/usrpwd/dictionary_file`` in that file is taken relative to the file's folder (zenohd takes it
relative to its working directory, which compose sets to that folder), and it must exist: a router that
cannot read its dictionary would refuse every login. With ``RUST_LOG`` set (e.g.
``zenoh::net::routing::interceptor=trace``), Zenoh's own log goes to stdout: it shows every ACL decision.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from .transport import (DEFAULT_ROUTER, Inbox, ServiceParser, UsageError, add_transport_args, close_session,
                        install_stop_signals, log, parse_or_exit, zenoh_config)

DICTIONARY_KEY = "transport/auth/usrpwd/dictionary_file"


def router_config(args):
    """The router's ``zenoh.Config``: the services' one, with a relative dictionary file made absolute."""
    conf = zenoh_config(args)
    if not args.config:
        return conf
    try:
        dictionary = json.loads(conf.get_json(DICTIONARY_KEY))
    except Exception:  # no such key in this Zenoh build
        dictionary = None
    if dictionary:
        path = Path(dictionary)
        if not path.is_absolute():
            path = Path(args.config).resolve().parent / path
        if not path.is_file():
            raise UsageError(f"--config: {DICTIONARY_KEY} {dictionary!r}: no such file {str(path)!r}")
        conf.insert_json5(DICTIONARY_KEY, json.dumps(str(path)))
    return conf


def build_parser(prog: str = "cpod-router") -> ServiceParser:
    p = ServiceParser(prog=prog, description=f"A Zenoh router (Python), in place of zenohd; with neither --listen "
                                             f"nor --config it listens on {DEFAULT_ROUTER}, where the services "
                                             f"connect by default.")
    add_transport_args(p, run=False)
    return p


def main(argv=None, prog: str = "cpod-router") -> int:
    import zenoh

    p = build_parser(prog)
    args = parse_or_exit(p, argv)
    args.mode = "router"
    if not args.listen and not args.config:
        args.listen = [DEFAULT_ROUTER]
    if os.environ.get("RUST_LOG"):  # e.g. zenoh::net::routing::interceptor=trace: every ACL decision
        zenoh.init_log_from_env_or("error")
    try:
        conf = router_config(args)
    except UsageError as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    inbox = Inbox()
    stopping = install_stop_signals(inbox)
    try:
        session = zenoh.open(conf)
    except Exception as e:  # zenoh.ZError: e.g. an access_control section Zenoh rejects, a port in use
        print(f"{p.prog}: error: cannot start the router: {str(e).splitlines()[0][:300]}", file=sys.stderr)
        return 1
    acl = args.config and json.loads(conf.get_json("access_control/enabled"))
    log("router", f"listening on {', '.join(args.listen) or 'the endpoints of ' + (args.config or 'the defaults')}"
                  + (" (access control on)" if acl else ""))
    try:
        while not stopping.is_set():
            inbox.get(1.0)
        return 0
    finally:
        close_session(session)


if __name__ == "__main__":
    sys.exit(main())
