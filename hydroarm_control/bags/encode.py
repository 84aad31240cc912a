"""CDR encoders for the contract's message types, without ROS or per-field objects.

Used by the synthetic-bag generator, the benchmark and the reference-bag script to write bags
fast; `test/bags` checks every encoder against rosbags' deserialiser.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence

import numpy as np

_HDR = b"\x00\x01\x00\x00"  # CDR little endian, no options


class _Cdr:
    """Little-endian XCDR1 writer; alignment is relative to the body after the 4-byte header."""

    def __init__(self) -> None:
        self.buf = bytearray(_HDR)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += b"\x00" * pad

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", v)

    def stamp(self, ns: int) -> None:
        sec, nsec = divmod(int(ns), 1_000_000_000)
        self.align(4)
        self.buf += struct.pack("<iI", sec, nsec)

    def string(self, s: str | bytes) -> None:
        b = s.encode() if isinstance(s, str) else s
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def doubles(self, values: Sequence[float] | np.ndarray, with_count: bool = True) -> None:
        arr = np.ascontiguousarray(values, dtype="<f8")
        if with_count:
            self.u32(len(arr))
        if len(arr) or not with_count:
            self.align(8)
            self.buf += arr.tobytes()

    def octet(self, v: int) -> None:
        self.buf += struct.pack("<B", v & 0xFF)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        self.stamp(stamp_ns)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float] = (),
                velocity: Sequence[float] = (), effort: Sequence[float] = (),
                frame_id: str = "") -> bytes:
    """sensor_msgs/msg/JointState."""
    w = _Cdr()
    w.header(stamp_ns, frame_id)
    w.u32(len(names))
    for n in names:
        w.string(n)
    for arr in (position, velocity, effort):
        w.doubles(arr)
    return w.bytes()


Status = tuple[int, str, str, str, Iterable[tuple[str, str]]]


def diagnostic_array(stamp_ns: int, statuses: Sequence[Status], frame_id: str = "") -> bytes:
    """diagnostic_msgs/msg/DiagnosticArray; statuses are (level, name, message, hardware_id,
    key/value pairs)."""
    w = _Cdr()
    w.header(stamp_ns, frame_id)
    w.u32(len(statuses))
    for level, name, message, hw, values in statuses:
        w.octet(level)
        w.string(name)
        w.string(message)
        w.string(hw)
        kv = list(values)
        w.u32(len(kv))
        for k, v in kv:
            w.string(k)
            w.string(v)
    return w.bytes()


def twist_stamped(stamp_ns: int, linear: Sequence[float], angular: Sequence[float] = (0, 0, 0),
                  frame_id: str = "base_link") -> bytes:
    """geometry_msgs/msg/TwistStamped."""
    w = _Cdr()
    w.header(stamp_ns, frame_id)
    w.doubles(list(linear) + list(angular), with_count=False)
    return w.bytes()


def point_stamped(stamp_ns: int, point: Sequence[float], frame_id: str = "base_link") -> bytes:
    """geometry_msgs/msg/PointStamped."""
    w = _Cdr()
    w.header(stamp_ns, frame_id)
    w.doubles(point, with_count=False)
    return w.bytes()


def float64_multiarray(dims: Sequence[tuple[str, int, int]], data: Sequence[float] | np.ndarray,
                       data_offset: int = 0) -> bytes:
    """std_msgs/msg/Float64MultiArray; dims are (label, size, stride)."""
    w = _Cdr()
    w.u32(len(dims))
    for label, size, stride in dims:
        w.string(label)
        w.u32(size)
        w.u32(stride)
    w.u32(data_offset)
    w.doubles(data)
    return w.bytes()


def int8(value: int) -> bytes:
    """std_msgs/msg/Int8."""
    return _HDR + struct.pack("<b", value)


def clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/msg/Clock."""
    w = _Cdr()
    w.stamp(stamp_ns)
    return w.bytes()


def value_text(x: float | bool | str) -> str:
    """The contract's value strings: repr(float), "true"/"false"."""
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):
        return x
    return repr(float(x))
