"""The Zenoh side of every cpod service: shared flags, the ``zenoh.Config``, and a few session helpers.

This is the one module of ``cpod_common`` that knows Zenoh. Every service takes the same transport flags,
each with an environment variable for containers (a flag beats its variable, a variable beats the default):

    --mode {peer,client,router}  CPOD_MODE      Zenoh mode (not the ego's decision mode: see --ego-mode);
                                                default client
    --connect ENDPOINT...        CPOD_CONNECT   comma-separated, e.g. tcp/router:7447; a client with neither
                                                this nor --config connects to tcp/127.0.0.1:7447, where
                                                `cpod router` listens by default
    --listen ENDPOINT...         CPOD_LISTEN    comma-separated, e.g. tcp/127.0.0.1:7448
    --config FILE                CPOD_CONFIG    a Zenoh JSON5 config file; the flags above override it
    --multicast-scouting         CPOD_MULTICAST_SCOUTING=1   off by default (explicit endpoints)
    --user NAME                  CPOD_ZENOH_USER            log in to a router with Zenoh user/password auth
    --password-file FILE         CPOD_ZENOH_PASSWORD_FILE   the password: the file's first line
                                 CPOD_ZENOH_PASSWORD        or the password itself (no flag: keep it out of ps)
    --run-id ID                  CPOD_RUN_ID    the key namespace cpod/<run_id>
    --scenario NAME|PATH         CPOD_SCENARIO
    --seed N                     CPOD_SEED
    --startup-timeout-s S        CPOD_STARTUP_TIMEOUT_S     how long to wait for the router and the peers

So on one host every service finds the others through one local router with no flag at all. While a
service waits (for the router, for the world, for its peers) it says what it waits for every
:data:`WAIT_REPORT_S` seconds, and after the startup timeout it gives up with one line and a hint (exit 3).

Whatever the file says, shared memory is off (honest byte counts) and the link lease is 1 s, so a killed or
frozen peer is noticed fast. A bad flag or variable ends the process with one line naming it (exit 2).
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import re
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

from ..command_line import OneLineParser
from .keys import validate_run_id
from .roster import BRIDGE

ZENOH_MODES = ("peer", "client", "router")
DEFAULT_MODE = "client"
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"  # a client's router when none is named; `cpod router` listens here
STARTUP_TIMEOUT_S = 30.0  # default: how long a service waits for the router and its peers [s]
WAIT_REPORT_S = 5.0  # while waiting, a service says what for this often [s]
RETRY_S = 0.5  # between two attempts to reach the router [s]
LEASE_MS = 1000  # transport/link/tx/lease: a silent peer is dropped after this long [ms]
ENDPOINT_RE = re.compile(r"^[a-z][a-z0-9-]*/[^\s,]+$")
USER_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")  # a Zenoh user name (the router's dictionary is user:password lines)
BRIDGE_ID = BRIDGE  # the bridge's identity (cpod_common.wire.roster)
CLOCKS = ("lockstep", "realtime")
EXIT_USAGE = 2  # bad flags, bad scenario
EXIT_STARTUP = 3  # the run could not start (peers missing after the startup timeout)
EXIT_WORLD_LOST = 5  # a vehicle or the bridge: the world went away mid-run and never said the run was over
WORLD_GONE_GRACE_S = 5.0  # how long the world's done Tick, or its token again, is awaited once its token has gone [s]


class UsageError(ValueError):
    """A bad flag or environment variable; the message names it."""


def _env(name: str) -> str | None:
    v = os.environ.get(name)
    return v if v not in (None, "") else None


def _endpoints(text: str, where: str) -> list[str]:
    out = [e.strip() for e in text.split(",") if e.strip()]
    for e in out:
        if not ENDPOINT_RE.match(e):
            raise UsageError(f"{where}: invalid endpoint {e!r} (expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447)")
    return out


def _nonneg_int(text: str, where: str) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise UsageError(f"{where}: expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise UsageError(f"{where}: expected a non-negative integer, got {v}")
    return v


def _nonneg_float(text: str, where: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        v = float("nan")
    if not 0.0 <= v < float("inf"):
        raise UsageError(f"{where}: expected a non-negative finite number, got {text!r}")
    return v


def _pos_float(text: str, where: str) -> float:
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise UsageError(f"{where}: expected a positive number, got {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise UsageError(f"{where}: expected a positive finite number, got {text!r}")
    return v


def arg_type(parse: Callable[[str, str], object]) -> Callable[[str], object]:
    """One of this module's ``parse(text, where)`` checks as an argparse ``type=`` (argparse names the flag)."""

    def convert(text: str):
        try:
            return parse(text, "value")
        except UsageError as e:
            raise argparse.ArgumentTypeError(str(e).removeprefix("value: ")) from None

    return convert


nonneg_int_arg = arg_type(_nonneg_int)
pos_float_arg = arg_type(_pos_float)


class ServiceParser(OneLineParser):
    """argparse that exits 2 with one line naming the bad flag, and shows the defaults in ``--help``."""


def add_transport_args(p: argparse.ArgumentParser, run: bool = True) -> None:
    """The transport flags; ``run``: also the run's own (``--run-id``, ``--scenario``, ``--seed``), which a
    router, serving every run at once, has no use for."""
    g = p.add_argument_group("transport (each flag also reads a CPOD_* environment variable)")
    g.add_argument("--mode", default=None, help=f"Zenoh mode: peer, client or router [CPOD_MODE, default {DEFAULT_MODE}]")
    g.add_argument("--connect", nargs="+", default=None, metavar="ENDPOINT",
                   help=f"endpoints to connect to [CPOD_CONNECT; default for a client without --config: "
                        f"{DEFAULT_ROUTER}]" if run else "endpoints to connect to [CPOD_CONNECT]")
    g.add_argument("--listen", nargs="+", default=None, metavar="ENDPOINT", help="endpoints to listen on [CPOD_LISTEN]")
    g.add_argument("--config", default=None, metavar="FILE", help="a Zenoh JSON5 config file [CPOD_CONFIG]")
    g.add_argument("--multicast-scouting", action="store_true", default=None,
                   help="turn multicast scouting on [CPOD_MULTICAST_SCOUTING=1]")
    g.add_argument("--user", default=None, metavar="NAME",
                   help="Zenoh user name, for a router with user/password auth [CPOD_ZENOH_USER]")
    g.add_argument("--password-file", default=None, metavar="FILE",
                   help="a file whose first line is the user's password [CPOD_ZENOH_PASSWORD_FILE; or the "
                        "password itself in CPOD_ZENOH_PASSWORD]")
    if not run:
        return
    r = p.add_argument_group("run")
    r.add_argument("--run-id", default=None, help="run id: keys live under cpod/<run_id> [CPOD_RUN_ID, default 'default']")
    r.add_argument("--scenario", default=None, help="scenario name or TOML path [CPOD_SCENARIO, default t_junction]")
    r.add_argument("--seed", default=None, help="trial seed [CPOD_SEED, default 0]")
    r.add_argument("--startup-timeout-s", default=None,
                   help=f"how long to wait for the router and the peers before giving up [CPOD_STARTUP_TIMEOUT_S, "
                        f"default {STARTUP_TIMEOUT_S:g}]")


AFTER_WORLD_S = 1.0  # default of --after-world-s [s]


def add_after_world_arg(p: argparse.ArgumentParser) -> None:
    """``--after-world-s``: how long a vehicle or the bridge stays once the world's token has gone."""
    p.add_argument("--after-world-s", default=None,
                   help=f"after the run, once the world's token has gone, stay this long before exiting, so that "
                        f"the world's process ends first (a supervisor such as `docker compose up --exit-code-from "
                        f"world` ends the run on it) [CPOD_AFTER_WORLD_S, default {AFTER_WORLD_S:g}; cpod run: 0]")


def add_clock_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--clock", default=None, help="lockstep or realtime [CPOD_CLOCK, default lockstep]")
    p.add_argument("--tick-timeout-s", default=None,
                   help="lockstep: how long a tick waits for a message before holding [CPOD_TICK_TIMEOUT_S, default 5]")


def flag_or_env(args: argparse.Namespace, attr: str, env: str, default):
    """``(value, where)``: the flag ``--attr`` if given, else the variable ``env``, else ``default``; ``where``
    names the source for an error message."""
    v = getattr(args, attr, None)
    if v is not None:
        return v, "--" + attr.replace("_", "-")
    e = _env(env)
    return (e, env) if e is not None else (default, "--" + attr.replace("_", "-"))


def out_dir(args: argparse.Namespace, default: Path | None = None) -> Path | None:
    """The run folder: ``--out``, else ``CPOD_OUT``, else ``default``."""
    v, _ = flag_or_env(args, "out", "CPOD_OUT", default)
    return None if v is None else Path(v)


def writable_out_dir(args: argparse.Namespace, prog: str, default: Path | None = None) -> Path | None:
    """:func:`out_dir`, made and writable, or exit 2 with one line naming it (not a traceback at the run's end)."""
    from ..out_folder import OutFolderError, writable_folder

    out = out_dir(args, default)
    if out is None:
        return None
    try:
        return writable_folder(out, "--out" if getattr(args, "out", None) is not None else "CPOD_OUT")
    except OutFolderError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


def seconds_arg(args: argparse.Namespace, attr: str, env: str, default: str, positive: bool = True) -> float:
    """A service's own duration flag [s] through :func:`flag_or_env`, checked (raises UsageError)."""
    text, where = flag_or_env(args, attr, env, default)
    return (_pos_float if positive else _nonneg_float)(text, where)


def resolve(args: argparse.Namespace) -> argparse.Namespace:
    """Fill unset flags from CPOD_* variables and defaults, and validate them all (raises UsageError)."""
    def pick(attr, env, default):
        return flag_or_env(args, attr, env, default)

    mode, where = pick("mode", "CPOD_MODE", DEFAULT_MODE)
    if mode not in ZENOH_MODES:
        raise UsageError(f"{where}: invalid Zenoh mode {mode!r} (choose from {', '.join(ZENOH_MODES)})")
    args.mode = mode
    for attr, env in (("connect", "CPOD_CONNECT"), ("listen", "CPOD_LISTEN")):
        v = getattr(args, attr)
        if v is not None:
            setattr(args, attr, [e for item in v for e in _endpoints(item, "--" + attr)])
        else:
            e = _env(env)
            setattr(args, attr, _endpoints(e, env) if e else [])
    cfg, where = pick("config", "CPOD_CONFIG", None)
    if cfg is not None and not Path(cfg).is_file():
        raise UsageError(f"{where}: no such Zenoh config file {cfg!r}")
    args.config = cfg
    if args.multicast_scouting is None:
        args.multicast_scouting = _env("CPOD_MULTICAST_SCOUTING") in ("1", "true", "yes", "on")
    args.user, args.password = _auth(args)
    if not hasattr(args, "seed"):  # a router: no run of its own
        return args
    if args.mode == "client" and not args.connect and not args.config:
        args.connect = [DEFAULT_ROUTER]
    args.startup_timeout_s = seconds_arg(args, "startup_timeout_s", "CPOD_STARTUP_TIMEOUT_S", repr(STARTUP_TIMEOUT_S))
    if hasattr(args, "after_world_s"):
        args.after_world_s = seconds_arg(args, "after_world_s", "CPOD_AFTER_WORLD_S", repr(AFTER_WORLD_S), positive=False)
    run_id, where = pick("run_id", "CPOD_RUN_ID", "default")
    try:
        args.run_id = validate_run_id(run_id)
    except ValueError:
        raise UsageError(f"{where}: invalid run id {run_id!r} (1..64 characters of [A-Za-z0-9_.-])") from None
    args.scenario, _ = pick("scenario", "CPOD_SCENARIO", "t_junction")
    seed, where = pick("seed", "CPOD_SEED", "0")
    args.seed = _nonneg_int(seed, where)
    if hasattr(args, "clock"):
        clock, where = pick("clock", "CPOD_CLOCK", "lockstep")
        if clock not in CLOCKS:
            raise UsageError(f"{where}: invalid clock {clock!r} (choose from {', '.join(CLOCKS)})")
        args.clock = clock
        args.tick_timeout_s = seconds_arg(args, "tick_timeout_s", "CPOD_TICK_TIMEOUT_S", "5")
    return args


def _read_password(path: str, where: str) -> str:
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"{where}: cannot read password file {path!r}: {getattr(e, 'strerror', None) or e}") from None
    password = lines[0].strip() if lines else ""
    if not password:
        raise UsageError(f"{where}: password file {path!r} is empty (expected the password on its first line)")
    return password


def _auth(args: argparse.Namespace) -> tuple[str | None, str | None]:
    """(user, password) for Zenoh's user/password auth, or (None, None); both or neither (raises UsageError)."""
    user, user_where = getattr(args, "user", None), "--user"
    if user is None:
        user, user_where = _env("CPOD_ZENOH_USER"), "CPOD_ZENOH_USER"
    if user is not None and not USER_RE.match(user):
        raise UsageError(f"{user_where}: invalid user name {user!r} (1..64 characters of [A-Za-z0-9_.-])")
    pw_file, pw_where = getattr(args, "password_file", None), "--password-file"
    if pw_file is None:
        pw_file, pw_where = _env("CPOD_ZENOH_PASSWORD_FILE"), "CPOD_ZENOH_PASSWORD_FILE"
        if pw_file is not None and _env("CPOD_ZENOH_PASSWORD") is not None:
            raise UsageError("CPOD_ZENOH_PASSWORD_FILE: CPOD_ZENOH_PASSWORD is set too (set only one)")
    if pw_file is not None:
        password = _read_password(pw_file, pw_where)
    else:
        password, pw_where = _env("CPOD_ZENOH_PASSWORD"), "CPOD_ZENOH_PASSWORD"
        if password is not None and ("\n" in password or "\r" in password):
            raise UsageError("CPOD_ZENOH_PASSWORD: the password must be one line")
    if user is not None and password is None:
        raise UsageError(f"{user_where}: a password is needed too (--password-file, CPOD_ZENOH_PASSWORD_FILE or "
                         f"CPOD_ZENOH_PASSWORD)")
    if password is not None and user is None:
        raise UsageError(f"{pw_where}: a user name is needed too (--user or CPOD_ZENOH_USER)")
    return user, password


def zenoh_config(args: argparse.Namespace):
    """The ``zenoh.Config`` of resolved transport flags (raises UsageError naming the flag on a bad value)."""
    import zenoh

    if args.config:
        try:
            conf = zenoh.Config.from_file(args.config)
        except Exception as e:  # zenoh.ZError: the file's own syntax or schema
            raise UsageError(f"--config: cannot read Zenoh config {args.config!r}: {str(e).splitlines()[0][:200]}") from None
    else:
        conf = zenoh.Config()

    def put(key, value, flag):
        try:
            conf.insert_json5(key, json.dumps(value))
        except Exception as e:
            raise UsageError(f"{flag}: rejected by Zenoh: {str(e).splitlines()[0][:200]}") from None

    put("mode", args.mode, "--mode")
    if args.connect:
        put("connect/endpoints", args.connect, "--connect")
    if args.listen:
        put("listen/endpoints", args.listen, "--listen")
    put("scouting/multicast/enabled", bool(args.multicast_scouting), "--multicast-scouting")
    put("transport/shared_memory/enabled", False, "--config")
    put("transport/link/tx/lease", LEASE_MS, "--config")
    if getattr(args, "user", None) is not None:
        put("transport/auth/usrpwd/user", args.user, "--user")
        put("transport/auth/usrpwd/password", args.password, "--password-file")
    return conf


class Startup:
    """A service's start, before its own loop runs: the startup deadline, a stop on SIGTERM or SIGINT (until
    the service installs its own handlers), and a line every :data:`WAIT_REPORT_S` saying what it waits for."""

    def __init__(self, prog: str, timeout_s: float):
        self.prog, self.timeout_s = prog, timeout_s
        self.t0 = time.monotonic()
        self.deadline = self.t0 + timeout_s
        self.stopping = threading.Event()
        self._report_at = self.t0 + WAIT_REPORT_S
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: self.stopping.set())

    def left(self) -> float:
        return max(0.0, self.deadline - time.monotonic())

    def waiting(self, what: str) -> None:
        """Say what the service waits for, at most once every WAIT_REPORT_S."""
        now = time.monotonic()
        if now >= self._report_at:
            log(self.prog, f"waiting for {what} ({now - self.t0:.0f} s of {self.timeout_s:g} s)")
            self._report_at = now + WAIT_REPORT_S

    def pause(self, seconds: float) -> bool:
        """Sleep up to ``seconds`` (never past the deadline); False once stopped."""
        return not self.stopping.wait(min(seconds, self.left()))

    def give_up(self, problem: str, hint: str) -> None:
        print(f"{self.prog}: error: {problem}; {hint}", file=sys.stderr, flush=True)
        sys.exit(EXIT_STARTUP)


def _listening(endpoints: Iterable[str]) -> bool:
    """Whether something accepts TCP connections at one of these tcp/HOST:PORT endpoints."""
    for e in endpoints:
        proto, _, addr = e.partition("/")
        host, _, port = addr.rpartition(":")
        if proto != "tcp" or not port.isdigit():
            continue
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                return True
        except OSError:
            continue
    return False


def open_session(args: argparse.Namespace, prog: str = "cpod", startup: Startup | None = None):
    """The service's Zenoh session, or one line saying why not (exit 3), never a traceback.

    A client whose router does not listen yet is retried until the startup timeout, saying so every
    WAIT_REPORT_S; when something listens and Zenoh still refuses (a wrong login), it fails at once."""
    import zenoh

    try:
        conf = zenoh_config(args)
    except UsageError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        sys.exit(EXIT_USAGE)
    connect = list(getattr(args, "connect", None) or [])
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError as e:
            problem = re.sub(r"\s+at /\S+$", "", str(e).splitlines()[0].strip())[:200]  # not Zenoh's source line
        if (startup is None or args.mode != "client" or not connect or _listening(connect)
                or startup.left() <= 0):
            break
        startup.waiting(f"the Zenoh router at {', '.join(connect)}")
        if not startup.pause(RETRY_S):
            sys.exit(0)  # stopped while waiting
    where = f" --connect {','.join(connect)}" if connect else ""
    login = f" as user {args.user!r}" if getattr(args, "user", None) else ""
    hint = ""
    if args.mode == "client" and connect and not _listening(connect):
        hint = (f" (nothing listens there{f' after {startup.timeout_s:g} s' if startup else ''}: start a router, "
                f"e.g. `cpod router`, or point --connect / CPOD_CONNECT at one)")
    print(f"{prog}: error: cannot open a Zenoh session{where}{login}: {problem}{hint}", file=sys.stderr)
    sys.exit(EXIT_STARTUP)


def await_token(session, key: str, startup: Startup, what: str, hint: str,
                genuine: Callable[[object], bool] = lambda _key: True) -> None:
    """Until a liveliness token on ``key`` (a key expression) that ``genuine`` takes is there (a liveliness
    query answers it), saying so every few seconds; after the startup timeout, give up with ``hint`` (exit 3);
    exit 0 when stopped while waiting."""
    while True:
        replies = session.liveliness().get(key, timeout=min(1.0, max(startup.left(), 0.05)))
        if any(r.ok is not None and genuine(r.ok.key_expr) for r in replies):
            return
        if startup.stopping.is_set():
            sys.exit(0)
        if startup.left() <= 0:
            startup.give_up(f"{what} did not come up within {startup.timeout_s:g} s ({key})", hint)
        startup.waiting(what)
        startup.pause(0.2)


def declare_publisher(session, key: str):
    """A publisher of the run's protocol. Every message on it is part of the lockstep (a Tick, a frame, a Control,
    a map, a report), so none may be lost on the way: Zenoh's default for a put is ``CongestionControl.DROP``,
    which drops a sample when the queue towards a subscriber stays full for a millisecond (a flood through the
    same router, a receiver busy planning). ``BLOCK`` makes the sender wait for room instead."""
    import zenoh

    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


def declare_answer(session, key: str, answer: Callable[[bytes], bytes]):
    """A queryable on ``key``: each query's payload goes to ``answer``, whose bytes are the reply. It runs on
    Zenoh's thread: keep it short, and it must not raise (an error is swallowed, the query gets no reply)."""
    def on_query(query):
        try:
            data = query.payload.to_bytes() if query.payload is not None else b""
            query.reply(key, answer(data))
        except Exception:
            pass

    return session.declare_queryable(key, on_query)


def ask(session, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
    """Query ``key`` with ``payload``; the payloads of the replies that came within ``timeout_s``."""
    out = []
    for reply in session.get(key, payload=payload, timeout=timeout_s):
        if reply.ok is not None:
            out.append(reply.ok.payload.to_bytes())
    return out


def close_session(session, declared=()) -> None:
    """Undeclare ``declared`` (subscribers, tokens), then close the session; either can fail or time out
    while a peer is frozen, and a service is ending anyway."""
    for d in declared:
        try:
            d.undeclare()
        except Exception:
            pass
    try:
        session.close()
    except Exception:
        pass


def parse_or_exit(parser: argparse.ArgumentParser, argv=None) -> argparse.Namespace:
    args = parser.parse_args(argv)
    try:
        return resolve(args)
    except UsageError as e:
        print(f"{parser.prog}: error: {e}", file=sys.stderr)
        sys.exit(EXIT_USAGE)


# --------------------------------------------------------------------------------------------- event loop
class Inbox:
    """One FIFO of events from every Zenoh callback of a service, drained by its main thread.

    Callbacks only append, so the service's logic runs on one thread, in arrival order: the samples (and the
    declarations) of one peer arrive in the order that peer sent them, whatever their keys.
    """

    STOP = ("stop", None)

    def __init__(self):
        self.q: queue.SimpleQueue = queue.SimpleQueue()

    def put(self, kind: str, value=None) -> None:
        self.q.put((kind, value))

    def handler(self, kind: str, wrap: Callable | None = None):
        """A Zenoh callback that queues ``(kind, sample)``, or ``(kind, wrap(sample))``.

        It runs directly on Zenoh's receiving thread (``indirect=False``). Zenoh-python's default runs each
        subscriber's callbacks on a thread of their own, which reorders the samples of different keys even
        when one peer sent them in order (seen here: 69 of 3000 pairs); the tick protocol relies on that order.
        """
        import zenoh

        q = self.q
        if wrap is None:
            return zenoh.handlers.Callback(lambda sample: q.put((kind, sample)), indirect=False)
        return zenoh.handlers.Callback(lambda sample: q.put((kind, wrap(sample))), indirect=False)

    def get(self, timeout: float | None):
        try:
            return self.q.get(timeout=timeout) if timeout is None or timeout > 0 else self.q.get_nowait()
        except queue.Empty:
            return None

    def stop(self) -> None:
        self.q.put(self.STOP)

    def pump_until(self, ready: Callable[[], bool], deadline: float, handle: Callable, stopping) -> bool:
        """Hand events to ``handle`` until ``ready()`` or ``deadline`` (``time.monotonic``); False on a timeout
        or once ``stopping`` (a ``threading.Event``) is set."""
        while not ready():
            if stopping.is_set():
                return False
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            ev = self.get(left)
            if ev is not None:
                handle(ev)
        return True


def stay_while(alive: Callable[[], bool], inbox: Inbox, handle: Callable, stopping: threading.Event,
               timeout_s: float, then_s: float) -> None:
    """After a run: handle only liveliness events until ``alive()`` is false (the world's token has gone), at
    most ``timeout_s``; then wait ``then_s`` more, the time for that process to end."""
    deadline = time.monotonic() + timeout_s
    while alive() and not stopping.is_set():
        ev = inbox.get(deadline - time.monotonic())
        if ev is None:
            return
        if ev[0] == "alive":
            handle(ev)
    if not alive():
        stopping.wait(then_s)


def world_gone(prog: str, who: str, started: bool, tick: int, inbox: Inbox, handle: Callable,
               back_or_done: Callable[[], bool], stopping: threading.Event) -> int | None:
    """What a vehicle or the bridge does once the world's token has gone. Before the run started: exit
    ``EXIT_STARTUP``. Mid-run (at ``tick``): it handles events for ``WORLD_GONE_GRACE_S``, in case the done Tick
    is still on the way or the token comes back (``back_or_done()``), and returns None when one came or a stop
    signal did (the caller goes on); else exit ``EXIT_WORLD_LOST``, rather than waiting for a tick forever. The
    code it returns is said first in one line, ``prog: error: who...`` (``who``: "" or "<id>: ")."""
    if not started:
        print(f"{prog}: error: {who}the world went away before the run started", file=sys.stderr, flush=True)
        return EXIT_STARTUP
    if inbox.pump_until(back_or_done, time.monotonic() + WORLD_GONE_GRACE_S, handle, stopping) or stopping.is_set():
        return None
    print(f"{prog}: error: {who}the world went away at tick {tick}, before the end of the run (no done Tick within "
          f"{WORLD_GONE_GRACE_S:g} s)", file=sys.stderr, flush=True)
    return EXIT_WORLD_LOST


def install_stop_signals(inbox: Inbox) -> threading.Event:
    """SIGTERM and SIGINT queue a stop; the service then shuts down cleanly and exits 0."""
    stopping = threading.Event()

    def on_signal(_sig, _frm):
        stopping.set()
        inbox.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    return stopping


def payload(sample) -> bytes:
    return sample.payload.to_bytes()


def is_put(sample) -> bool:
    import zenoh

    return sample.kind == zenoh.SampleKind.PUT


def log(service: str, text: str) -> None:
    print(f"[{service}] {text}", file=sys.stderr, flush=True)


def monotonic() -> float:
    """A clock shared by every process of one host (CLOCK_MONOTONIC) [s]: latency probes compare it across processes."""
    return time.clock_gettime(time.CLOCK_MONOTONIC)


def missing_text(missing: Iterable[tuple[str, str]]) -> str:
    return ", ".join(f"{s}/{v}" for s, v in sorted(missing))
