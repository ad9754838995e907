"""Who takes part in a run: the world, the V2V bridge and one process per vehicle, each with an identity.

An identity is the id a service signs with (its Ed25519 key, cpod_common.wire.signing), logs in to Zenoh as (its
user, cpod_common.runner.access_control) and names its liveliness token with (``alive/<service>/<id>/<proof>``,
cpod_common.wire.liveliness): ``world``, ``v2v_bridge``, and every vehicle id of the scenario. The service of an
identity is ``world``, ``v2v_bridge``, ``ego`` for the ego and ``iov`` for every other vehicle (the service
that drives it). Two of them cannot share an id, so a vehicle may not be called ``world`` or ``v2v_bridge``.
"""

from __future__ import annotations

from dataclasses import dataclass

WORLD = "world"
BRIDGE = "v2v_bridge"  # the bridge's identity and service name (transport.BRIDGE_ID)
SERVICES = (WORLD, BRIDGE, "ego", "iov")


class RosterError(ValueError):
    """A scenario whose vehicles cannot all have an identity of their own; the text names the vehicle."""


@dataclass(frozen=True, slots=True)
class Member:
    id: str  # the identity: world, v2v_bridge, or a vehicle id
    service: str  # world, v2v_bridge, ego, iov

    @property
    def token_name(self) -> str:
        """``<service>/<id>``, as a token and the logs name it."""
        return f"{self.service}/{self.id}"


def members(scenario) -> tuple[Member, ...]:
    """Every identity of a run of ``scenario``: the world, the bridge, then the vehicles in scenario order."""
    out = [Member(WORLD, WORLD), Member(BRIDGE, BRIDGE)]
    for v in scenario.vehicles:
        if v.id in (WORLD, BRIDGE):
            raise RosterError(f"{scenario.name}: vehicle id {v.id!r} is the identity of the {v.id} service; "
                              f"rename the vehicle")
        out.append(Member(v.id, "ego" if v.id == scenario.ego.id else "iov"))
    return tuple(out)


def ids(scenario) -> list[str]:
    return [m.id for m in members(scenario)]
