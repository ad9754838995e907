"""A Zenoh router in Python (``python -m cpod_common.router``), for tests and machines without ``zenohd``.

It stands in for the ``eclipse/zenoh`` container of docker-compose.yml: the same transport flags as every
service (``--listen tcp/127.0.0.1:7447``), ``--mode`` forced to ``router``. It runs until SIGTERM or SIGINT.
"""

from __future__ import annotations

import sys

from .transport import (Inbox, ServiceParser, add_transport_args, close_session, install_stop_signals, log,
                        open_session, parse_or_exit)


def main(argv=None) -> int:
    p = ServiceParser(prog="cpod-router", description="A Zenoh router (Python), in place of zenohd.")
    add_transport_args(p)
    args = parse_or_exit(p, argv)
    args.mode = "router"
    inbox = Inbox()
    stopping = install_stop_signals(inbox)
    session = open_session(args)
    log("router", f"listening on {', '.join(args.listen) or 'the default endpoints'}")
    try:
        while not stopping.is_set():
            inbox.get(1.0)
        return 0
    finally:
        close_session(session)


if __name__ == "__main__":
    sys.exit(main())
