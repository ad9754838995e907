"""Signed sensing maps and link requests (cpod_common.wire.signing), no Zenoh: the envelope, keys, and a receiver's
checks."""

import math
import subprocess
import sys
from pathlib import Path

import msgpack
import pytest

from cpod_common.wire import roster, signing
from cpod_common.world import scenarios
from cpod_common.wire.messages import LinkRequest, SensingMap, SensorSpec, encode

ROOT = Path(__file__).resolve().parents[2]


def smap(sender="iov", seq=3, t=0.3, x=1.0) -> SensingMap:
    from cpod_common.wire.messages import ObjectState

    cov = tuple(float(v) for v in [0.04, 0, 0, 0, 0, 0.04, 0, 0, 0, 0, 0.0004, 0, 0, 0, 0, 0.04])
    return SensingMap(sender, seq, t, (0.0, 0.0, 0.0), SensorSpec(50.0, 2 * math.pi),
                      (ObjectState("hidden", x, 2.0, 0.0, 5.0, 4.5, 1.8, cov, 0),))


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys")
    signing.generate(["ego", "iov"], d)
    return d


def ring(keys, me=None):
    return signing.KeyRing.from_dir(keys, ["ego", "iov"], me)


def test_a_signed_map_verifies_and_its_size_is_known_without_signing(keys):
    data = signing.Signer(ring(keys, "iov").private, "run1", "iov").seal(smap())
    got, reason, _ = signing.MapGate(ring(keys), "run1").check("iov", data)
    assert reason is None and got == smap()
    assert len(data) == signing.signed_size(len(encode(smap())), "iov", 3, 0.3)


@pytest.mark.parametrize("case, reason", [
    ("wrong_key", "bad_signature"),  # signed with the ego's key, sent as the IOV's
    ("impostor", "bad_signature"),  # a key that is nobody's
    ("other_run", "bad_signature"),  # the same keys, another run id
    ("flipped_body", "bad_signature"),
    ("sender_key", "wrong_sender"),  # the IOV's map on the ego's key
    ("truncated", "malformed"),
    ("unsigned", "wrong_kind"),
    ("schema", "schema"),
    ("nan_t", "invalid"),
    ("short_sig", "invalid"),
])
def test_a_bad_envelope_is_rejected_with_its_reason(keys, case, reason):
    gate = signing.MapGate(ring(keys), "run1")
    signer = signing.Signer(ring(keys, "iov").private, "run1", "iov")
    good = signer.seal(smap())
    src = "iov"
    if case == "wrong_key":
        data = signing.Signer(ring(keys, "ego").private, "run1", "iov").seal(smap())
    elif case == "impostor":
        data = signing.Signer(signing.new_private_key(), "run1", "iov").seal(smap())
    elif case == "other_run":
        data = signing.Signer(ring(keys, "iov").private, "run2", "iov").seal(smap())
    elif case == "flipped_body":
        w = msgpack.unpackb(good, raw=False)
        w["body"] = encode(smap(x=9.0))
        data = msgpack.packb(w, use_bin_type=True)
    elif case == "sender_key":
        data, src = good, "ego"
    elif case == "truncated":
        data = good[:len(good) // 2]
    elif case == "unsigned":
        data = encode(smap())
    else:
        w = msgpack.unpackb(good, raw=False)
        if case == "schema":
            w["v"] = signing.ENVELOPE_VERSION + 1
        elif case == "nan_t":
            w["t"] = math.nan
        else:
            w["sig"] = w["sig"][:10]
        data = msgpack.packb(w, use_bin_type=True)
    got, why, detail = gate.check(src, data)
    assert got is None and why == reason, detail
    assert gate.check_envelope(src, data)[:2] == (None, reason)  # the relay's checks catch it too


def test_the_relay_checks_the_signature_and_leaves_the_signed_body_to_the_receiver(keys):
    key = ring(keys, "iov").private
    body = encode(smap(seq=4))  # the body says seq 4, the signed envelope seq 3
    sig = key.sign(signing._signed_part("run1", "iov", 3, 0.3, body))
    data = signing._pack("iov", 3, 0.3, body, sig)
    gate = signing.MapGate(ring(keys), "run1")
    env, why, _ = gate.check_envelope("iov", data)
    assert why is None and (env.sender, env.seq, env.body) == ("iov", 3, body)
    assert gate.check("iov", data)[1] == "invalid"
    good = signing.Signer(key, "run1", "iov").seal(smap())
    assert gate.check_envelope("iov", good)[0].body == encode(smap())


def test_the_receiver_rejects_a_replay_a_future_seq_and_a_stale_map(keys):
    signer = signing.Signer(ring(keys, "iov").private, "run1", "iov")
    rx = signing.MapReceiver(ring(keys), "run1", max_age_s=0.5)
    assert rx.accept("iov", signer.seal(smap(seq=3, t=0.3)), world_tick=3)[1] is None
    assert rx.accept("iov", signer.seal(smap(seq=3, t=0.3)), world_tick=3)[1] == "replay"  # the same again
    assert rx.accept("iov", signer.seal(smap(seq=2, t=0.2)), world_tick=3)[1] == "replay"  # older
    assert rx.accept("iov", signer.seal(smap(seq=9, t=0.9)), world_tick=3)[1] == "wrong_tick"  # from the future
    assert rx.accept("iov", signer.seal(smap(seq=4, t=0.4)), world_tick=3)[1] is None  # the next tick's: fine
    assert not rx.stale(smap(t=0.3), 0.8) and rx.stale(smap(t=0.3), 0.81) and rx.stale(smap(t=0.9), 0.3)


def test_a_key_directory_must_hold_every_connected_vehicles_key(keys, tmp_path):
    with pytest.raises(signing.KeyDirError, match="hidden.pub"):
        signing.KeyRing.from_dir(keys, ["ego", "iov", "hidden"])
    (tmp_path / "iov.pub").write_bytes((keys / "ego.pub").read_bytes())
    (tmp_path / "ego.pub").write_bytes((keys / "ego.pub").read_bytes())
    (tmp_path / "iov.key").write_bytes((keys / "iov.key").read_bytes())
    with pytest.raises(signing.KeyDirError, match="does not match"):
        signing.KeyRing.from_dir(tmp_path, ["ego", "iov"], "iov")


def test_a_map_is_taken_only_from_a_connected_vehicle(keys):
    data = signing.Signer(ring(keys, "ego").private, "run1", "ego").seal(smap(sender="ego"))
    assert signing.MapGate(ring(keys), "run1").check("ego", data)[1] is None
    assert signing.MapGate(ring(keys), "run1", senders=["iov"]).check("ego", data)[1] == "unknown_key"


def test_a_link_request_is_signed_in_an_envelope_of_its_own(keys):
    req = LinkRequest("ego", 2, 0.5, 6, ("iov",))
    data = signing.Signer(ring(keys, "ego").private, "run1", "ego").seal(req)
    gate = signing.EnvelopeGate(ring(keys), "run1", signing.REQUEST_KIND)
    assert gate.check("ego", data) == (req, None, "")
    assert gate.check("iov", data)[1] == "wrong_sender"  # the ego's request on the IOV's key
    forged = signing.Signer(signing.new_private_key(), "run1", "ego").seal(req)
    assert gate.check("ego", forged)[1] == "bad_signature"
    # a map never passes for a request, nor a request for a map: each kind has its own envelope and domain
    as_map = signing.Signer(ring(keys, "ego").private, "run1", "ego").seal(smap(sender="ego"))
    assert gate.check("ego", as_map)[1] == "wrong_kind"
    assert signing.MapGate(ring(keys), "run1").check("ego", data)[1] == "wrong_kind"
    w = msgpack.unpackb(data, raw=False)
    w["kind"] = signing.KIND
    assert signing.MapGate(ring(keys), "run1").check("ego", msgpack.packb(w, use_bin_type=True))[1] == "bad_signature"


def test_a_vehicle_may_not_take_the_name_of_a_service(tmp_path):
    text = scenarios.resolve("t_junction").read_text().replace('id = "hidden"', 'id = "world"')
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(roster.RosterError, match="'world'"):
        roster.members(scenarios.load(p))


def test_insecure_keys_are_labelled_and_differ_per_run():
    a = signing.KeyRing.insecure_keys("run1", ["iov"], "iov")
    b = signing.KeyRing.insecure_keys("run2", ["iov"], "iov")
    assert a.insecure and "INSECURE" in a.where
    data = signing.Signer(a.private, "run1", "iov").seal(smap())
    assert signing.MapGate(a, "run1").check("iov", data)[1] is None
    assert signing.MapGate(b, "run1").check("iov", data)[1] == "bad_signature"


def test_keygen_is_one_command_and_does_not_overwrite(tmp_path):
    cmd = [sys.executable, "-m", "cpod_common.runner.cli", "keygen", "--scenario", "t_junction", "--out", str(tmp_path / "k")]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    owners = roster.ids(scenarios.load("t_junction"))
    assert owners == ["world", "v2v_bridge", "ego", "iov", "hidden"]  # every service, connected or not
    assert sorted(p.name for p in (tmp_path / "k").iterdir()) == sorted(
        f"{v}.{e}" for v in owners for e in ("key", "pub"))
    assert (tmp_path / "k" / "iov.key").stat().st_mode & 0o077 == 0
    for me in owners:
        signing.KeyRing.from_dir(tmp_path / "k", owners, me)
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "exists" in again.stderr


def test_a_service_with_a_bad_key_dir_exits_2_naming_it(tmp_path):
    r = subprocess.run([sys.executable, "-m", "services.iov", "--vehicle", "iov", "--key-dir", str(tmp_path / "none")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--key-dir" in r.stderr and "none" in r.stderr, r.stderr


def test_max_map_age_is_read_strictly(tmp_path):
    text = scenarios.resolve("t_junction").read_text()
    assert scenarios.load("t_junction").link.max_map_age_s == 0.5
    p = tmp_path / "s.toml"
    p.write_text(text.replace("bandwidth_kbps = 6000.0", "bandwidth_kbps = 6000.0\nmax_map_age_s = 0.2"))
    assert scenarios.load(p).link.max_map_age_s == 0.2
    p.write_text(text.replace("bandwidth_kbps = 6000.0", "bandwidth_kbps = 6000.0\nmax_map_age_s = -1"))
    with pytest.raises(scenarios.ScenarioError, match="max_map_age_s"):
        scenarios.load(p)
