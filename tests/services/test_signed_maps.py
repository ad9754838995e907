"""Signed sensing maps over real processes: an impostor that publishes forged maps for the IOV (its own key,
everything else right) on the ego's rx key changes no decision, and none of its maps is accepted."""

import pytest

from .attack import MODE, SEED, assert_same_run, attacked_run


@pytest.fixture(scope="module")
def impostor(tmp_path_factory):
    return attacked_run(tmp_path_factory.mktemp("impostor"), "impostor", "--impostor")


def test_an_impostor_changes_no_decision(runs, impostor):
    res, _, sent, _ = impostor
    assert sent["sent"].get("rx/forged", 0) > 100
    assert sent["ticks"][0] <= 10  # from before the ego's first ACTIVE decision (the world's start delay)
    assert_same_run(res, runs.get("t_junction", MODE, SEED)[0])


def test_no_forged_map_is_accepted_and_all_that_arrive_are_counted(runs, impostor):
    res, ego, sent, out = impostor
    _, clean_ego = runs.get("t_junction", MODE, SEED)
    accepted = {r[4] for r in ego["received"]}
    assert accepted and not accepted & set(sent["forged"])  # forged maps accepted: 0
    assert [r[1:4] for r in ego["received"]] == [r[1:4] for r in clean_ego["received"]]
    assert res["v2v_bytes_ego"] == res["v2v_bytes_bridge"]
    # the ego's rx subscriber exists only while ACTIVE: it got some of the forged maps, and rejected each
    # (one may land just as the subscriber goes: rejected then as unsubscribed, before its signature is read)
    assert 0 < ego["rejected"]["rx/bad_signature"]
    assert set(ego["rejected"]) <= {"rx/bad_signature", "rx/unsubscribed"}
    assert sum(ego["rejected"].values()) <= sent["sent"]["rx/forged"]
    assert res["rejected"]["v2v_bridge"].get("tx/bad_signature", 0) > 0  # nor delivered, nor metered
    print("forged sent", sent["sent"], "rejected by the ego", ego["rejected"], "by the bridge",
          res["rejected"]["v2v_bridge"])
