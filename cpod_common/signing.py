"""Signed sensing maps: Ed25519 (the ``cryptography`` package) over the encoded map, its sender, seq and time.

Envelope
--------
A connected vehicle puts on ``v2v/tx/<id>`` not its encoded :class:`~cpod_common.messages.SensingMap` but a
msgpack map::

    {"v": 1, "kind": "SignedMap", "sender": <id>, "seq": <int>, "t": <float s>, "body": <bin: the encoded
     SensingMap>, "sig": <bin: 64 bytes>}

``sig`` is the Ed25519 signature of ``DOMAIN + msgpack([run_id, sender, seq, t, body])``: the run id binds a
map to its run (a map of another run with the same keys does not verify), and ``sender``, ``seq`` and ``t``
must equal the body's own fields. The bridge forwards the envelope unchanged on ``v2v/rx/<dst>/<src>``, so
the receiver checks the source's own signature; both meter the envelope's bytes (what goes on the air), and
the in-process Simulation meters :func:`signed_size`, the same number without signing.

Keys
----
A key directory holds ``<vehicle>.pub`` (a PEM SubjectPublicKeyInfo) for every connected vehicle and, for the
vehicles that run on this machine, ``<vehicle>.key`` (a PEM PKCS#8 private key, mode 0600). ``cpod keygen
--scenario NAME --out DIR`` makes one pair per connected vehicle (:func:`generate`). Services find it through
``--key-dir DIR`` or ``CPOD_KEY_DIR``; ``cpod run`` makes fresh keys in ``<out>/keys/`` when neither is set.
Without any, a service falls back to keys derived from the run id (:func:`insecure_keys`) and says so in
its log: anyone who knows the run id can forge those, they only keep a bare service runnable.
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

from .messages import MAX_PAYLOAD, MessageError, SensingMap, decode_as, encode, is_valid_id

ENVELOPE_VERSION = 1
KIND = "SignedMap"
DOMAIN = b"cpod/SignedMap/v1\x00"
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


def _signed_part(run_id: str, sender: str, seq: int, t: float, body: bytes) -> bytes:
    return DOMAIN + msgpack.packb([run_id, sender, seq, float(t), body], use_bin_type=True)


def _pack(sender: str, seq: int, t: float, body: bytes, sig: bytes) -> bytes:
    return msgpack.packb({"v": ENVELOPE_VERSION, "kind": KIND, "sender": sender, "seq": seq, "t": float(t),
                          "body": body, "sig": sig}, use_bin_type=True)


def signed_size(body_len: int, sender: str, seq: int, t: float) -> int:
    """The byte size of the envelope of a body of ``body_len`` bytes (a signature is always 64 bytes)."""
    return len(_pack(sender, seq, t, bytes(body_len), bytes(SIG_LEN)))


def open_envelope(data) -> Envelope:
    """Strictly decode an envelope (no signature check); any bad input raises MessageError, whose text starts
    as :func:`cpod_common.messages.decode`'s does (``message:``, ``message.v:``, ``message.kind:``, ...)."""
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
    if obj.get("kind") != KIND:
        raise MessageError(f"message.kind: expected {KIND!r}, got {obj.get('kind')!r:.40}")
    if obj.keys() != _KEYS:
        missing = sorted(_KEYS - obj.keys())
        raise MessageError(f"{KIND}: {'missing ' + ', '.join(missing) if missing else 'unknown keys'}")
    sender, seq, t, body, sig = obj["sender"], obj["seq"], obj["t"], obj["body"], obj["sig"]
    if not is_valid_id(sender):
        raise MessageError(f"{KIND}.sender: invalid id {sender!r:.40}")
    if type(seq) is not int or not 0 <= seq <= INT63_MAX:
        raise MessageError(f"{KIND}.seq: expected an int in [0, 2^63), got {seq!r:.40}")
    if type(t) is int:
        t = float(t)
    if type(t) is not float or not (math.isfinite(t) and 0.0 <= t <= TIME_MAX):
        raise MessageError(f"{KIND}.t: expected a finite float in [0, {TIME_MAX:g}], got {t!r:.40}")
    if type(body) is not bytes:
        raise MessageError(f"{KIND}.body: expected bin, got {type(body).__name__}")
    if type(sig) is not bytes or len(sig) != SIG_LEN:
        raise MessageError(f"{KIND}.sig: expected {SIG_LEN} bytes of bin")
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
    """The public keys of the connected vehicles, and the private key of this vehicle when it signs."""

    def __init__(self, public: dict, private=None, insecure: bool = False, where: str = ""):
        self.public, self.private, self.insecure, self.where = dict(public), private, insecure, where

    @classmethod
    def from_dir(cls, key_dir: Path, connected, me: str | None = None) -> "KeyRing":
        key_dir = Path(key_dir)
        if not key_dir.is_dir():
            raise KeyDirError(f"{key_dir}: no such key directory")
        public = {vid: _load(key_dir / f"{vid}.pub", private=False) for vid in sorted(connected)}
        private = _load(key_dir / f"{me}.key", private=True) if me is not None else None
        if private is not None and public_pem(private) != public[me].public_bytes(
                *_pub_format()):
            raise KeyDirError(f"{key_dir / (me + '.key')}: does not match {key_dir / (me + '.pub')}")
        return cls(public, private, where=str(key_dir))

    @classmethod
    def insecure_keys(cls, run_id: str, connected, me: str | None = None) -> "KeyRing":
        """INSECURE: keys derived from the run id (anyone who knows it can sign); for bare services only."""
        privs = {vid: insecure_private_key(run_id, vid) for vid in sorted(connected)}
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


def keyring_for(args, scenario, me: str | None) -> KeyRing:
    """The service's keys: from ``--key-dir``/``CPOD_KEY_DIR``, else the INSECURE derived ones.
    ``me``: the vehicle that signs (a connected vehicle), or None (the bridge). Raises KeyDirError."""
    connected = [v.id for v in scenario.vehicles if v.connected]
    signer = me if me in connected else None
    d = key_dir_of(args)
    if d is None:
        return KeyRing.insecure_keys(args.run_id, connected, signer)
    return KeyRing.from_dir(d, connected, signer)


def add_key_dir_arg(parser, signs: bool) -> None:
    """``--key-dir`` for a service; ``signs``: it is a vehicle, so its own private key is in there too."""
    mine = ", <me>.key" if signs else ""
    parser.add_argument("--key-dir", type=Path, default=None,
                        help=f"the map keys: <vehicle>.pub of every connected vehicle{mine} [{KEY_DIR_ENV}; without "
                             "either, INSECURE keys derived from the run id] (docs/security.md)")


def service_keyring(prog: str, args, scenario, me: str | None) -> KeyRing:
    """A service's keys (:func:`keyring_for`), or exit 2 with one line naming the flag and the file at fault;
    the INSECURE fallback is said in the service's log."""
    from .transport import log

    try:
        ring = keyring_for(args, scenario, me)
    except KeyDirError as e:
        where = "--key-dir" if getattr(args, "key_dir", None) else KEY_DIR_ENV
        print(f"{prog}: error: {where}: {e} (make the keys with `cpod keygen --scenario {scenario.name} --out DIR`; "
              f"in compose: `docker compose run --rm keygen`)", file=sys.stderr)
        sys.exit(2)
    if ring.insecure:
        log(prog, f"{me + ': ' if me else ''}INSECURE: no --key-dir or {KEY_DIR_ENV}: V2V map keys derived from "
                  f"the run id (anyone who knows it can forge maps); see docs/security.md")
    return ring


# ------------------------------------------------------------------------------------------ sign, verify
class MapSigner:
    def __init__(self, private_key, run_id: str, sender: str):
        self.key, self.run_id, self.sender = private_key, run_id, sender

    def seal(self, smap: SensingMap) -> bytes:
        """The envelope of ``smap`` (which must be this vehicle's), signed."""
        if smap.sender != self.sender:
            raise ValueError(f"a map of {smap.sender!r} cannot be signed by {self.sender!r}")
        body = encode(smap)
        sig = self.key.sign(_signed_part(self.run_id, smap.sender, smap.seq, smap.t, body))
        return _pack(smap.sender, smap.seq, smap.t, body, sig)


class MapGate:
    """The checks of a signed map that need no receiver state: envelope, sender, key, signature, body.

    ``check(src, data)`` -> ``(SensingMap, None, "")`` or ``(None, reason, detail)``; seq, tick and age are the
    receiver's to check (it knows what it took before and which tick is in hand)."""

    def __init__(self, keyring: KeyRing, run_id: str):
        self.keyring, self.run_id = keyring, run_id

    def check(self, src: str, data) -> tuple[SensingMap | None, str | None, str]:
        from .rejections import reason_of

        try:
            env = open_envelope(data)
        except MessageError as e:
            return None, reason_of(e), str(e)
        if env.sender != src:
            return None, "wrong_sender", f"a map of {env.sender!r} on the key of {src!r}"
        pub = self.keyring.public.get(src)
        if pub is None:
            return None, "unknown_key", f"no public key for {src!r}"
        try:
            pub.verify(env.sig, _signed_part(self.run_id, env.sender, env.seq, env.t, env.body))
        except Exception:  # cryptography.exceptions.InvalidSignature
            return None, "bad_signature", f"the signature of {src!r}'s map seq {env.seq} does not verify"
        try:
            smap = decode_as(env.body, SensingMap)
        except MessageError as e:
            return None, reason_of(e), f"signed body: {e}"
        if (smap.sender, smap.seq, smap.t) != (env.sender, env.seq, env.t):
            return None, "invalid", "the signed body's sender, seq or t differ from the envelope's"
        return smap, None, ""


class MapReceiver(MapGate):
    """A receiver's checks of signed maps from its sources: :class:`MapGate`'s, and then the seq must be newer
    than any taken from that source (else ``replay``) and no later than the next world tick (``wrong_tick``);
    :meth:`stale` is the age bound when a map is due to be used."""

    def __init__(self, keyring: KeyRing, run_id: str, max_age_s: float):
        super().__init__(keyring, run_id)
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
