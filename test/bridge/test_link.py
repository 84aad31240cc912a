"""InboundFilter: only the peer's fresh, in-order, well-formed datagrams pass; drops counted."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.bridge import DROP_REASONS, Accepted, ClockOffset, Dropped, InboundFilter
from hydroarm_msgs_py import udp_codec as c
from test.bridge.conftest import LOOPBACK, link

MS = 1_000_000
PEER = (LOOPBACK, 25000)


def _state(seq: int, stamp: int) -> bytes:
    return c.encode(c.TargetState(seq, stamp, (0.0,) * 7, (0.0,) * 7, 1.2e7, 1e-4, 0.0, 1.2e7,
                                  4.4e-4,
                                  ((1e6, 1e6),) * 7, c.TargetStatus.ENABLED, 0))


def _filter(**changes: object) -> InboundFilter:
    return InboundFilter(link(PEER[1], **changes), frozenset({c.MessageType.STATE}))


def test_only_the_configured_peer_address_and_port_are_accepted() -> None:
    f = _filter()
    data = _state(1, 0)
    assert isinstance(f.filter(data, (LOOPBACK, 25001), 0), Dropped)
    assert isinstance(f.filter(data, ("127.0.0.2", 25000), 0), Dropped)
    assert f.counters.snapshot()["source"] == 2
    assert isinstance(f.filter(data, PEER, 0), Accepted)
    assert f.accepted == 1


def test_every_codec_reason_is_a_counted_drop() -> None:
    f = _filter()
    good = _state(1, 0)
    bad = bytearray(good)
    bad[40] ^= 1
    cases = {
        "short": good[:30], "long": good + b"x", "magic": b"XXXX" + good[4:],
        "checksum": bytes(bad),
    }
    for reason, data in cases.items():
        r = f.filter(data, PEER, 0)
        assert isinstance(r, Dropped) and r.reason == reason
    # a well-formed command arriving at the host end is of the wrong direction
    r = f.filter(c.encode(c.ValveCommand.null(2, 0)), PEER, 0)
    assert isinstance(r, Dropped) and r.reason == "type"
    counts = f.counters.snapshot()
    assert set(counts) == set(DROP_REASONS)
    assert all(counts[k] == 1 for k in (*cases, "type"))
    assert f.counters.total == 5 and f.accepted == 0


def test_duplicates_replays_and_overtaken_datagrams_are_dropped() -> None:
    f = _filter()
    t = 0
    for seq in (10, 11, 12):
        assert isinstance(f.filter(_state(seq, t), PEER, t), Accepted)
        t += MS
    for seq in (12, 11, 3, 10):  # duplicate, reordered, replayed
        r = f.filter(_state(seq, t), PEER, t)
        assert isinstance(r, Dropped) and r.reason == "sequence"
    assert isinstance(f.filter(_state(14, t), PEER, t), Accepted)  # gaps (losses) are fine
    assert f.counters.snapshot()["sequence"] == 4


def test_sequence_wraps_at_2_to_the_32() -> None:
    f = _filter()
    assert isinstance(f.filter(_state(2**32 - 1, 0), PEER, 0), Accepted)
    assert isinstance(f.filter(_state(0, MS), PEER, MS), Accepted)
    assert isinstance(f.filter(_state(2**32 - 1, 2 * MS), PEER, 2 * MS), Dropped)


def test_stale_timestamps_are_dropped_with_unsynchronized_clocks() -> None:
    # The target's clock is 5 s behind ours and the link takes 1 ms: only the excess delay counts.
    f = _filter(max_age=0.05)
    offset = 5_000 * MS
    for k in range(20):
        now = k * 10 * MS + offset + MS
        assert isinstance(f.filter(_state(k, k * 10 * MS), PEER, now), Accepted)
    sent = 20 * 10 * MS
    r = f.filter(_state(20, sent), PEER, sent + offset + MS + 49 * MS)  # 49 ms late: fresh
    assert isinstance(r, Accepted) and r.age_ns == 49 * MS
    sent = 21 * 10 * MS
    r = f.filter(_state(21, sent), PEER, sent + offset + MS + 51 * MS)  # 51 ms late: stale
    assert isinstance(r, Dropped) and r.reason == "stale"
    assert f.counters.snapshot()["stale"] == 1


def test_synchronized_clocks_drop_old_and_future_stamps() -> None:
    f = _filter(clock="synchronized", max_age=0.05)
    now = 10**18
    assert isinstance(f.filter(_state(1, now - 10 * MS), PEER, now), Accepted)
    assert f.filter(_state(2, now - 60 * MS), PEER, now).reason == "stale"  # type: ignore[union-attr]
    assert f.filter(_state(3, now + 60 * MS), PEER, now).reason == "stale"  # type: ignore[union-attr]


def test_a_restarted_peer_needs_a_fresh_handshake_after_the_resync_silence() -> None:
    # Restarted: sequence back at 0 and a new clock. Inside the resync time it is a replay;
    # after it, a new session needs the handshake (the bridge's: it acks a fresh command).
    acks: set[int] = set()
    f = InboundFilter(link(PEER[1], resync_after=1.0), frozenset({c.MessageType.STATE}),
                      handshake=lambda msg, now: msg.sequence in acks)
    assert isinstance(f.filter(_state(5000, 0), PEER, 0), Accepted)
    assert f.filter(_state(0, 0), PEER, 500 * MS).reason == "sequence"  # type: ignore[union-attr]
    assert f.filter(_state(1, 7 * MS), PEER, 1_100 * MS).reason == "sequence"  # type: ignore[union-attr]
    acks.add(2)
    r = f.filter(_state(2, 17 * MS), PEER, 1_110 * MS)
    assert isinstance(r, Accepted) and f.resyncs == 1
    assert isinstance(f.filter(_state(3, 27 * MS), PEER, 1_120 * MS), Accepted)


def test_without_a_handshake_a_restart_on_the_same_clock_is_accepted_a_new_clock_is_not() -> None:
    f = _filter(resync_after=1.0, max_age=0.05)
    offset = 3_000 * MS  # the sender's clock is 3 s behind ours
    for k in range(10):
        assert isinstance(f.filter(_state(9000 + k, k * 10 * MS), PEER, offset + k * 10 * MS),
                          Accepted)
    # 5 s later the sender restarted at sequence 0 on a new clock (stamps near 0): stale
    now = offset + 5_000 * MS
    assert isinstance(f.filter(_state(0, 7 * MS), PEER, now), Dropped)
    # ... on the same clock (a host process restarted): fresh by the remembered offset
    r = f.filter(_state(1, now - offset), PEER, now)
    assert isinstance(r, Accepted) and f.resyncs == 1


def test_captured_datagrams_are_dropped_after_any_length_of_silence() -> None:
    for silence_s in (0.5, 1.5, 30.0, 3600.0 * 24):
        f = _filter(resync_after=1.0, max_age=0.05)
        captured = [_state(100 + k, k * 10 * MS) for k in range(50)]
        for k, data in enumerate(captured):
            assert isinstance(f.filter(data, PEER, k * 10 * MS + MS), Accepted)
        for k in range(50, 60):  # the live stream goes on
            assert isinstance(f.filter(_state(100 + k, k * 10 * MS), PEER, k * 10 * MS + MS),
                              Accepted)
        now = 600 * MS + int(silence_s * 1e9)
        for k, data in enumerate(captured):
            r = f.filter(data, PEER, now + k * 10 * MS)
            assert isinstance(r, Dropped), (silence_s, k)
        assert f.accepted == 60 and f.resyncs == 0


def test_an_absurd_sequence_jump_is_dropped_and_the_stream_goes_on() -> None:
    f = _filter()
    for k in range(10):
        assert isinstance(f.filter(_state(1000 + k, k * 10 * MS), PEER, k * 10 * MS), Accepted)
    r = f.filter(_state((1009 + 2**31 - 1) % 2**32, 95 * MS), PEER, 95 * MS)
    assert isinstance(r, Dropped) and r.reason == "sequence"
    for k in range(10, 20):  # not a single real datagram lost
        assert isinstance(f.filter(_state(1000 + k, k * 10 * MS), PEER, k * 10 * MS), Accepted)
    # a gap the sender could have sent (losses) is fine: 10 s of silence, 1000 datagrams on
    now = 19 * 10 * MS + 10_000 * MS
    assert isinstance(f.filter(_state(2019, now), PEER, now), Accepted)


def test_clock_offset_is_the_windowed_minimum_delay() -> None:
    rng = np.random.default_rng(3)
    window = 200 * MS
    est = ClockOffset(window)
    samples = []
    for k in range(2000):
        recv = k * MS
        off = int(rng.integers(0, 50 * MS))
        est.add(recv - off, recv)
        samples.append((recv, off))
        inside = [o for t, o in samples if t >= recv - window]
        assert est.offset(recv) == min(inside)
    assert est.offset(10**12) is None  # everything expired


@pytest.mark.parametrize("seed", range(3))
def test_random_streams_accept_exactly_the_fresh_in_order_peer_datagrams(seed: int) -> None:
    """Property: over a random mix of good, duplicated, reordered, foreign and garbage datagrams,
    the accepted ones are exactly those an independent model of the rules accepts."""
    rng = np.random.default_rng(seed)
    f = _filter(max_age=0.03, clock_window=100.0)
    last = None
    fresh_seen = False  # a datagram with the true (smallest) delay accepted: the clock is known
    expected_accept = 0
    t = 0
    seq = 0
    for _ in range(1500):
        t += int(rng.integers(1, 5)) * MS
        kind = rng.choice(["good", "old", "foreign", "garbage", "late"],
                          p=[0.6, 0.15, 0.1, 0.1, 0.05])
        if kind == "good":
            seq += 1
            data, src, ok = _state(seq, t), PEER, True
        elif kind == "old":
            s = seq - int(rng.integers(0, 5))
            data, src = _state(s % 2**32, t), PEER
            ok = last is None or c.sequence_newer(s % 2**32, last)
        elif kind == "foreign":
            seq += 1
            data, src, ok = _state(seq, t), (LOOPBACK, int(rng.integers(1024, 25000))), False
        elif kind == "garbage":
            data, src, ok = rng.bytes(int(rng.integers(0, 400))), PEER, False
        else:  # delayed 40 ms > max_age 30 ms
            seq += 1
            # stale once the offset is known; the very first datagram can only set the baseline
            data, src, ok = _state(seq, t - 40 * MS), PEER, not fresh_seen
        r = f.filter(data, src, t)
        assert isinstance(r, Accepted) == ok, (kind, r)
        if ok:
            last = c.decode(data).sequence
            expected_accept += 1
            fresh_seen = fresh_seen or kind != "late"
    assert f.accepted == expected_accept
    assert f.counters.total == 1500 - expected_accept
