"""Inbound datagram filter: what one end of the link accepts, and why it drops the rest.

Checks, in order (the first that fails names the drop reason, each counted):

1. ``source``: the sender's (address, port) must be exactly the configured peer.
2. the codec's checks (`hydroarm_msgs_py.udp_codec.decode`): ``short``, ``long``, ``magic``,
   ``checksum``, ``version``, ``type``, ``length``, ``non_finite``, ``out_of_range``.
3. ``type``: a valid message of the wrong direction (a command arriving at the host, ...).
4. ``sequence``: the sequence number must be newer (RFC 1982 order on uint32) than the last
   accepted one, and by no more than the sender could have sent since (16 + 10 per ms of the
   receiver's time, `MAX_DATAGRAM_RATE`); duplicates, replays, datagrams overtaken by a newer
   one and absurd jumps (+2^31 - 1) are dropped, and the baseline stays where it was.
5. ``stale``: the sender timestamp must be at most `max_age` old. With ``clock: relative`` the two
   clocks are not assumed synchronized: the offset (receive time - sender time) is learned as the
   minimum over the accepted datagrams of the last `clock_window` seconds, so the age of a datagram
   is its delay in excess of the smallest recent delay. With ``clock: synchronized`` (PTP/NTP on
   both ends, sender stamps in CLOCK_REALTIME) the age is simply receive time - sender time, and a
   stamp more than `max_age` in the future is stale too.

Replay rule (docs/hardware_bridge.md, "Replay after silence"): the last accepted sequence, sender
stamp and clock offset are never forgotten. After `resync_after` seconds without an accepted
datagram, a datagram continues the old session only if its sequence is newer (within the rate
bound) AND its sender stamp is newer than the last accepted one AND it is fresh by the remembered
clock offset. Anything else is a new session, accepted only by a fresh handshake: the
`handshake` check given to the filter (the host: the state acknowledges a command this host sent
after the silence began; the default: the stamp is fresh by the remembered clock offset, which
admits a sender restarted on the same clock). A captured datagram re-sent after any length of
silence is older by sequence and acknowledges an old command: it is dropped.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from hydroarm_link.config import LinkConfig
from hydroarm_link.errors import LinkArgumentError
from hydroarm_msgs_py.udp_codec import (
    DECODE_REASONS,
    SEQUENCE_MODULO,
    DecodeError,
    Message,
    MessageType,
    decode,
    sequence_newer,
)

# "implausible": accepted by the filter, refused by the safety envelope (bridge.core)
DROP_REASONS: tuple[str, ...] = ("source", *DECODE_REASONS, "sequence", "stale", "implausible")
NS = 1_000_000_000
# A sender cannot have sent more datagrams than this per second of the receiver's time (the
# target sends 100 per second; 10 kHz leaves two orders of magnitude), plus a slack of 16.
MAX_DATAGRAM_RATE = 10_000
SEQUENCE_SLACK = 16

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
            raise LinkArgumentError(f"window_ns = {window_ns}: expected > 0")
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

    def __init__(self, link: LinkConfig, accept: frozenset[MessageType],
                 handshake: Callable[[Message, int], bool] | None = None) -> None:
        """`handshake(message, now_ns)`: may this datagram start a new session after a silence
        (module docstring)? None: only when it is fresh by the remembered clock offset."""
        if not accept:
            raise LinkArgumentError("accept: expected at least one message type")
        self._handshake = handshake
        self._peer: Address = link.peer
        self._accept = accept
        self._max_age = int(link.max_age * NS)
        self._synchronized = link.clock == "synchronized"
        self._resync = int(link.resync_after * NS)
        self._clock = ClockOffset(int(link.clock_window * NS))
        self._last_sequence: int | None = None
        self._last_stamp: int | None = None  # sender stamp of the last accepted datagram
        self._last_offset: int | None = None  # remembered clock offset (relative clocks)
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

    def _age(self, sent_ns: int, now_ns: int) -> int:
        if self._synchronized:
            return now_ns - sent_ns
        base = self._clock.offset(now_ns)
        if base is None:
            base = self._last_offset  # the window is empty after a silence: remembered offset
        return 0 if base is None else (now_ns - sent_ns) - base

    def _fresh(self, age: int) -> bool:
        return age <= self._max_age and not (self._synchronized and age < -self._max_age)

    def _continues(self, msg: Message, now_ns: int) -> str:
        """"" when `msg` continues the accepted session, else why not (the drop detail)."""
        assert self._last_sequence is not None and self.last_accepted_ns is not None
        if not sequence_newer(msg.sequence, self._last_sequence):
            return f"sequence {msg.sequence} not newer than {self._last_sequence}"
        gap = (msg.sequence - self._last_sequence) % SEQUENCE_MODULO
        elapsed = max(now_ns - self.last_accepted_ns, 0)
        bound = SEQUENCE_SLACK + elapsed * MAX_DATAGRAM_RATE // NS
        if gap > bound:
            return (f"sequence {msg.sequence} jumps {gap} past {self._last_sequence}; at most "
                    f"{bound} datagrams fit in {elapsed / 1e6:.1f} ms")
        if elapsed > self._resync:
            assert self._last_stamp is not None
            if msg.stamp_ns <= self._last_stamp:
                return (f"after {elapsed / 1e9:.3f} s of silence: sender stamp "
                        f"{msg.stamp_ns} not newer than the last accepted {self._last_stamp}")
            if not self._fresh(self._age(msg.stamp_ns, now_ns)):
                return (f"after {elapsed / 1e9:.3f} s of silence: sender stamp "
                        f"{msg.stamp_ns} is old by the remembered clock offset")
        return ""

    def _new_session(self, msg: Message, now_ns: int) -> bool:
        """A fresh handshake after a silence (module docstring)."""
        assert self.last_accepted_ns is not None
        if now_ns - self.last_accepted_ns <= self._resync:
            return False
        if self._handshake is not None:
            return self._handshake(msg, now_ns)
        return self._fresh(self._age(msg.stamp_ns, now_ns))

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
        if self._last_sequence is not None:
            why = self._continues(msg, now_ns)
            if why:
                if not self._new_session(msg, now_ns):
                    reason = "stale" if "stamp" in why else "sequence"
                    return self._drop(reason, src, now_ns, why)
                self._clock.reset()  # a new session: a new clock, learned afresh
                self._last_offset = None
                self.resyncs += 1
        age = self._age(msg.stamp_ns, now_ns)
        if not self._fresh(age):
            return self._drop("stale", src, now_ns, f"age {age / 1e6:.3f} ms beyond "
                                                      f"{self._max_age / 1e6:.3f} ms")
        self._last_sequence = msg.sequence
        self._last_stamp = msg.stamp_ns
        if not self._synchronized:
            self._clock.add(msg.stamp_ns, now_ns)
            self._last_offset = self._clock.offset(now_ns)
        self.last_accepted_ns = now_ns
        self.accepted += 1
        return Accepted(msg, src, now_ns, age)
