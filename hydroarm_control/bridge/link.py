"""Inbound datagram filter: what one end of the link accepts, and why it drops the rest.

Checks, in order (the first that fails names the drop reason, each counted):

1. ``source``: the sender's (address, port) must be exactly the configured peer.
2. the codec's checks (`hydroarm_msgs_py.udp_codec.decode`): ``short``, ``long``, ``magic``,
   ``checksum``, ``version``, ``type``, ``length``, ``non_finite``, ``out_of_range``.
3. ``type``: a valid message of the wrong direction (a command arriving at the host, ...).
4. ``sequence``: the sequence number must be newer (RFC 1982 order on uint32) than the last
   accepted one; duplicates, replays and datagrams overtaken by a newer one are dropped.
5. ``stale``: the sender timestamp must be at most `max_age` old. With ``clock: relative`` the two
   clocks are not assumed synchronized: the offset (receive time - sender time) is learned as the
   minimum over the accepted datagrams of the last `clock_window` seconds, so the age of a datagram
   is its delay in excess of the smallest recent delay. With ``clock: synchronized`` (PTP/NTP on
   both ends, sender stamps in CLOCK_REALTIME) the age is simply receive time - sender time, and a
   stamp more than `max_age` in the future is stale too.

After `resync_after` seconds without an accepted datagram the sequence baseline and the clock
offset are forgotten, so a restarted peer (sequence back at 0, new clock) is accepted again.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from hydroarm_control.bridge.config import LinkConfig
from hydroarm_msgs_py.udp_codec import (
    DECODE_REASONS,
    DecodeError,
    Message,
    MessageType,
    decode,
    sequence_newer,
)

DROP_REASONS: tuple[str, ...] = ("source", *DECODE_REASONS, "sequence", "stale")
NS = 1_000_000_000

Address = tuple[str, int]


@dataclass(frozen=True)
class Accepted:
    """A datagram that passed every check."""

    message: Message
    source: Address
    received_ns: int  # local receive time [ns]
    age_ns: int  # estimated age at reception [ns] (excess delay in relative clock mode)


@dataclass(frozen=True)
class Dropped:
    """A datagram that failed a check; `reason` is one of DROP_REASONS."""

    reason: str
    source: Address
    received_ns: int
    detail: str


class DropCounters:
    """Drops by reason (every reason of DROP_REASONS present, starting at 0)."""

    def __init__(self) -> None:
        self._counts: dict[str, int] = dict.fromkeys(DROP_REASONS, 0)

    def add(self, reason: str) -> None:
        if reason not in self._counts:
            raise KeyError(f"unknown drop reason {reason!r}; known: {', '.join(DROP_REASONS)}")
        self._counts[reason] += 1

    def snapshot(self) -> dict[str, int]:
        return dict(self._counts)

    @property
    def total(self) -> int:
        return sum(self._counts.values())


class ClockOffset:
    """Minimum of (receive time - sender time) over a sliding window of receive times.

    Monotonic deque: O(1) amortized per sample. `offset()` is None when the window is empty.
    """

    def __init__(self, window_ns: int) -> None:
        if window_ns <= 0:
            raise ValueError(f"window_ns = {window_ns}: expected > 0")
        self._window = window_ns
        self._samples: deque[tuple[int, int]] = deque()  # (received_ns, offset_ns), offsets rising

    def _expire(self, now_ns: int) -> None:
        while self._samples and self._samples[0][0] < now_ns - self._window:
            self._samples.popleft()

    def offset(self, now_ns: int) -> int | None:
        self._expire(now_ns)
        return self._samples[0][1] if self._samples else None

    def add(self, sent_ns: int, received_ns: int) -> None:
        off = received_ns - sent_ns
        while self._samples and self._samples[-1][1] >= off:
            self._samples.pop()
        self._samples.append((received_ns, off))
        self._expire(received_ns)

    def reset(self) -> None:
        self._samples.clear()


class InboundFilter:
    """Accepts datagrams of `accept` types from the configured peer only; counts every drop."""

    def __init__(self, link: LinkConfig, accept: frozenset[MessageType]) -> None:
        if not accept:
            raise ValueError("accept: expected at least one message type")
        self._peer: Address = link.peer
        self._accept = accept
        self._max_age = int(link.max_age * NS)
        self._synchronized = link.clock == "synchronized"
        self._resync = int(link.resync_after * NS)
        self._clock = ClockOffset(int(link.clock_window * NS))
        self._last_sequence: int | None = None
        self.last_accepted_ns: int | None = None
        self.counters = DropCounters()
        self.accepted = 0
        self.resyncs = 0

    @property
    def peer(self) -> Address:
        return self._peer

    def _drop(self, reason: str, source: Address, now_ns: int, detail: str) -> Dropped:
        self.counters.add(reason)
        return Dropped(reason, source, now_ns, detail)

    def _maybe_resync(self, now_ns: int) -> None:
        if self.last_accepted_ns is None:
            return
        if now_ns - self.last_accepted_ns > self._resync and self._last_sequence is not None:
            self._last_sequence = None
            self._clock.reset()
            self.resyncs += 1

    def _age(self, sent_ns: int, now_ns: int) -> int:
        if self._synchronized:
            return now_ns - sent_ns
        base = self._clock.offset(now_ns)
        return 0 if base is None else (now_ns - sent_ns) - base

    def filter(self, data: bytes, source: Address, now_ns: int) -> Accepted | Dropped:
        """Check one datagram received at local time `now_ns` [ns] from `source`."""
        src = (str(source[0]), int(source[1]))
        if src != self._peer:
            return self._drop("source", src, now_ns, f"from {src[0]}:{src[1]}, expected "
                                                       f"{self._peer[0]}:{self._peer[1]}")
        try:
            msg = decode(data)
        except DecodeError as err:
            return self._drop(err.reason, src, now_ns, str(err))
        if msg.msg_type not in self._accept:
            return self._drop("type", src, now_ns, f"{msg.msg_type.name} is not accepted here")
        self._maybe_resync(now_ns)
        if self._last_sequence is not None and not sequence_newer(msg.sequence,
                                                                  self._last_sequence):
            return self._drop("sequence", src, now_ns, f"sequence {msg.sequence} not newer than "
                                                         f"{self._last_sequence}")
        age = self._age(msg.stamp_ns, now_ns)
        if age > self._max_age or (self._synchronized and age < -self._max_age):
            return self._drop("stale", src, now_ns, f"age {age / 1e6:.3f} ms beyond "
                                                      f"{self._max_age / 1e6:.3f} ms")
        self._last_sequence = msg.sequence
        if not self._synchronized:
            self._clock.add(msg.stamp_ns, now_ns)
        self.last_accepted_ns = now_ns
        self.accepted += 1
        return Accepted(msg, src, now_ns, age)
