"""The datagram format of hydroarm_msgs_py.udp_codec, checked against the byte table written out
here with `struct` and `zlib` (docs/hardware_bridge.md), not against the codec's own output."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest

from hydroarm_msgs_py import udp_codec as c

HEADER = "<4sBBHIq"


def _state(rng: np.random.Generator | None = None, seq: int = 7,
           stamp: int = 123) -> c.TargetState:
    if rng is None:
        vals = np.arange(1.0, 34.0) * 0.1  # every field distinct
    else:
        vals = rng.normal(size=33) * rng.choice([1e-6, 1.0, 1e7], size=33)
    return c.TargetState(
        sequence=seq, stamp_ns=stamp, positions=tuple(vals[0:7]), velocities=tuple(vals[7:14]),
        supply_pressure=float(vals[14]), pump_flow=float(vals[15]), relief_flow=float(vals[16]),
        pressure_setpoint=float(vals[17]), q_max=float(vals[18]),
        chamber_pressures=tuple((float(vals[19 + 2 * i]), float(vals[20 + 2 * i]))
                                for i in range(7)),
        status=c.TargetStatus.ENABLED | c.TargetStatus.SETPOINT_MODE, ack_sequence=99)


def _messages() -> list[c.Message]:
    return [
        c.ValveCommand(1, -5, (0.1, -0.2, 0.3, -0.4, 0.5, -1.0, 1.0)),
        c.Setpoint(2, 10**18, tuple(0.01 * i for i in range(7)),
                   tuple(-0.1 * i for i in range(7))),
        _state(),
    ]


def test_layout_matches_the_documented_byte_table() -> None:
    cmd = c.ValveCommand(0x01020304, -42, (0.1, -0.2, 0.3, -0.4, 0.5, -1.0, 1.0))
    body = struct.pack(HEADER, b"HYDA", 1, 1, 56, 0x01020304, -42) + struct.pack(
        "<7d", *cmd.valves)
    assert c.encode(cmd) == body + struct.pack("<I", zlib.crc32(body))
    sp = c.Setpoint(5, 6, tuple(range(7)), tuple(range(10, 17)))
    body = struct.pack(HEADER, b"HYDA", 1, 2, 112, 5, 6) + struct.pack(
        "<14d", *range(7), *range(10, 17))
    assert c.encode(sp) == body + struct.pack("<I", zlib.crc32(body))
    st = _state()
    floats = [*st.positions, *st.velocities, st.supply_pressure, st.pump_flow, st.relief_flow,
              st.pressure_setpoint, st.q_max, *[v for p in st.chamber_pressures for v in p]]
    body = struct.pack(HEADER, b"HYDA", 1, 3, 272, 7, 123) + struct.pack(
        "<33dII", *floats, 1 | 32, 99)
    assert c.encode(st) == body + struct.pack("<I", zlib.crc32(body))
    assert len(c.encode(st)) == 20 + 272 + 4


def test_round_trip_keeps_every_field() -> None:
    for msg in _messages():
        back = c.decode(c.encode(msg))
        assert type(back) is type(msg)
        for name in msg.__dataclass_fields__:
            assert getattr(back, name) == getattr(msg, name), name
    st = c.decode(c.encode(_state()))
    assert isinstance(st, c.TargetState)
    assert st.chamber_pressures[3] == (pytest.approx(2.6), pytest.approx(2.7))
    assert (st.pressure_setpoint, st.q_max) == (pytest.approx(1.8), pytest.approx(1.9))
    assert st.status == c.TargetStatus.ENABLED | c.TargetStatus.SETPOINT_MODE


def test_round_trip_over_random_payloads_is_exact() -> None:
    rng = np.random.default_rng(20210111)
    for _ in range(1200):
        kind = rng.integers(0, 3)
        seq = int(rng.integers(0, 2**32))
        stamp = int(rng.integers(-2**63, 2**63 - 1, dtype=np.int64))
        if kind == 0:
            msg: c.Message = c.ValveCommand(seq, stamp, tuple(rng.uniform(-1, 1, 7)))
        elif kind == 1:
            msg = c.Setpoint(seq, stamp, tuple(rng.normal(size=7)), tuple(rng.normal(size=7)))
        else:
            msg = _state(rng, seq, stamp)
        data = c.encode(msg)
        assert c.decode(data) == msg
        assert c.checksum_ok(data)
        # and a random single-byte corruption never decodes
        bad = bytearray(data)
        bad[int(rng.integers(0, len(bad)))] ^= int(rng.integers(1, 256))
        with pytest.raises(c.DecodeError):
            c.decode(bytes(bad))


@pytest.mark.parametrize("index", range(3))
def test_a_corrupted_byte_anywhere_fails_the_crc(index: int) -> None:
    data = c.encode(_messages()[index])
    for pos in range(len(data)):
        for flip in (0x01, 0x80, 0xFF):
            bad = bytearray(data)
            bad[pos] ^= flip
            assert not c.checksum_ok(bytes(bad)), (pos, flip)
            expected = c.BadMagic if pos < 4 else c.BadChecksum
            with pytest.raises(expected):
                c.decode(bytes(bad))


def test_truncated_and_extended_datagrams_are_short_or_long() -> None:
    for msg in _messages():
        data = c.encode(msg)
        for n in range(len(data)):
            with pytest.raises(c.ShortDatagram if n < c.MIN_DATAGRAM_SIZE else c.DecodeError):
                c.decode(data[:n])
        with pytest.raises(c.LongDatagram if len(data) == c.MAX_DATAGRAM_SIZE else c.DecodeError):
            c.decode(data + b"\0")


def test_a_truncated_or_padded_state_within_the_size_bounds_is_a_length_drop() -> None:
    # docs/hardware_bridge.md: `short` < 80 bytes, `long` > 296, `length` when the datagram's
    # size disagrees with its type (issue 12: a truncated state was counted as `short`).
    state = next(m for m in _messages() if isinstance(m, c.TargetState))
    data = c.encode(state)
    for n in range(c.MIN_DATAGRAM_SIZE, len(data)):
        body = data[:n - 4]
        sealed = body + struct.pack("<I", zlib.crc32(body))
        with pytest.raises(c.BadPayloadLength):
            c.decode(sealed)
    valve = c.encode(c.ValveCommand.null(1, 2))
    body = valve[:-4] + b"\0" * 8
    with pytest.raises(c.BadPayloadLength):
        c.decode(body + struct.pack("<I", zlib.crc32(body)))


def _resealed(data: bytes, **patch: int) -> bytes:
    """Patch header fields and recompute the CRC (a well-formed datagram of another kind)."""
    magic, ver, typ, length, seq, stamp = struct.unpack_from(HEADER, data)
    fields = dict(magic=magic, ver=ver, typ=typ, length=length, seq=seq, stamp=stamp)
    fields.update(patch)
    body = struct.pack(HEADER, fields["magic"], fields["ver"], fields["typ"], fields["length"],
                       fields["seq"], fields["stamp"]) + data[20:-4]
    return body + struct.pack("<I", zlib.crc32(body))


def test_each_header_fault_has_its_own_reason() -> None:
    data = c.encode(_messages()[0])
    with pytest.raises(c.BadMagic):
        c.decode(_resealed(data, magic=b"HYDB"))
    with pytest.raises(c.BadVersion):
        c.decode(_resealed(data, ver=2))
    with pytest.raises(c.UnknownMessageType):
        c.decode(_resealed(data, typ=9))
    with pytest.raises(c.BadPayloadLength):
        c.decode(_resealed(data, length=55))
    # a valid header of a longer type on a valve-sized datagram: the size disagrees
    with pytest.raises(c.BadPayloadLength):
        c.decode(_resealed(data, typ=2))
    reasons = {e.reason for e in c.DECODE_ERRORS}
    assert reasons == {"short", "long", "magic", "checksum", "version", "type", "length",
                       "non_finite", "out_of_range"}


def _valve_datagram(values: list[float]) -> bytes:
    body = struct.pack(HEADER, b"HYDA", 1, 1, 56, 1, 2) + struct.pack("<7d", *values)
    return body + struct.pack("<I", zlib.crc32(body))


def test_non_finite_and_out_of_range_values_never_decode_or_encode() -> None:
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(c.NonFiniteValue):
            c.decode(_valve_datagram([0.0] * 6 + [bad]))
        with pytest.raises(c.EncodeError):
            c.ValveCommand(0, 0, (0.0,) * 6 + (bad,))
        with pytest.raises(c.EncodeError):
            c.Setpoint(0, 0, (bad,) + (0.0,) * 6, (0.0,) * 7)
    with pytest.raises(c.OutOfRangeValue):
        c.decode(_valve_datagram([0.0] * 6 + [1.0000001]))
    with pytest.raises(c.EncodeError):
        c.ValveCommand(0, 0, (-1.5,) + (0.0,) * 6)
    with pytest.raises(c.EncodeError):
        c.ValveCommand(0, 0, (0.0,) * 6)
    with pytest.raises(c.EncodeError):
        c.ValveCommand(2**32, 0, (0.0,) * 7)
    with pytest.raises(c.EncodeError):
        c.ValveCommand(-1, 0, (0.0,) * 7)


def test_null_command_is_all_zero() -> None:
    assert c.ValveCommand.null(3, 4).valves == (0.0,) * 7


def test_sequence_order_wraps_around_uint32() -> None:
    assert c.sequence_newer(1, 0)
    assert not c.sequence_newer(0, 0)
    assert not c.sequence_newer(0, 1)
    assert c.sequence_newer(0, 2**32 - 1)  # wrap
    assert c.sequence_newer(5, 2**32 - 3)
    assert not c.sequence_newer(2**32 - 3, 5)
    rng = np.random.default_rng(1)
    for _ in range(1000):
        last = int(rng.integers(0, 2**32))
        step = int(rng.integers(1, 2**31))
        assert c.sequence_newer((last + step) % 2**32, last)
        assert not c.sequence_newer((last - step) % 2**32, last)


def test_initial_sequence_of_a_later_start_is_newer() -> None:
    rng = np.random.default_rng(5)
    for _ in range(1000):
        t = int(rng.integers(0, 2**62))
        sent = int(rng.integers(0, 10_000))  # datagrams of the first run, at <= 1 per ms
        gap_ms = sent + int(rng.integers(1, 10**9))  # restarted later than its last datagram
        first = c.initial_sequence(t)
        last = (first + sent) % 2**32
        assert c.sequence_newer(c.initial_sequence(t + gap_ms * 1_000_000), last)
