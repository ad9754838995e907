"""The bridge's link model on its own: range, seeded loss, delay in ticks, bandwidth, byte counts."""

import pytest

from cpod_common.world.link_model import Link, bytes_per_tick, delay_ticks, link_rng
from cpod_common.world.scenarios import LinkSpec

DT = 0.1


def link(**kw) -> Link:
    return Link(LinkSpec(**kw), DT, link_rng(7, 0, 1))


def test_default_link_delivers_every_map_in_its_own_tick_and_counts_its_bytes():
    ln = link()
    for k in range(20):
        assert ln.offer(k, bytes(600 + k), distance_m=50.0) == "queued"
        assert ln.deliver(k) == [bytes(600 + k)]
        assert ln.bytes_tick == 600 + k
    assert ln.messages == 20 and ln.bytes_total == sum(600 + k for k in range(20)) and ln.dropped == 0


def test_range_cut_off():
    ln = link(range_m=100.0)
    assert ln.offer(0, b"x" * 10, 100.0) == "queued"
    assert ln.offer(1, b"x" * 10, 100.01) == "out_of_range"
    assert ln.deliver(1) == [b"x" * 10]
    assert ln.out_of_range == 1 and ln.dropped == 1 and ln.bytes_total == 10


def test_loss_rate_is_seeded_and_close_to_the_spec():
    def lost_pattern(seed):
        ln = Link(LinkSpec(loss=0.3), DT, link_rng(seed, 1, 0))
        return [ln.offer(k, b"m", 1.0) for k in range(4000)]

    a, b = lost_pattern(3), lost_pattern(3)
    assert a == b  # the same seed, the same maps lost
    assert a != lost_pattern(4)
    assert a.count("lost") / len(a) == pytest.approx(0.3, abs=0.03)


@pytest.mark.parametrize("delay_ms, ticks", [(0, 0), (1, 1), (100, 1), (100.01, 2), (250, 3), (300, 3)])
def test_delay_in_ticks_is_ceil_of_delay_over_dt(delay_ms, ticks):
    assert delay_ticks(delay_ms, DT) == ticks
    ln = link(delay_ms=delay_ms)
    ln.offer(10, b"abc", 1.0)
    for k in range(10, 10 + ticks):
        assert ln.deliver(k) == []
    assert ln.deliver(10 + ticks) == [b"abc"]


def test_bandwidth_holds_a_map_until_the_bucket_has_its_size():
    ln = link(bandwidth_kbps=8.0)  # 1000 B/s: 100 B a tick
    assert bytes_per_tick(8.0, DT) == pytest.approx(100.0)
    ln.offer(0, b"x" * 250, 1.0)  # needs 2.5 ticks of refill
    assert [len(ln.deliver(k)) for k in range(4)] == [0, 0, 1, 0]
    assert ln.bytes_total == 250


def test_an_idle_link_earns_no_burst():
    ln = link(bandwidth_kbps=8.0)
    for k in range(50):
        ln.deliver(k)
    ln.offer(50, b"a" * 60, 1.0)
    ln.offer(50, b"b" * 60, 1.0)
    assert ln.deliver(50) == [b"a" * 60]  # 100 B of credit, not 5000
    assert ln.deliver(51) == [b"b" * 60]


def test_a_full_queue_drops_the_oldest_and_closing_discards_the_rest():
    ln = Link(LinkSpec(delay_ms=1000.0), DT, link_rng(0, 0, 1), max_queue=3)
    for k in range(5):
        ln.offer(k, bytes([k]), 1.0)
    assert ln.overflowed == 2 and ln.queued == 3
    ln.close()
    assert ln.discarded == 3 and ln.dropped == 5 and ln.deliver(100) == []
