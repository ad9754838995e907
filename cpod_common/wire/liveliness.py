"""Liveliness tokens that prove who declared them.

Every service holds one Zenoh liveliness token while it runs, and every other service watches them to know who
is up and who is gone (docs/faults.md). A token carries no payload, and Zenoh does not say which session
declared it, so the proof is in the key::

    {ns}/alive/<service>/<id>/<proof>

``proof`` is the base64url (no padding) of the Ed25519 signature, by the identity's own key (cpod_common.
signing), of ``DOMAIN + msgpack([run_id, service, id])``. A watcher counts a token only when the proof
verifies under the public key of that identity of the run (:class:`Roster`); every other token under the
run's ``alive/**`` is *forged*: refused, counted (``rejected`` ``alive/forged``) and never acted on.

Why a signed name is enough against a peer that may declare tokens (a holder of the run's Zenoh logins):
Zenoh keeps a key alive while any session holds a token on it, and a liveliness subscriber sees a DELETE only
when the last holder has gone (checked with zenoh 1.10.2, through a router and peer to peer). So

- the genuine key cannot exist before its owner declares it (nobody else can sign it): no service is taken
  for up before it is;
- a copy of a genuine key, declared after the owner's, is a second holder: withdrawing it is no DELETE while
  the owner lives, so it cannot make anyone take the owner for lost;
- a DELETE of a genuine key means that no session holds it any more, the owner included.

What it cannot do: a copy held on *after* its owner has gone hides the loss (no DELETE comes). The world then
waits for that vehicle's Controls only up to the tick timeout, as for any late vehicle (docs/security.md).
"""

from __future__ import annotations

import base64

import msgpack

from .keys import Keys
from .roster import Member

DOMAIN = b"cpod/LivelinessToken/v1\x00"


class ForgedToken(ValueError):
    """A token under the run's ``alive/**`` that is not a service of the run with a valid proof."""


def _signed_part(run_id: str, member: Member) -> bytes:
    return DOMAIN + msgpack.packb([run_id, member.service, member.id], use_bin_type=True)


def token_proof(private_key, run_id: str, member: Member) -> str:
    """The last chunk of ``member``'s token: its signature of the run id and its name, base64url."""
    sig = private_key.sign(_signed_part(run_id, member))
    return base64.urlsafe_b64encode(sig).rstrip(b"=").decode()


def token_key(keys: Keys, private_key, member: Member) -> str:
    """The key of ``member``'s own token in the run of ``keys``."""
    return keys.alive(member.service, member.id, token_proof(private_key, keys.run_id, member))


class Roster:
    """The identities of one run and their public keys: tells a genuine token from a forged one.

    ``check(key)`` -> the :class:`~cpod_common.wire.roster.Member` whose token it is, or raises ForgedToken; a
    genuine key is remembered, so its DELETE (and a repeated PUT) costs no signature check."""

    def __init__(self, keys: Keys, members, public: dict):
        self.keys = keys
        self.by_name = {(m.service, m.id): m for m in members}
        self.public = dict(public)
        self._genuine: dict[str, Member] = {}

    def check(self, key) -> Member:
        text = str(key)
        member = self._genuine.get(text)
        if member is not None:
            return member
        try:
            service, vid, proof = self.keys.parse_alive(text)
        except ValueError as e:
            raise ForgedToken(str(e)) from None
        member = self.by_name.get((service, vid))
        pub = self.public.get(vid) if member is not None else None
        if pub is None:
            raise ForgedToken(f"a token of {service}/{vid}, which is no service of this run")
        try:
            sig = base64.urlsafe_b64decode(proof + "=" * (-len(proof) % 4))
            pub.verify(sig, _signed_part(self.keys.run_id, member))
        except Exception:  # binascii.Error, cryptography.exceptions.InvalidSignature
            raise ForgedToken(f"a token of {service}/{vid} whose proof does not verify under its key") from None
        self._genuine[text] = member
        return member

    def genuine(self, key) -> bool:
        try:
            self.check(key)
        except ForgedToken:
            return False
        return True

    def member_of(self, key, put: bool, rejected) -> Member | None:
        """A service's view of a token sample: the member whose token it is, or None for a forged one, which
        its PUT counts in ``rejected`` (cpod_common.wire.rejections) as ``alive/forged`` (its DELETE is ignored)."""
        try:
            return self.check(key)
        except ForgedToken as e:
            if put:
                rejected.add("alive", "forged", str(e))
            return None


def roster_of(keys: Keys, scenario, keyring) -> Roster:
    """The roster of a run of ``scenario``, from a service's key ring (cpod_common.wire.signing)."""
    from .roster import members

    return Roster(keys, members(scenario), keyring.public)
