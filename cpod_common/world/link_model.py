"""The V2V radio link as the bridge emulates it, on ticks: range, loss, delay, bandwidth, and byte counts.

One :class:`Link` is one directed link ``src → dst``. Each tick the bridge offers it the source's map of the
tick (with the sender–receiver distance), then takes what the link delivers at that tick. Everything is
counted in ticks of the world's clock, so a lockstep run is deterministic:

- **range**: a map sent farther than ``range_m`` is not delivered;
- **loss**: each map in range is lost with probability ``loss``, one draw per map from the link's own seeded
  generator (:func:`link_rng`);
- **delay**: a map offered at tick k is due at tick ``k + ceil(delay / dt)``;
- **bandwidth**: a token bucket refilled with ``bandwidth · dt`` bytes a tick; a due map waits until the bucket
  holds its size (the bucket never holds more than one tick's refill, or the size of the map at the head of
  the queue, so an idle link earns no burst). At the paper's 6 Mbit/s and 0.1 s ticks that is 75 kB a tick:
  a map of a few hundred bytes always goes in its own tick, as in the in-process Simulation.

The defaults (zero loss and delay) deliver every map in range in the tick it was sent.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from .scenarios import LinkSpec

LINK_STREAM = 3  # a link's generator is default_rng([seed, LINK_STREAM, i_src, i_dst]); the world uses 1, the planner 2
MAX_QUEUE = 8  # maps waiting on one link; beyond this the oldest is dropped (a V2V receiver wants the newest)


def link_rng(seed: int, src_index: int, dst_index: int) -> np.random.Generator:
    return np.random.default_rng([seed, LINK_STREAM, src_index, dst_index])


def services_only(spec: LinkSpec) -> str | None:
    """Why a link needs the services' bridge, or None: the in-process Simulation is the paper's perfect link
    (range only), so a lossy or late link run in-process would silently be a perfect one."""
    parts = ([f"loss {spec.loss:g}"] if spec.loss > 0 else []) + ([f"delay {spec.delay_ms:g} ms"] if spec.delay_ms > 0 else [])
    return f"its V2V link has {' and '.join(parts)}, which only the services' bridge emulates" if parts else None


def delay_ticks(delay_ms: float, dt: float) -> int:
    """A propagation delay in whole ticks: ``ceil(delay / dt)`` (a hair of tolerance for 0.1-style floats)."""
    return max(0, math.ceil(delay_ms / 1000.0 / dt - 1e-9))


def bytes_per_tick(bandwidth_kbps: float, dt: float) -> float:
    return bandwidth_kbps * 1000.0 / 8.0 * dt


@dataclass
class Link:
    """One directed link; ``offer`` then ``deliver`` once per tick."""

    spec: LinkSpec
    dt: float  # [s]
    rng: np.random.Generator
    max_queue: int = MAX_QUEUE
    bytes_total: int = 0  # delivered [bytes]
    bytes_tick: int = 0  # delivered in the last ``deliver`` [bytes]
    messages: int = 0  # delivered
    lost: int = 0
    out_of_range: int = 0
    overflowed: int = 0
    discarded: int = 0  # queued when the link closed
    _queue: deque = field(default_factory=deque)  # (due tick, payload)
    _credit: float = 0.0  # [bytes]

    @property
    def delay_ticks(self) -> int:
        return delay_ticks(self.spec.delay_ms, self.dt)

    @property
    def dropped(self) -> int:
        return self.lost + self.out_of_range + self.overflowed + self.discarded

    @property
    def queued(self) -> int:
        return len(self._queue)

    def offer(self, tick: int, data: bytes, distance_m: float) -> str:
        """Hand the link one map sent at ``tick``; returns ``"queued"``, ``"out_of_range"`` or ``"lost"``."""
        if not distance_m <= self.spec.range_m:
            self.out_of_range += 1
            return "out_of_range"
        if self.spec.loss > 0.0 and self.rng.random() < self.spec.loss:
            self.lost += 1
            return "lost"
        self._queue.append((tick + self.delay_ticks, data))
        while len(self._queue) > self.max_queue:
            self._queue.popleft()
            self.overflowed += 1
        return "queued"

    def deliver(self, tick: int) -> list[bytes]:
        """The maps the link hands the receiver at ``tick``, oldest first; bytes are counted here."""
        budget = bytes_per_tick(self.spec.bandwidth_kbps, self.dt)
        head = len(self._queue[0][1]) if self._queue and self._queue[0][0] <= tick else 0
        self._credit = min(self._credit + budget, max(budget, head))
        out = []
        while self._queue and self._queue[0][0] <= tick and len(self._queue[0][1]) <= self._credit + 1e-9:
            _, data = self._queue.popleft()
            self._credit -= len(data)
            out.append(data)
        self.bytes_tick = sum(len(d) for d in out)
        self.bytes_total += self.bytes_tick
        self.messages += len(out)
        return out

    def close(self) -> None:
        """The receiver left: what is queued is discarded."""
        self.discarded += len(self._queue)
        self._queue.clear()
        self._credit = 0.0
