"""V2V on demand, metered honestly: bytes move only on the map ticks after an ACTIVE decision (a connected vehicle
sends its map every [v2v] map_period_s, the rate at which the ego reads it), and the bridge's count equals the
ego's to the byte on a lossless link."""

import pytest

from .support import needs_planner


MAP_EVERY = 5  # ticks: the T-junction's decision period (0.5 s) over its tick (0.1 s)


def active_after(decisions: list[dict], ticks: int) -> set[int]:
    """The ticks whose map the ego gets: the map ticks after a tick on which the decision in force was ACTIVE."""
    by_tick = {d["tick"]: d["a_cpod"] == "ACTIVE" and d["iov"] is not None for d in decisions}
    out, active = set(), False
    for k in range(ticks):
        if active and k % MAP_EVERY == 0:
            out.add(k)
        active = by_tick.get(k, active)
    return out


def check(res, ego, expect: str):
    ticks = res["ticks"]
    received = [r[2] for r in ego["received"]]  # the seq (= the tick of the map) of each map that came in
    assert res["v2v_bytes_bridge"] == res["v2v_bytes_ego"] == sum(r[3] for r in ego["received"])
    assert sorted(set(received)) == received and ego["rejected"] == {}  # one map a tick at most, in order
    assert set(received) == active_after(res["decisions"], ticks)  # exactly the ticks after an ACTIVE decision
    if expect == "none":
        assert res["v2v_bytes_bridge"] == 0
    elif expect == "every":
        assert set(received) == set(range(MAP_EVERY, ticks, MAP_EVERY))  # every map tick after the first decision
    else:
        assert 0 < len(received) < len(range(MAP_EVERY, ticks, MAP_EVERY))


@pytest.mark.parametrize("mode, expect", [("driver", "none"), ("probe-always", "every"), ("probe-schedule", "some")])
def test_metering_with_a_scheduled_listener(runs, mode, expect):
    check(*runs.get("t_junction", mode), expect)


@needs_planner
@pytest.mark.parametrize("mode, expect", [("cpwo", "none"), ("cpw", "every"), ("cpod", "some")])
def test_metering_with_the_planner(runs, mode, expect):
    res, ego = runs.get("t_junction", mode)
    check(res, ego, expect)
    if mode == "cpod":
        cpw, _ = runs.get("t_junction", "cpw")
        assert 0 < res["v2v_bytes_bridge"] < cpw["v2v_bytes_bridge"]
