"""Liveliness tokens that prove their owner (cpod_common.wire.liveliness), no Zenoh: only a service of the run, with
its own key, names a token that a watcher counts."""

import pytest

from cpod_common.wire import roster, signing
from cpod_common.world import scenarios
from cpod_common.wire.keys import Keys
from cpod_common.wire.liveliness import ForgedToken, Roster, token_key, token_proof

SCENARIO = scenarios.load("t_junction")
KEYS = Keys("run1")


@pytest.fixture(scope="module")
def ring(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    signing.generate(roster.ids(SCENARIO), d)
    return {me: signing.KeyRing.from_dir(d, roster.ids(SCENARIO), me) for me in roster.ids(SCENARIO)}


def watcher(ring, keys=KEYS) -> Roster:
    return Roster(keys, roster.members(SCENARIO), ring["world"].public)


def test_every_service_of_the_run_names_a_genuine_token(ring):
    w = watcher(ring)
    for m in roster.members(SCENARIO):
        key = token_key(KEYS, ring[m.id].private, m)
        assert key.startswith(f"cpod/run1/alive/{m.service}/{m.id}/")
        assert w.check(key) == m and w.genuine(key)
    assert [m.token_name for m in roster.members(SCENARIO)] == [
        "world/world", "v2v_bridge/v2v_bridge", "ego/ego", "iov/iov", "iov/hidden"]


def forged_keys(ring) -> dict[str, str]:
    """Every way to name a token without the owner's key (or for no owner at all)."""
    iov, ego = roster.Member("iov", "iov"), roster.Member("ego", "ego")
    impostor = signing.new_private_key()
    return {
        "no proof": "cpod/run1/alive/iov/iov",
        "made-up proof": KEYS.alive("iov", "iov", "A" * 86),
        "not base64": KEYS.alive("iov", "iov", "A" * 85),
        "impostor's key": token_key(KEYS, impostor, iov),
        "another identity's key": token_key(KEYS, ring["ego"].private, iov),  # the ego signs the IOV's name
        "another service name": KEYS.alive("ego", "iov", token_proof(ring["iov"].private, "run1", iov)),
        "another run": token_key(Keys("run2"), ring["iov"].private, iov).replace("run2", "run1"),
        "no such vehicle": KEYS.alive("iov", "mallory", token_proof(ring["iov"].private, "run1", iov)),
        "the ego as an obstacle": token_key(KEYS, ring["ego"].private, roster.Member("ego", "iov")),
        "a chunk too many": token_key(KEYS, ring["ego"].private, ego) + "/x",
    }


FORGED = ["no proof", "made-up proof", "not base64", "impostor's key", "another identity's key",
          "another service name", "another run", "no such vehicle", "the ego as an obstacle", "a chunk too many"]


@pytest.mark.parametrize("case", FORGED)
def test_a_forged_token_is_refused_naming_why(ring, case):
    key = forged_keys(ring)[case]
    w = watcher(ring)
    with pytest.raises(ForgedToken):
        w.check(key)
    assert not w.genuine(key)


def test_a_genuine_key_is_checked_once(ring, monkeypatch):
    w = watcher(ring)
    key = token_key(KEYS, ring["iov"].private, roster.Member("iov", "iov"))
    w.check(key)
    monkeypatch.setattr(w, "public", {})  # no key any more: only the remembered check can answer
    assert w.check(key).id == "iov"
