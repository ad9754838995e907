"""The bridge's book of link requests (services.v2v_bridge.service.LinkRequests), no Zenoh: a link is asked for
only by its receiver's signed request, from the tick the request names, and a bad request changes nothing."""

import pytest

from cpod_common.wire import roster, signing
from cpod_common.world import scenarios
from cpod_common.wire.messages import LinkRequest, SensingMap, SensorSpec
from services.v2v_bridge.service import LinkRequests

SCENARIO = scenarios.load("t_junction")
CONNECTED = [v.id for v in SCENARIO.vehicles if v.connected]  # ego, iov
VEHICLES = [v.id for v in SCENARIO.vehicles]


@pytest.fixture(scope="module")
def rings(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    signing.generate(roster.ids(SCENARIO), d)
    return {me: signing.KeyRing.from_dir(d, roster.ids(SCENARIO), me) for me in roster.ids(SCENARIO)}


def book(rings) -> LinkRequests:
    gate = signing.EnvelopeGate(rings["v2v_bridge"], "run1", signing.REQUEST_KIND, senders=VEHICLES)
    return LinkRequests(gate, CONNECTED)


def sealed(rings, who, seq, tick, sources, key_of=None):
    return signing.Signer(rings[key_of or who].private, "run1", who).seal(
        LinkRequest(who, seq, tick * 0.1, tick, tuple(sources)))


def test_a_link_is_asked_for_from_the_tick_its_request_names(rings):
    b = book(rings)
    assert b.take("ego", sealed(rings, "ego", 1, 5, ["iov"]), tick=4) == (None, "")
    assert b.due(4) == set()  # not yet: the request is for tick 5 on
    assert b.due(5) == b.due(6) == {("iov", "ego")}
    assert b.take("ego", sealed(rings, "ego", 2, 8, []), tick=7) == (None, "")  # it no longer wants it
    assert b.due(7) == {("iov", "ego")} and b.due(8) == set() and b.due(9) == set()


@pytest.mark.parametrize("case, reason", [
    ("replay", "replay"), ("not connected", "invalid"), ("its own map", "invalid"), ("far ahead", "wrong_tick"),
    ("on another's key", "wrong_sender"), ("another's signature", "bad_signature"),
    ("no vehicle", "unknown_key"), ("a map", "wrong_kind")])
def test_a_bad_request_is_refused_with_its_reason_and_changes_nothing(rings, case, reason):
    b = book(rings)
    assert b.take("ego", sealed(rings, "ego", 3, 5, ["iov"]), tick=4)[0] is None
    data, dst = {
        "replay": (sealed(rings, "ego", 3, 6, []), "ego"),
        "not connected": (sealed(rings, "ego", 4, 6, ["hidden"]), "ego"),  # hidden sends no maps
        "far ahead": (sealed(rings, "ego", 4, 9, []), "ego"),
        "on another's key": (sealed(rings, "ego", 4, 6, []), "iov"),
        "another's signature": (sealed(rings, "ego", 4, 6, [], key_of="iov"), "ego"),
        "no vehicle": (sealed(rings, "world", 4, 6, ["iov"]), "world"),  # the world is no receiver
        "a map": (signing.Signer(rings["ego"].private, "run1", "ego").seal(_a_map("ego")), "ego"),
        "its own map": (_own_map_request(rings), "ego"),
    }[case]
    got, detail = b.take(dst, data, tick=4)
    assert got == reason and detail
    assert b.due(6) == {("iov", "ego")}  # the good request alone holds


def _a_map(sender: str):
    """A signed map where a request is due: its own envelope kind keeps it from passing for one."""
    return SensingMap(sender, 3, 0.3, (0.0, 0.0, 0.0), SensorSpec(50.0, 3.14), ())


def _own_map_request(rings) -> bytes:
    """A request of the ego for its own map, signed: the LinkRequest check refuses it when decoded."""
    import msgpack

    from cpod_common.wire.messages import encode

    body = encode(LinkRequest("ego", 4, 0.6, 6, ("iov",)))
    wire = msgpack.unpackb(body, raw=False)
    wire["sources"] = ["ego"]
    body = msgpack.packb(wire, use_bin_type=True)
    sig = rings["ego"].private.sign(signing._signed_part("run1", "ego", 4, 0.6, body, signing.REQUEST_KIND))
    return signing._pack("ego", 4, 0.6, body, sig, signing.REQUEST_KIND)
