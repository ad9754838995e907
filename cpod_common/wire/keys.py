"""Every Zenoh key expression used by cpod.

All keys of one run live under the namespace ``cpod/<run_id>`` so several
runs can share one Zenoh network::

    {ns}/vehicle/{vid}/sensors      world -> vehicle   SensorFrame
    {ns}/vehicle/{vid}/control      vehicle -> world   Control
    {ns}/vehicle/{vid}/decision     ego -> recorders   Decision
    {ns}/vehicle/{vid}/received     vehicle -> world   RxStats: what it has accepted over V2V, before each Control
    {ns}/v2v/tx/{src}               vehicle -> bridge  SensingMap (sent)
    {ns}/v2v/rx/{dst}/{src}         bridge -> vehicle  SensingMap (delivered)
    {ns}/v2v/request/{dst}          vehicle -> bridge  LinkRequest (signed): the maps it wants
    {ns}/v2v/stats                  bridge -> all      LinkStats: per link, once a tick is delivered
    {ns}/v2v/uplink                 bridge -> all      UplinkStats: per source, once a tick is settled
    {ns}/world/tick                 world -> all       Tick
    {ns}/world/truth                world -> recorders GroundTruth
    {ns}/world/manifest             queryable (world)  RunManifest: asked with the asker's, answered with the run's
    {ns}/alive/{service}/{vid}/{proof}   liveliness tokens; proof: the owner's signature (cpod_common.wire.liveliness)

Every variable chunk (run id, vehicle id, service name) must be a valid id:
1..64 characters of ``[A-Za-z0-9_.-]`` (the same rule as message ids, see
:func:`cpod_common.wire.messages.is_valid_id`), so no chunk can be empty or carry
the Zenoh specials ``/ * $ # ?``; a token's proof is 1..128 characters of
``[A-Za-z0-9_-]`` (base64url).  Invalid input raises ``ValueError`` naming the
argument.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from cpod_common.wire.messages import ID_PATTERN, MAX_ID_LEN, is_valid_id

__all__ = ["ROOT", "Keys", "validate_id", "validate_run_id"]

ROOT = "cpod"
PROOF_RE = re.compile(r"[A-Za-z0-9_-]{1,128}")  # a token's proof chunk: base64url, no padding


def validate_id(value: object, name: str = "id") -> str:
    """Return ``value`` if it is a valid id chunk, else raise ValueError naming ``name``."""
    if not is_valid_id(value):
        shown = repr(value) if len(repr(value)) <= 80 else repr(value)[:77] + "..."
        raise ValueError(f"{name}: invalid id {shown}: must be a str of 1..{MAX_ID_LEN} "
                         f"characters of {ID_PATTERN}")
    return value  # type: ignore[return-value]


def validate_run_id(run_id: object) -> str:
    return validate_id(run_id, "run_id")


@dataclass(frozen=True, slots=True)
class Keys:
    """Key expressions of one run: ``Keys("run42").sensors("veh1")``."""

    run_id: str

    def __post_init__(self) -> None:
        validate_run_id(self.run_id)

    @property
    def ns(self) -> str:
        return f"{ROOT}/{self.run_id}"

    def all(self) -> str:
        """Every key of this run (for recorders and debugging)."""
        return f"{self.ns}/**"

    # --- vehicles -------------------------------------------------------
    def sensors(self, vid: str) -> str:
        return f"{self.ns}/vehicle/{validate_id(vid, 'vid')}/sensors"

    def control(self, vid: str) -> str:
        return f"{self.ns}/vehicle/{validate_id(vid, 'vid')}/control"

    def control_all(self) -> str:
        return f"{self.ns}/vehicle/*/control"

    def decision(self, vid: str = "ego") -> str:
        return f"{self.ns}/vehicle/{validate_id(vid, 'vid')}/decision"

    def received(self, vid: str) -> str:
        return f"{self.ns}/vehicle/{validate_id(vid, 'vid')}/received"

    # --- V2V ------------------------------------------------------------
    def v2v_tx(self, src: str) -> str:
        return f"{self.ns}/v2v/tx/{validate_id(src, 'src')}"

    def v2v_tx_all(self) -> str:
        return f"{self.ns}/v2v/tx/*"

    def v2v_rx(self, dst: str, src: str) -> str:
        return f"{self.ns}/v2v/rx/{validate_id(dst, 'dst')}/{validate_id(src, 'src')}"

    def v2v_request(self, dst: str) -> str:
        return f"{self.ns}/v2v/request/{validate_id(dst, 'dst')}"

    def v2v_request_all(self) -> str:
        return f"{self.ns}/v2v/request/*"

    def v2v_stats(self) -> str:
        return f"{self.ns}/v2v/stats"

    def v2v_uplink(self) -> str:
        return f"{self.ns}/v2v/uplink"

    # --- world ----------------------------------------------------------
    def tick(self) -> str:
        return f"{self.ns}/world/tick"

    def truth(self) -> str:
        return f"{self.ns}/world/truth"

    def manifest(self) -> str:
        return f"{self.ns}/world/manifest"

    # --- liveliness -----------------------------------------------------
    def alive(self, service: str, vid: str, proof: str) -> str:
        """The token of ``service``/``vid``, whose last chunk proves who declared it (cpod_common.wire.liveliness)."""
        if not isinstance(proof, str) or not PROOF_RE.fullmatch(proof):
            raise ValueError(f"proof: invalid token proof {str(proof)[:40]!r}: 1..128 characters of [A-Za-z0-9_-]")
        return f"{self.ns}/alive/{validate_id(service, 'service')}/{validate_id(vid, 'vid')}/{proof}"

    def alive_of(self, service: str, vid: str) -> str:
        """Every token under the name of ``service``/``vid`` (a liveliness query)."""
        return f"{self.ns}/alive/{validate_id(service, 'service')}/{validate_id(vid, 'vid')}/*"

    def alive_all(self) -> str:
        return f"{self.ns}/alive/**"

    # --- parsing (keys of received samples; str or zenoh.KeyExpr) --------
    def _parse(self, key: object, shape: tuple[str, ...], what: str) -> tuple[str, ...]:
        """Match ``key`` against ns + shape, where None in shape is a variable id chunk."""
        text = str(key)
        parts = text.split("/")
        want = (ROOT, self.run_id) + shape
        if len(parts) == len(want) and all(
                p == w if w is not None else is_valid_id(p) for p, w in zip(parts, want)):
            return tuple(p for p, w in zip(parts, want) if w is None)
        pattern = "/".join(w if w is not None else "<id>" for w in want)
        raise ValueError(f"key: {text[:200]!r} is not a {what} key (expected {pattern})")

    def parse_alive(self, key: object) -> tuple[str, str, str]:
        """``{ns}/alive/{service}/{vid}/{proof}`` -> ``(service, vid, proof)``."""
        text = str(key)
        head, _, proof = text.rpartition("/")
        service, vid = self._parse(head, ("alive", None, None), "liveliness")
        if not PROOF_RE.fullmatch(proof):
            raise ValueError(f"key: {text[:200]!r} is not a liveliness key (expected {self.ns}/alive/<id>/<id>/<proof>)")
        return service, vid, proof

    def parse_v2v_request(self, key: object) -> str:
        """``{ns}/v2v/request/{dst}`` -> ``dst``."""
        (dst,) = self._parse(key, ("v2v", "request", None), "V2V request")
        return dst

    def parse_v2v_rx(self, key: object) -> tuple[str, str]:
        """``{ns}/v2v/rx/{dst}/{src}`` -> ``(dst, src)``."""
        dst, src = self._parse(key, ("v2v", "rx", None, None), "V2V rx")
        return dst, src

    def parse_v2v_tx(self, key: object) -> str:
        """``{ns}/v2v/tx/{src}`` -> ``src``."""
        (src,) = self._parse(key, ("v2v", "tx", None), "V2V tx")
        return src

    def parse_control(self, key: object) -> str:
        """``{ns}/vehicle/{vid}/control`` -> ``vid`` (for control_all subscribers)."""
        (vid,) = self._parse(key, ("vehicle", None, "control"), "control")
        return vid
