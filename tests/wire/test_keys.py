"""Zenoh key expressions: formats, parsing and id validation."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import given, settings, strategies as st

from cpod_common.wire.keys import Keys, validate_id, validate_run_id

K = Keys("run42")

BAD_IDS = ["", "a/b", "/a", "a/", "*", "**", "a*", "$*", "a$b", "#", "a?b", "a b", "a\nb",
           "@a", "é", "x" * 65, None, 1, 1.5, b"ego", ["ego"]]

ids = st.from_regex(r"[A-Za-z0-9_.-]{1,64}", fullmatch=True)
proofs = st.from_regex(r"[A-Za-z0-9_-]{1,128}", fullmatch=True)
PROOF = "A" * 86  # the base64url of a 64-byte signature


def all_keys(k: Keys, a: str = "veh1", b: str = "ego") -> list[str]:
    return [k.sensors(a), k.control(a), k.control_all(), k.decision(), k.decision(a),
            k.received(a), k.v2v_tx(a), k.v2v_tx_all(), k.v2v_rx(b, a), k.v2v_stats(), k.v2v_uplink(), k.tick(), k.truth(),
            k.v2v_request(a), k.v2v_request_all(), k.alive("world", a, PROOF), k.alive_of("world", a),
            k.alive_all(), k.all()]


def test_formats():
    assert K.ns == "cpod/run42"
    assert K.sensors("veh1") == "cpod/run42/vehicle/veh1/sensors"
    assert K.control("veh1") == "cpod/run42/vehicle/veh1/control"
    assert K.control_all() == "cpod/run42/vehicle/*/control"
    assert K.decision() == "cpod/run42/vehicle/ego/decision"
    assert K.decision("veh2") == "cpod/run42/vehicle/veh2/decision"
    assert K.v2v_tx("veh1") == "cpod/run42/v2v/tx/veh1"
    assert K.v2v_tx_all() == "cpod/run42/v2v/tx/*"
    assert K.v2v_rx("ego", "veh1") == "cpod/run42/v2v/rx/ego/veh1"
    assert K.v2v_stats() == "cpod/run42/v2v/stats"
    assert K.v2v_uplink() == "cpod/run42/v2v/uplink"
    assert K.received("ego") == "cpod/run42/vehicle/ego/received"
    assert K.tick() == "cpod/run42/world/tick"
    assert K.truth() == "cpod/run42/world/truth"
    assert K.v2v_request("ego") == "cpod/run42/v2v/request/ego"
    assert K.v2v_request_all() == "cpod/run42/v2v/request/*"
    assert K.alive("ego", "ego", "p-_9") == "cpod/run42/alive/ego/ego/p-_9"
    assert K.alive_of("ego", "ego") == "cpod/run42/alive/ego/ego/*"
    assert K.alive_all() == "cpod/run42/alive/**"
    assert K.all() == "cpod/run42/**"


def test_keys_are_canonical_zenoh_key_expressions():
    for key in all_keys(K) + all_keys(Keys("a.b-c_D9"), "x" * 64, ".") :
        assert str(zenoh.KeyExpr(key)) == key


def test_wildcards_match_what_they_should():
    ke = zenoh.KeyExpr
    assert ke(K.control_all()).includes(ke(K.control("veh7")))
    assert not ke(K.control_all()).intersects(ke(K.sensors("veh7")))
    assert ke(K.v2v_tx_all()).includes(ke(K.v2v_tx("veh7")))
    assert not ke(K.v2v_tx_all()).intersects(ke(K.v2v_rx("ego", "veh7")))
    assert ke(K.alive_all()).includes(ke(K.alive("iov", "veh7", PROOF)))
    assert ke(K.alive_of("iov", "veh7")).includes(ke(K.alive("iov", "veh7", PROOF)))
    assert not ke(K.alive_of("iov", "veh7")).intersects(ke(K.alive("iov", "veh8", PROOF)))
    assert ke(K.v2v_request_all()).includes(ke(K.v2v_request("veh7")))
    assert ke(K.all()).includes(ke(K.truth()))
    # Runs are isolated from each other.
    other = Keys("run43")
    for a, b in zip(all_keys(K), all_keys(other)):
        assert not ke(a).intersects(ke(b))


@settings(max_examples=200, deadline=None)
@given(run=ids, a=ids, b=ids, proof=proofs)
def test_parse_round_trip(run, a, b, proof):
    k = Keys(run)
    assert k.parse_alive(k.alive(a, b, proof)) == (a, b, proof)
    assert k.parse_v2v_request(k.v2v_request(a)) == a
    assert k.parse_v2v_rx(k.v2v_rx(a, b)) == (a, b)
    assert k.parse_v2v_tx(k.v2v_tx(a)) == a
    assert k.parse_control(k.control(a)) == a
    for key in all_keys(k, a, b):
        zenoh.KeyExpr(key)


def test_parse_accepts_zenoh_key_expr():
    assert K.parse_alive(zenoh.KeyExpr(K.alive("world", "veh1", PROOF))) == ("world", "veh1", PROOF)
    assert K.parse_v2v_rx(zenoh.KeyExpr(K.v2v_rx("ego", "veh1"))) == ("ego", "veh1")
    assert K.parse_v2v_tx(zenoh.KeyExpr(K.v2v_tx("veh1"))) == "veh1"


@pytest.mark.parametrize("key", [
    "", "cpod", "cpod/run42", "cpod/run42/alive", "cpod/run42/alive/ego", "cpod/run42/alive/ego/v1",
    "cpod/run42/alive/ego/v1/x/y", "cpod/run43/alive/ego/v1/x", "xpod/run42/alive/ego/v1/x",
    "cpod/run42/alive/*/v1/x", "cpod/run42/alive/ego/**", "cpod/run42/alive/ego/$*/x",
    "cpod/run42/alive//v1/x", "cpod/run42/v2v/rx/ego/v1", "/cpod/run42/alive/ego/v1/x",
    "cpod/run42/alive/ego/v1/*", "cpod/run42/alive/ego/v1/a.b", "cpod/run42/alive/ego/v1/" + "x" * 129,
])
def test_parse_alive_rejects(key):
    with pytest.raises(ValueError, match="key"):
        K.parse_alive(key)


@pytest.mark.parametrize("key", [
    "cpod/run42/v2v/rx/ego", "cpod/run42/v2v/rx/ego/v1/x", "cpod/run42/v2v/tx/ego/v1",
    "cpod/run42/v2v/rx/*/v1", "cpod/other/v2v/rx/ego/v1", "cpod/run42/alive/ego/v1",
])
def test_parse_v2v_rx_rejects(key):
    with pytest.raises(ValueError):
        K.parse_v2v_rx(key)


@pytest.mark.parametrize("key", [
    "cpod/run42/v2v/tx", "cpod/run42/v2v/tx/*", "cpod/run42/v2v/tx/a/b",
    "cpod/run42/v2v/rx/a", "cpod/run1/v2v/tx/a", "cpod/run42/v2v/tx/" + "x" * 65,
])
def test_parse_v2v_tx_rejects(key):
    with pytest.raises(ValueError):
        K.parse_v2v_tx(key)
    with pytest.raises(ValueError):
        K.parse_control(key)


@pytest.mark.parametrize("bad", BAD_IDS)
def test_invalid_ids_raise_naming_the_argument(bad):
    with pytest.raises(ValueError, match="run_id"):
        Keys(bad)
    with pytest.raises(ValueError, match="run_id"):
        validate_run_id(bad)
    with pytest.raises(ValueError, match="vid"):
        K.sensors(bad)
    with pytest.raises(ValueError, match="vid"):
        K.control(bad)
    with pytest.raises(ValueError, match="vid"):
        K.decision(bad)
    with pytest.raises(ValueError, match="src"):
        K.v2v_tx(bad)
    with pytest.raises(ValueError, match="dst"):
        K.v2v_rx(bad, "ok")
    with pytest.raises(ValueError, match="src"):
        K.v2v_rx("ok", bad)
    with pytest.raises(ValueError, match="service"):
        K.alive(bad, "ok", PROOF)
    with pytest.raises(ValueError, match="vid"):
        K.alive("ok", bad, PROOF)
    with pytest.raises(ValueError, match="dst"):
        K.v2v_request(bad)
    with pytest.raises(ValueError, match="thing"):
        validate_id(bad, "thing")


@pytest.mark.parametrize("bad", ["", "a/b", "*", "a.b", "x" * 129, None, b"p"])
def test_a_bad_proof_is_refused(bad):
    with pytest.raises(ValueError, match="proof"):
        K.alive("ego", "ego", bad)


def test_valid_ids_pass_through():
    for good in ["a", "A-z_0.9", "x" * 64, ".", "..", "-", "veh_1"]:
        assert validate_id(good) == good
        assert validate_run_id(good) == good


def test_keys_is_frozen_and_hashable():
    with pytest.raises(AttributeError):
        K.run_id = "other"  # type: ignore[misc]
    assert Keys("run42") == K and hash(Keys("run42")) == hash(K)
