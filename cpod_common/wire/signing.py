"""Signed messages: Ed25519 (the ``cryptography`` package) over an encoded body, its sender, seq and time.

Envelope
--------
A connected vehicle puts on ``v2v/tx/<id>`` not its encoded :class:`~cpod_common.wire.messages.SensingMap` but a
msgpack map::

    {"v": <SCHEMA_VERSION>, "kind": "SignedMap", "sender": <id>, "seq": <int>, "t": <float s>, "body": <bin: the encoded
     SensingMap>, "sig": <bin: 64 bytes>}

``sig`` is the Ed25519 signature of ``DOMAIN + msgpack([run_id, sender, seq, t, body])``: the run id binds a
map to its run (a map of another run with the same keys does not verify), and ``sender``, ``seq`` and ``t``
must equal the body's own fields. The bridge forwards the envelope unchanged on ``v2v/rx/<dst>/<src>``, so
the receiver checks the source's own signature; both meter the envelope's bytes (what goes on the air), and
the in-process Simulation meters :func:`signed_size`, the same number without signing.

A vehicle's :class:`~cpod_common.wire.messages.LinkRequest` on ``v2v/request/<id>`` travels in the same envelope
with ``kind`` ``SignedLinkRequest`` (and its own domain, so that no signature of one kind verifies as the
other): the bridge opens a link only on such a request (docs/security.md).

Keys
----
Every identity of a run (cpod_common.wire.roster: the world, the bridge and every vehicle) has a key pair: it
signs its maps and link requests with it, and the proof in its liveliness token (cpod_common.wire.liveliness). A
key directory holds ``<id>.pub`` (a PEM SubjectPublicKeyInfo) of every identity and, for the identities that
run on this machine, ``<id>.key`` (a PEM PKCS#8 private key, mode 0600). ``cpod keygen --scenario NAME --out
DIR`` makes one pair per identity (:func:`generate`). Services find it through ``--key-dir DIR`` or
``CPOD_KEY_DIR``; ``cpod run`` makes fresh keys in ``<out>/keys/`` when neither is set. Without any, a service
falls back to keys derived from the run id (:func:`insecure_keys`) and says so in its log: anyone who knows
the run id can forge those, they only keep a bare service runnable.
"""

from __future__ import annotations

import hashlib
import math
import os
import stat
import sys
from dataclasses import dataclass
from pathlib import Path

import msgpack

from .messages import MAX_PAYLOAD, SCHEMA_VERSION, LinkRequest, MessageError, SensingMap, decode_as, encode, is_valid_id
from . import roster

ENVELOPE_VERSION = SCHEMA_VERSION  # the envelope is part of the same wire schema
KIND = "SignedMap"
REQUEST_KIND = "SignedLinkRequest"
DOMAIN = b"cpod/SignedMap/v1\x00"
# per envelope kind: the message it carries and the prefix of what is signed
ENVELOPES = {KIND: (SensingMap, DOMAIN), REQUEST_KIND: (LinkRequest, b"cpod/SignedLinkRequest/v1\x00")}
KIND_OF = {body: kind for kind, (body, _) in ENVELOPES.items()}
SIG_LEN = 64
_KEYS = frozenset(("v", "kind", "sender", "seq", "t", "body", "sig"))
INT63_MAX = 2**63 - 1
TIME_MAX = 1e9
KEY_DIR_ENV = "CPOD_KEY_DIR"


# ------------------------------------------------------------------------------------------ envelope
@dataclass(frozen=True, slots=True)
class Envelope:
    sender: str
    seq: int
    t: float
    body: bytes
    sig: bytes


def _signed_part(run_id: str, sender: str, seq: int, t: float, body: bytes, kind: str = KIND) -> bytes:
    return ENVELOPES[kind][1] + msgpack.packb([run_id, sender, seq, float(t), body], use_bin_type=True)


def _pack(sender: str, seq: int, t: float, body: bytes, sig: bytes, kind: str = KIND) -> bytes:
    return msgpack.packb({"v": ENVELOPE_VERSION, "kind": kind, "sender": sender, "seq": seq, "t": float(t),
                          "body": body, "sig": sig}, use_bin_type=True)


def signed_size(body_len: int, sender: str, seq: int, t: float) -> int:
    """The byte size of the envelope of a body of ``body_len`` bytes (a signature is always 64 bytes)."""
    return len(_pack(sender, seq, t, bytes(body_len), bytes(SIG_LEN)))


def open_envelope(data, kind: str = KIND) -> Envelope:
    """Strictly decode an envelope of ``kind`` (no signature check); any bad input raises MessageError, whose
    text starts as :func:`cpod_common.wire.messages.decode`'s does (``message:``, ``message.v:``, ``message.kind:``)."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MessageError(f"message: expected bytes, got {type(data).__name__}")
    size = data.nbytes if isinstance(data, memoryview) else len(data)
    if size > MAX_PAYLOAD + 1024:
        raise MessageError(f"message: payload too large ({size} > {MAX_PAYLOAD + 1024} bytes)")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=False, max_str_len=MAX_PAYLOAD,
                              max_bin_len=MAX_PAYLOAD, max_ext_len=MAX_PAYLOAD, max_array_len=MAX_PAYLOAD,
                              max_map_len=MAX_PAYLOAD // 2)
    except Exception as e:
        raise MessageError(f"message: malformed msgpack ({type(e).__name__})") from None
    if type(obj) is not dict:
        raise MessageError(f"message: expected a map at top level, got {type(obj).__name__}")
    v = obj.get("v")
    if type(v) is not int or v != ENVELOPE_VERSION:
        raise MessageError(f"message.v: unsupported schema version {v!r:.40} (expected {ENVELOPE_VERSION})")
    if obj.get("kind") != kind:
        raise MessageError(f"message.kind: expected {kind!r}, got {obj.get('kind')!r:.40}")
    if obj.keys() != _KEYS:
        missing = sorted(_KEYS - obj.keys())
        raise MessageError(f"{kind}: {'missing ' + ', '.join(missing) if missing else 'unknown keys'}")
    sender, seq, t, body, sig = obj["sender"], obj["seq"], obj["t"], obj["body"], obj["sig"]
    if not is_valid_id(sender):
        raise MessageError(f"{kind}.sender: invalid id {sender!r:.40}")
    if type(seq) is not int or not 0 <= seq <= INT63_MAX:
        raise MessageError(f"{kind}.seq: expected an int in [0, 2^63), got {seq!r:.40}")
    if type(t) is int:
        t = float(t)
    if type(t) is not float or not (math.isfinite(t) and 0.0 <= t <= TIME_MAX):
        raise MessageError(f"{kind}.t: expected a finite float in [0, {TIME_MAX:g}], got {t!r:.40}")
    if type(body) is not bytes:
        raise MessageError(f"{kind}.body: expected bin, got {type(body).__name__}")
    if type(sig) is not bytes or len(sig) != SIG_LEN:
        raise MessageError(f"{kind}.sig: expected {SIG_LEN} bytes of bin")
    return Envelope(sender, seq, t, body, sig)


# ------------------------------------------------------------------------------------------ keys
def _ed25519():
    from cryptography.hazmat.primitives.asymmetric import ed25519

    return ed25519


def new_private_key():
    return _ed25519().Ed25519PrivateKey.generate()


def private_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization as s

    return key.private_bytes(s.Encoding.PEM, s.PrivateFormat.PKCS8, s.NoEncryption())


def public_pem(key) -> bytes:
    from cryptography.hazmat.primitives import serialization as s

    return key.public_key().public_bytes(s.Encoding.PEM, s.PublicFormat.SubjectPublicKeyInfo)


class KeyDirError(ValueError):
    """A key directory that cannot be used; the text names the file."""


def _load(path: Path, private: bool):
    from cryptography.hazmat.primitives import serialization as s

    try:
        data = path.read_bytes()
    except OSError as e:
        raise KeyDirError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        key = s.load_pem_private_key(data, password=None) if private else s.load_pem_public_key(data)
    except (ValueError, TypeError) as e:
        raise KeyDirError(f"{path}: not a PEM {'private' if private else 'public'} key: {e}") from None
    want = _ed25519().Ed25519PrivateKey if private else _ed25519().Ed25519PublicKey
    if not isinstance(key, want):
        raise KeyDirError(f"{path}: not an Ed25519 key")
    return key


def generate(vehicles, out: Path, force: bool = False) -> list[Path]:
    """Fresh pairs ``<vid>.key`` (0600) and ``<vid>.pub`` in ``out`` for each vehicle; refuses to overwrite
    unless ``force``. Returns the files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for vid in vehicles:
        kp, pp = out / f"{vid}.key", out / f"{vid}.pub"
        if not force:
            for p in (kp, pp):
                if p.exists():
                    raise KeyDirError(f"{p}: exists (use --force to replace it)")
        key = new_private_key()
        tmp = out / f".{vid}.key.tmp"
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, stat.S_IRUSR | stat.S_IWUSR)
        with os.fdopen(fd, "wb") as f:
            f.write(private_pem(key))
        tmp.replace(kp)
        pp.write_bytes(public_pem(key))
        written += [kp, pp]
    return written


class KeyRing:
    """The public keys of every identity of the run, and the private key of this one (``me``)."""

    def __init__(self, public: dict, private=None, insecure: bool = False, where: str = ""):
        self.public, self.private, self.insecure, self.where = dict(public), private, insecure, where

    @classmethod
    def from_dir(cls, key_dir: Path, owners, me: str | None = None) -> "KeyRing":
        key_dir = Path(key_dir)
        if not key_dir.is_dir():
            raise KeyDirError(f"{key_dir}: no such key directory")
        public = {vid: _load(key_dir / f"{vid}.pub", private=False) for vid in sorted(owners)}
        private = _load(key_dir / f"{me}.key", private=True) if me is not None else None
        if private is not None and public_pem(private) != public[me].public_bytes(
                *_pub_format()):
            raise KeyDirError(f"{key_dir / (me + '.key')}: does not match {key_dir / (me + '.pub')}")
        return cls(public, private, where=str(key_dir))

    @classmethod
    def insecure_keys(cls, run_id: str, owners, me: str | None = None) -> "KeyRing":
        """INSECURE: keys derived from the run id (anyone who knows it can sign); for bare services only."""
        privs = {vid: insecure_private_key(run_id, vid) for vid in sorted(owners)}
        return cls({vid: k.public_key() for vid, k in privs.items()}, privs.get(me) if me else None,
                   insecure=True, where="derived from the run id (INSECURE)")


def _pub_format():
    from cryptography.hazmat.primitives import serialization as s

    return s.Encoding.PEM, s.PublicFormat.SubjectPublicKeyInfo


def insecure_private_key(run_id: str, vid: str):
    seed = hashlib.sha256(b"cpod INSECURE derived map key\x00" + run_id.encode() + b"\x00" + vid.encode()).digest()
    return _ed25519().Ed25519PrivateKey.from_private_bytes(seed)


def key_dir_of(args) -> Path | None:
    """``--key-dir`` (``args.key_dir``) or ``CPOD_KEY_DIR``; None when neither is set."""
    v = getattr(args, "key_dir", None)
    if v:
        return Path(v)
    e = os.environ.get(KEY_DIR_ENV)
    return Path(e) if e else None


def keyring_for(args, scenario, me: str) -> KeyRing:
    """The service's keys: from ``--key-dir``/``CPOD_KEY_DIR``, else the INSECURE derived ones. ``me``: the
    identity of the service (cpod_common.wire.roster), whose private key it loads. Raises KeyDirError, or
    roster.RosterError for a scenario whose vehicles cannot all have a key."""
    owners = roster.ids(scenario)
    d = key_dir_of(args)
    if d is None:
        return KeyRing.insecure_keys(args.run_id, owners, me)
    return KeyRing.from_dir(d, owners, me)


def add_key_dir_arg(parser) -> None:
    """``--key-dir`` for a service: the public key of every identity, and the service's own private key."""
    parser.add_argument("--key-dir", type=Path, default=None,
                        help=f"the run's keys: <id>.pub of the world, the bridge and every vehicle, and this "
                             f"service's <id>.key [{KEY_DIR_ENV}; without either, INSECURE keys derived from the "
                             "run id] (docs/security.md)")


def service_keyring(prog: str, args, scenario, me: str) -> KeyRing:
    """A service's keys (:func:`keyring_for`), or exit 2 with one line naming the flag and the file at fault;
    the INSECURE fallback is said in the service's log."""
    from .transport import log

    try:
        ring = keyring_for(args, scenario, me)
    except roster.RosterError as e:
        print(f"{prog}: error: --scenario: {e}", file=sys.stderr)
        sys.exit(2)
    except KeyDirError as e:
        where = "--key-dir" if getattr(args, "key_dir", None) else KEY_DIR_ENV
        print(f"{prog}: error: {where}: {e} (make the keys with `cpod keygen --scenario {scenario.name} --out DIR`; "
              f"in compose: `docker compose run --rm keygen`)", file=sys.stderr)
        sys.exit(2)
    if ring.insecure:
        log(prog, f"{me}: INSECURE: no --key-dir or {KEY_DIR_ENV}: V2V map keys derived from "
                  f"the run id (anyone who knows it can forge maps); see docs/security.md")
    return ring


# ------------------------------------------------------------------------------------------ sign, verify
class Signer:
    """Seals this identity's maps and link requests (each in the envelope of its kind)."""

    def __init__(self, private_key, run_id: str, sender: str):
        self.key, self.run_id, self.sender = private_key, run_id, sender

    def seal(self, msg: SensingMap | LinkRequest) -> bytes:
        """The envelope of ``msg`` (which must be this identity's), signed."""
        if msg.sender != self.sender:
            raise ValueError(f"a message of {msg.sender!r} cannot be signed by {self.sender!r}")
        kind = KIND_OF[type(msg)]
        body = encode(msg)
        sig = self.key.sign(_signed_part(self.run_id, msg.sender, msg.seq, msg.t, body, kind))
        return _pack(msg.sender, msg.seq, msg.t, body, sig, kind)


class EnvelopeGate:
    """The checks of a signed message that need no receiver state: envelope, sender, key, signature, body.

    ``check(src, data)`` -> ``(message, None, "")`` or ``(None, reason, detail)``; seq, tick and age are the
    receiver's to check (it knows what it took before and which tick is in hand). ``senders``: the only
    identities whose messages of this kind it takes (for maps: the connected vehicles)."""

    def __init__(self, keyring: KeyRing, run_id: str, kind: str = KIND, senders=None):
        self.keyring, self.run_id, self.kind = keyring, run_id, kind
        self.body_type = ENVELOPES[kind][0]
        self.senders = None if senders is None else frozenset(senders)
        self.what = "map" if kind == KIND else "link request"

    def check_envelope(self, src: str, data):
        """The envelope, sender, key and signature checks, without decoding the signed body:
        ``(Envelope, None, "")`` or ``(None, reason, detail)``. For a relay (the bridge), which needs only the
        signed sender and seq and forwards the envelope unchanged; the receiver runs :meth:`check`."""
        from .rejections import reason_of

        try:
            env = open_envelope(data, self.kind)
        except MessageError as e:
            return None, reason_of(e), str(e)
        if env.sender != src:
            return None, "wrong_sender", f"a {self.what} of {env.sender!r} on the key of {src!r}"
        pub = self.keyring.public.get(src) if self.senders is None or src in self.senders else None
        if pub is None:
            return None, "unknown_key", f"no public key for a {self.what} of {src!r}"
        try:
            pub.verify(env.sig, _signed_part(self.run_id, env.sender, env.seq, env.t, env.body, self.kind))
        except Exception:  # cryptography.exceptions.InvalidSignature
            return None, "bad_signature", f"the signature of {src!r}'s {self.what} seq {env.seq} does not verify"
        return env, None, ""

    def check(self, src: str, data):
        """:meth:`check_envelope`, then the signed body decoded and matched with the envelope:
        ``(message, None, "")`` or ``(None, reason, detail)``."""
        from .rejections import reason_of

        env, reason, detail = self.check_envelope(src, data)
        if env is None:
            return None, reason, detail
        try:
            msg = decode_as(env.body, self.body_type)
        except MessageError as e:
            return None, reason_of(e), f"signed body: {e}"
        if (msg.sender, msg.seq, msg.t) != (env.sender, env.seq, env.t):
            return None, "invalid", "the signed body's sender, seq or t differ from the envelope's"
        return msg, None, ""


class MapGate(EnvelopeGate):
    """:class:`EnvelopeGate` for the signed maps of ``senders`` (the connected vehicles)."""

    def __init__(self, keyring: KeyRing, run_id: str, senders=None):
        super().__init__(keyring, run_id, KIND, senders)


class MapReceiver(MapGate):
    """A receiver's checks of signed maps from its sources: :class:`MapGate`'s, and then the seq must be newer
    than any taken from that source (else ``replay``) and no later than the next world tick (``wrong_tick``);
    :meth:`stale` is the age bound when a map is due to be used."""

    def __init__(self, keyring: KeyRing, run_id: str, max_age_s: float, senders=None):
        super().__init__(keyring, run_id, senders)
        self.max_age_s = max_age_s
        self.newest: dict[str, int] = {}  # per source, the newest seq taken

    def accept(self, src: str, data, world_tick: int) -> tuple[SensingMap | None, str | None, str]:
        smap, reason, detail = self.check(src, data)
        if smap is None:
            return smap, reason, detail
        if smap.seq <= self.newest.get(src, -1):
            return None, "replay", f"{src} map seq {smap.seq} after {self.newest[src]}"
        if smap.seq > world_tick + 1:
            return None, "wrong_tick", f"{src} map seq {smap.seq} at world tick {world_tick}"
        self.newest[src] = smap.seq
        return smap, None, ""

    def stale(self, smap: SensingMap, t: float) -> bool:
        """Older than the bound at time ``t`` [s] (from the future counts as stale too)."""
        return t - smap.t > self.max_age_s + 1e-9 or smap.t > t + 1e-9


def body_of(data) -> bytes:
    """The encoded map inside an envelope (no signature check: latency probes only)."""
    return open_envelope(data).body
