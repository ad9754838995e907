"""Hostile messages on every key during a lockstep run: every service keeps running and counts what it
rejected, and the run's decisions and metrics equal the clean run's with the same seed."""

from collections import Counter

import pytest

from .attack import MODE, SEED, assert_same_run, attacked_run

SERVICES = ("world", "v2v_bridge", "ego", "iov-iov", "iov-hidden")


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    return attacked_run(tmp_path_factory.mktemp("hostile"), "hostile")


def test_the_attacked_run_equals_the_clean_run(runs, hostile):
    res, _, sent, _ = hostile
    assert sent["total"] > 1000  # the corpus really went out, through most of the run
    assert sent["ticks"][0] <= 10  # from the first ticks on (the world's start delay)
    assert_same_run(res, runs.get("t_junction", MODE, SEED)[0])


def test_every_service_counts_what_it_rejected_by_kind(hostile):
    res, ego, sent, _ = hostile
    rej = res["rejected"]
    print({s: sum(rej[s].values()) for s in SERVICES}, "total", rej["total"], "sent", sent["total"])
    for s in SERVICES:
        assert rej[s] and sum(rej[s].values()) > 0, s
    assert rej["total"] == sum(sum(rej[s].values()) for s in SERVICES)
    assert ego["rejected"] == rej["ego"]
    reasons = Counter()
    for s in SERVICES:
        for kind, n in rej[s].items():
            reasons[kind.split("/")[1]] += n
    for reason in ("malformed", "too_large", "schema", "wrong_kind", "invalid", "wrong_sender", "wrong_tick",
                   "replay", "late", "bad_signature"):
        assert reasons[reason] > 0, reason
    # every key the corpus went to: its subscribers rejected messages of it
    by_key = Counter()
    for s in SERVICES:
        for kind, n in rej[s].items():
            by_key[kind.split("/")[0]] += n
    for key in {k.split("/")[0] for k in sent["sent"]}:
        assert by_key[key] > 0, key
    # a link request signed by an impostor or replayed opens no link (the run equals the clean one): counted
    assert rej["v2v_bridge"].get("request/bad_signature", 0) > 0 and rej["v2v_bridge"].get("request/replay", 0) > 0
    seen = res["attacks_seen"]
    assert seen["forged_link_request"] == rej["v2v_bridge"]["request/bad_signature"] + rej["v2v_bridge"].get(
        "request/unknown_key", 0)
    assert seen["forged_map"] > 0 and seen["forged_token"] == seen["unauthorised_subscription"] == 0
    # a vehicle's sensors key has one subscriber: all it got was rejected, nearly all that was sent got there
    sensors_sent = sum(n for k, n in sent["sent"].items() if k.startswith("sensors/"))
    assert 0.9 * sensors_sent <= by_key["sensors"] <= sensors_sent


def test_every_service_logs_one_line_per_kind_of_error(hostile):
    res, _, _, out = hostile
    for s in SERVICES:
        log = (out / "logs" / f"{s}.log").read_text()
        lines = [line for line in log.splitlines() if "rejected a " in line]
        assert len(lines) == len(res["rejected"][s]), (s, lines[:5])
        assert "Traceback" not in log
