"""A count of the messages a service rejected, by (key kind, reason), with one log line per kind of error.

Every receive path of every service hands what it throws away to one :class:`Rejections`. The first
rejection of each ``(key, reason)`` is logged as one line (with the decoder's text); the later ones are only
counted, so a flood of hostile traffic cannot flood the log. ``as_dict()`` goes into the service's report and
from there into ``results.json`` under ``rejected`` (docs/security.md lists the kinds).

Key kinds are the parts of the key a message came on: ``sensors``, ``control``, ``decision``, ``tx``, ``rx``,
``request``, ``stats``, ``tick``, ``truth``, ``alive``, ``raw``, and ``subscription`` (a subscriber the bridge
refuses to serve). Reasons:

- from the decoder (:func:`reason_of`): ``malformed`` (not msgpack, truncated, not a map), ``too_large``
  (over :data:`~cpod_common.wire.messages.MAX_PAYLOAD`), ``schema`` (an unknown schema version), ``wrong_kind``
  (a valid message of another kind, e.g. an unsigned map where a signed one is due), ``invalid`` (a field:
  type, NaN/inf, range, array length, missing or unknown key, an unknown kind);
- semantic: ``wrong_sender`` (not the vehicle of the key, or not a vehicle of the run), ``wrong_tick`` (not
  the tick expected now), ``late`` (for a tick already closed: an old replay and a genuinely late message
  look the same), ``replay`` (a sequence number or tick not newer than one already taken), ``unsubscribed``
  (a map on an rx key the vehicle does not follow now);
- signed maps and link requests (:mod:`cpod_common.wire.signing`): ``unknown_key`` (no public key for the
  sender), ``bad_signature``, ``stale`` (older than ``[v2v] max_map_age_s`` when it is due to be used);
- ``forged``: a liveliness token that is no service of the run with a valid proof (cpod_common.wire.liveliness);
- ``unrequested``: a subscriber on an rx key whose vehicle has not asked for that link (a signed request).

:func:`attacks_seen` sorts the rejections that only an attacker causes into ``results.json``'s
``attacks_seen`` (:data:`ATTACKS`).
"""

from __future__ import annotations

from collections import Counter

from .messages import MessageError

REASONS = ("malformed", "too_large", "schema", "wrong_kind", "invalid", "wrong_sender", "wrong_tick", "late",
           "replay", "unsubscribed", "unknown_key", "bad_signature", "stale", "forged", "unrequested")
# results.json's attacks_seen: per kind of attack, the "<key>/<reason>" rejections that show it. A late or
# replayed message can be an honest one gone astray; these cannot.
ATTACKS = {
    "forged_token": ("alive/forged",),
    "unauthorised_subscription": ("subscription/unrequested",),
    "forged_link_request": ("request/bad_signature", "request/unknown_key"),
    "forged_map": ("tx/bad_signature", "tx/unknown_key", "rx/bad_signature", "rx/unknown_key"),
}


def reason_of(e: MessageError) -> str:
    """The reason kind of a decoding error, from the path its text starts with (see :mod:`cpod_common.wire.messages`)."""
    text = str(e)
    if text.startswith("message: payload too large"):
        return "too_large"
    if text.startswith("message: "):  # malformed msgpack, not a map at top level, not bytes
        return "malformed"
    if text.startswith("message.v:"):
        return "schema"
    if text.startswith("message.kind: expected"):
        return "wrong_kind"
    return "invalid"


class Rejections:
    """Counts by ``(key, reason)``; logs the first of each as one line through ``log(text)``."""

    def __init__(self, log=None, prefix: str = ""):
        self.counts: Counter = Counter()
        self._log = log
        self.prefix = prefix

    def add(self, key: str, reason: str, detail: str = "") -> None:
        assert reason in REASONS, reason
        first = (key, reason) not in self.counts
        self.counts[(key, reason)] += 1
        if first and self._log is not None:
            detail = " ".join(str(detail).split())
            detail = detail if len(detail) <= 200 else detail[:197] + "..."
            self._log(f"{self.prefix}rejected a {key} message ({reason}){': ' + detail if detail else ''}; "
                      f"further {key}/{reason} rejections are only counted")

    def error(self, key: str, e: MessageError) -> None:
        self.add(key, reason_of(e), str(e))

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, int]:
        """``{"<key>/<reason>": count}``, sorted; empty when nothing was rejected."""
        return {f"{k}/{r}": n for (k, r), n in sorted(self.counts.items())}


def summary(per_service: dict[str, dict[str, int] | None]) -> dict:
    """``results.json``'s ``rejected``: ``{service: {kind: count} or None (no report), ..., "total": n}``."""
    out: dict = {name: (dict(d) if d is not None else None) for name, d in sorted(per_service.items())}
    out["total"] = sum(sum(d.values()) for d in per_service.values() if d)
    return out


def attacks_seen(rejected: dict) -> dict[str, int]:
    """``results.json``'s ``attacks_seen``: per kind of :data:`ATTACKS`, how many rejections every service
    reported (``rejected`` as :func:`summary` makes it; a service with no report counts nothing)."""
    per = [d for name, d in rejected.items() if name != "total" and d]
    return {kind: sum(d.get(k, 0) for d in per for k in keys) for kind, keys in ATTACKS.items()}
