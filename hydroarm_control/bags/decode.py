"""Fast CDR decoding of the message types the analysis reads, straight from raw bytes.

rosbags' generic deserialiser builds one Python object per message and per field (about 17 us
for a JointState, 40 us for a flow_estimate DiagnosticArray). The analysis needs columns, so:

- `JointStateBatch.decode` reads the layout of the first message (little-endian XCDR1: strings are
  uint32 length incl. NUL, sequences a uint32 count, float64 8-aligned relative to the body after
  the 4-byte encapsulation header) and then views every message that has the same layout (same
  size and same bytes up to the first array) as one numpy array: no per-message Python work but a
  bytes comparison. Messages with another layout are decoded one by one.
- `decode_diagnostic_array` walks the strings with `struct.unpack_from` and keeps values as bytes;
  numpy converts whole columns to float at once.

Both are checked against rosbags' deserialiser in the tests.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_control.bags.errors import BagError

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_HEADER_LE = (b"\x00\x01", b"\x00\x03")  # CDR_LE, PL_CDR_LE (rmw uses 00 01)


def _check_le(raw: bytes) -> None:
    if raw[:2] not in _HEADER_LE:
        raise BagError(f"unsupported CDR encapsulation {raw[:4].hex()} (only little-endian)")


def stamp_ns(raw: bytes) -> int:
    """header.stamp of a stamped message (the first field) in ns."""
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return sec * 1_000_000_000 + nsec


def _align(pos: int, n: int) -> int:
    rel = pos - 4
    return pos + (-rel % n)


def _string_at(raw: bytes, pos: int) -> tuple[bytes, int]:
    pos = _align(pos, 4)
    (n,) = _U32.unpack_from(raw, pos)
    start = pos + 4
    end = start + n
    if n == 0 or end > len(raw):
        raise BagError("malformed CDR string")
    return raw[start:end - 1], end


@dataclass(frozen=True)
class _JointLayout:
    names: tuple[str, ...]
    prefix_end: int  # bytes [12, prefix_end) are identical for messages of this layout
    arrays: tuple[tuple[int, int], ...]  # (offset, count) of position, velocity, effort
    count_offsets: tuple[int, ...]  # where each array's uint32 count sits
    size: int


def _joint_layout(raw: bytes) -> _JointLayout:
    _check_le(raw)
    _, pos = _string_at(raw, 12)  # frame_id
    pos = _align(pos, 4)
    (n_names,) = _U32.unpack_from(raw, pos)
    pos += 4
    names = []
    for _ in range(n_names):
        name, pos = _string_at(raw, pos)
        names.append(name.decode("utf-8", "replace"))
    prefix_end = pos
    arrays = []
    count_offsets = []
    for _ in range(3):
        pos = _align(pos, 4)
        count_offsets.append(pos)
        (count,) = _U32.unpack_from(raw, pos)
        pos += 4
        if count:
            pos = _align(pos, 8)
        arrays.append((pos, count))
        pos += 8 * count
        if pos > len(raw):
            raise BagError("malformed CDR JointState (arrays run past the end)")
    return _JointLayout(tuple(names), prefix_end, tuple(arrays), tuple(count_offsets), len(raw))


@dataclass(frozen=True)
class JointStateBatch:
    """Columns of many sensor_msgs/JointState messages with one joint-name list.

    Missing arrays (e.g. no effort) are NaN. `stamp` is header.stamp [ns].
    """

    names: tuple[str, ...]
    stamp: NDArray[np.int64]
    position: FloatArray  # (N, n)
    velocity: FloatArray
    effort: FloatArray

    @classmethod
    def decode(cls, raws: Sequence[bytes]) -> JointStateBatch:
        """Decode messages; they must all carry the first message's joint names."""
        if not raws:
            return cls((), np.zeros(0, np.int64), *(np.zeros((0, 0)) for _ in range(3)))
        layout = _joint_layout(raws[0])
        n = len(layout.names)
        ref = raws[0][12:layout.prefix_end]
        pe, size = layout.prefix_end, layout.size
        fast_idx = []
        slow_idx = []
        for i, r in enumerate(raws):
            if len(r) == size and r[12:pe] == ref:
                fast_idx.append(i)
            else:
                slow_idx.append(i)
        total = len(raws)
        out = [np.full((total, n), np.nan) for _ in range(3)]
        stamps = np.empty(total, np.int64)
        if fast_idx:
            block = np.frombuffer(b"".join([raws[i] for i in fast_idx]), np.uint8)
            block = block.reshape(len(fast_idx), size)
            idx = np.asarray(fast_idx)
            same = np.ones(len(fast_idx), bool)
            for co, (_, count) in zip(layout.count_offsets, layout.arrays, strict=True):
                same &= block[:, co:co + 4].copy().view("<u4")[:, 0] == count
            if not same.all():  # same size and names but other array lengths: decode those alone
                slow_idx.extend(idx[~same].tolist())
                block, idx = block[same], idx[same]
            st = block[:, 4:12].copy().view("<i4")
            stamps[idx] = st[:, 0].astype(np.int64) * 1_000_000_000 + st[:, 1].view("<u4")
            for k, (off, count) in enumerate(layout.arrays):
                if count == n and n:
                    out[k][idx] = block[:, off:off + 8 * n].copy().view("<f8")
        for i in slow_idx:
            lay = _joint_layout(raws[i])
            if lay.names != layout.names:
                raise BagError(f"JointState names changed within a topic: {list(layout.names)} "
                               f"then {list(lay.names)}")
            r = raws[i]
            stamps[i] = stamp_ns(r)
            for k, (off, count) in enumerate(lay.arrays):
                if count == n and n:
                    out[k][i] = np.frombuffer(r, "<f8", count=n, offset=off)
        return cls(layout.names, stamps, out[0], out[1], out[2])


@dataclass(frozen=True)
class DiagnosticMessage:
    """One diagnostic_msgs/DiagnosticArray: stamp [ns] and key -> value bytes of all statuses."""

    stamp: int
    keys: tuple[bytes, ...]
    values: tuple[bytes, ...]


def decode_diagnostic_array(raw: bytes) -> DiagnosticMessage:
    """Keys and values of every KeyValue in every status (the first occurrence of a key wins)."""
    _check_le(raw)
    unpack = _U32.unpack_from
    try:
        sec, nsec = _STAMP.unpack_from(raw, 4)
        (n,) = unpack(raw, 12)
        pos = 16 + n  # after frame_id
        pos += -(pos - 4) % 4
        (n_status,) = unpack(raw, pos)
        pos += 4
        keys: list[bytes] = []
        values: list[bytes] = []
        for _ in range(n_status):
            pos += 1  # level: one octet
            for _s in range(3):  # name, message, hardware_id
                pos += -(pos - 4) % 4
                (n,) = unpack(raw, pos)
                pos += 4 + n
            pos += -(pos - 4) % 4
            (n_kv,) = unpack(raw, pos)
            pos += 4
            for _k in range(n_kv):
                pos += -(pos - 4) % 4
                (n,) = unpack(raw, pos)
                keys.append(raw[pos + 4:pos + 3 + n])
                pos += 4 + n
                pos += -(pos - 4) % 4
                (n,) = unpack(raw, pos)
                values.append(raw[pos + 4:pos + 3 + n])
                pos += 4 + n
    except struct.error as err:
        raise BagError(f"malformed CDR DiagnosticArray ({err})") from err
    if pos > len(raw):
        raise BagError("malformed CDR DiagnosticArray (strings run past the end)")
    return DiagnosticMessage(sec * 1_000_000_000 + nsec, tuple(keys), tuple(values))


@dataclass(frozen=True)
class ValuesBatch:
    """Many std_msgs/Float64MultiArray of one labelled layout (the contract's *_VALUES_LAYOUT:
    one dimension whose label is the value names joined by ","): names and an (N, n) array."""

    names: tuple[str, ...]
    data: FloatArray

    @classmethod
    def decode(cls, raws: Sequence[bytes], separator: str = ",") -> ValuesBatch:
        """Decode messages; BagError when a message is not one labelled dimension of doubles or
        the layout changes within the topic."""
        if not raws:
            return cls((), np.zeros((0, 0)))
        names, start, _ = _values_layout(raws[0], separator)
        n = len(names)
        ref = raws[0][:start]
        size = len(raws[0])
        out = np.full((len(raws), n), np.nan)
        fast = [i for i, r in enumerate(raws) if len(r) == size and r[:start] == ref]
        if fast and n:
            block = np.frombuffer(b"".join([raws[i] for i in fast]), np.uint8)
            block = block.reshape(len(fast), size)[:, start:start + 8 * n]
            out[np.asarray(fast)] = block.copy().view("<f8")
        if len(fast) < len(raws):
            fast_set = set(fast)
            for i, r in enumerate(raws):
                if i in fast_set:
                    continue
                other, pos, count = _values_layout(r, separator)
                if other != names:
                    raise BagError(f"Float64MultiArray layout changed within a topic: "
                                   f"{list(names)} then {list(other)}")
                out[i] = np.frombuffer(r, "<f8", count=count, offset=pos)
        return cls(names, out)


def _values_layout(raw: bytes, separator: str) -> tuple[tuple[str, ...], int, int]:
    """(names, byte offset of the first used double, count) of a labelled Float64MultiArray."""
    _check_le(raw)
    try:
        (n_dims,) = _U32.unpack_from(raw, 4)
        if n_dims != 1:
            raise BagError(f"Float64MultiArray with {n_dims} dimensions, expected one labelled "
                           "dimension (the *_VALUES_LAYOUT convention)")
        label, pos = _string_at(raw, 8)
        pos = _align(pos, 4)
        size, _stride, offset, count = struct.unpack_from("<IIII", raw, pos)
        pos += 16
    except struct.error as err:
        raise BagError(f"malformed CDR Float64MultiArray ({err})") from err
    names = tuple(label.decode("utf-8", "replace").split(separator))
    if count:
        pos = _align(pos, 8)
    used = count - offset
    if size != len(names) or used != len(names) or pos + 8 * count > len(raw):
        raise BagError(f"Float64MultiArray label names {len(names)} values, size {size}, "
                       f"data holds {used} after offset {offset}")
    return names, pos + 8 * offset, used
