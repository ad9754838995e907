"""The rejection counter (cpod_common.wire.rejections) and the reason kinds of decoding errors."""

import math

import msgpack
import pytest

from cpod_common.wire.messages import MAX_PAYLOAD, SCHEMA_VERSION, Control, MessageError, Tick, decode_as, encode
from cpod_common.wire.rejections import ATTACKS, Rejections, attacks_seen, reason_of, summary


def test_the_first_of_each_kind_is_logged_once_then_only_counted():
    lines = []
    r = Rejections(lines.append, "ego: ")
    for _ in range(3):
        r.add("rx", "bad_signature", "the signature does not verify")
    r.add("rx", "replay", "seq 3 after 4")
    r.add("control", "wrong_tick")
    assert r.as_dict() == {"control/wrong_tick": 1, "rx/bad_signature": 3, "rx/replay": 1} and r.total == 5
    assert len(lines) == 3 and all(line.startswith("ego: rejected a ") for line in lines)
    assert "bad_signature" in lines[0] and "only counted" in lines[0]
    with pytest.raises(AssertionError):
        r.add("rx", "no-such-reason")


def test_the_summary_totals_the_services_that_reported():
    s = summary({"world": {"control/late": 2}, "ego": {"rx/replay": 1, "tick/schema": 4}, "iov-iov": None})
    assert s == {"ego": {"rx/replay": 1, "tick/schema": 4}, "iov-iov": None, "world": {"control/late": 2}, "total": 7}


def test_attacks_seen_counts_only_what_no_honest_message_causes():
    s = summary({"world": {"alive/forged": 3, "control/late": 2}, "ego": {"alive/forged": 1, "rx/bad_signature": 2,
                 "rx/replay": 5}, "v2v_bridge": {"subscription/unrequested": 4, "request/bad_signature": 1,
                 "tx/unknown_key": 1}, "iov-iov": None})
    assert attacks_seen(s) == {"forged_token": 4, "unauthorised_subscription": 4, "forged_link_request": 1,
                               "forged_map": 3}
    assert attacks_seen(summary({"world": {}, "ego": None})) == dict.fromkeys(ATTACKS, 0)  # a clean run: zeros


def _reason(data, cls=Control) -> str:
    with pytest.raises(MessageError) as e:
        decode_as(data, cls)
    return reason_of(e.value)


def test_decoding_errors_have_their_reason_kinds():
    good = encode(Control("iov", 3, 1.0, 0.0))
    wire = msgpack.unpackb(good, raw=False)
    assert _reason(good[:5]) == "malformed"
    assert _reason(b"\xc1\xc1") == "malformed"
    assert _reason(msgpack.packb([1, 2])) == "malformed"
    assert _reason(msgpack.packb(bytes(MAX_PAYLOAD + 1))) == "too_large"
    assert _reason(msgpack.packb({**wire, "v": SCHEMA_VERSION + 1})) == "schema"
    assert _reason(encode(Tick(1, 0.1, 0.1, False))) == "wrong_kind"
    assert _reason(msgpack.packb({**wire, "acc": math.nan})) == "invalid"
    assert _reason(msgpack.packb({**wire, "acc": "fast"})) == "invalid"
    assert _reason(msgpack.packb({**wire, "pad": list(range(600))})) == "invalid"
    assert _reason(msgpack.packb({**wire, "kind": "Nope"})) == "invalid"
