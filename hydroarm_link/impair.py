"""A seeded lossy network: drop, corrupt, duplicate, delay (+ jitter) and reorder datagrams.

Used by `fake_target` on the states it sends and the commands it receives, so the bridge's checks
and the control loop can be exercised under a bad network, reproducibly (same seed, same faults).
Per datagram, in this order: lost with probability `drop`; one byte XOR-ed with a random non-zero
value with probability `corrupt`; sent twice with probability `duplicate`; each copy released
after `delay + U(0, jitter)` but never before the datagram sent ahead of it (jitter on one network
path varies the delay, it does not reorder); with probability `reorder` held back and released
just after the next datagram (the explicit reordering fault).
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hydroarm_link.config import ImpairmentConfig

Deliver = Callable[[bytes, Any], object]


@dataclass
class ImpairmentCounts:
    """What the channel did (mutable tally)."""

    submitted: int = 0
    dropped: int = 0
    corrupted: int = 0
    duplicated: int = 0
    reordered: int = 0
    delivered: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(order=True)
class _Pending:
    release: float
    order: int
    data: bytes = field(compare=False)
    meta: Any = field(compare=False)


class ImpairedSender:
    """Schedules datagrams through the impairments; `flush(now)` delivers those that are due."""

    def __init__(self, deliver: Deliver, config: ImpairmentConfig,
                 rng: np.random.Generator) -> None:
        self._deliver = deliver
        self.config = config
        self._rng = rng
        self._queue: list[_Pending] = []
        self._order = itertools.count()
        self._held: _Pending | None = None
        self._last_release = -float("inf")
        self.counts = ImpairmentCounts()

    def _corrupt(self, data: bytes) -> bytes:
        buf = bytearray(data)
        pos = int(self._rng.integers(0, len(buf)))
        buf[pos] ^= int(self._rng.integers(1, 256))
        return bytes(buf)

    def submit(self, data: bytes, now: float, meta: Any = None) -> None:
        """Hand one datagram to the network at time `now` [s]."""
        c, rng = self.config, self._rng
        self.counts.submitted += 1
        if not c.active:
            self._deliver(data, meta)
            self.counts.delivered += 1
            return
        if c.drop and rng.random() < c.drop:
            self.counts.dropped += 1
            return
        if c.corrupt and rng.random() < c.corrupt and data:
            data = self._corrupt(data)
            self.counts.corrupted += 1
        copies = 1
        if c.duplicate and rng.random() < c.duplicate:
            copies = 2
            self.counts.duplicated += 1
        hold = bool(c.reorder) and rng.random() < c.reorder
        items = []
        for _ in range(copies):
            jitter = rng.uniform(0.0, c.jitter) if c.jitter else 0.0
            release = max(now + c.delay + jitter, self._last_release)  # first in, first out
            self._last_release = release
            items.append(_Pending(release, next(self._order), data, meta))
        if self._held is not None:  # release the held one just behind this datagram
            last = max(p.release for p in items)
            held = self._held
            self._held = None
            heapq.heappush(self._queue, _Pending(max(held.release, last), next(self._order),
                                                 held.data, held.meta))
        if hold:
            self.counts.reordered += 1
            self._held = items.pop(0)
        for p in items:
            heapq.heappush(self._queue, p)

    def flush(self, now: float) -> int:
        """Deliver every datagram due at `now` [s]; returns how many."""
        n = 0
        while self._queue and self._queue[0].release <= now:
            p = heapq.heappop(self._queue)
            self._deliver(p.data, p.meta)
            n += 1
        self.counts.delivered += n
        return n

    def next_release(self) -> float | None:
        return self._queue[0].release if self._queue else None

    @property
    def pending(self) -> int:
        return len(self._queue) + (self._held is not None)
