"""The UDP datagram format between hydroarm and a real-time target (paper Section 4.1, Figure 6).

The paper's rig runs motion planning on a host computer that sends the desired joint positions
over UDP to a Simulink real-time target; the target runs the PID (Table 3) and drives the servo
valves, and reads the absolute encoders, the flow meter and the pressure sensor at the pump outlet.
This module is the one encoder/decoder of that link, used by `hardware_bridge` (host side) and by
`fake_target` (target side). It imports no ROS package. docs/hardware_bridge.md has the byte table.

Every datagram, protocol version 1, little-endian::

    offset size type     field
    0      4    bytes    magic b"HYDA"
    4      1    uint8    protocol version (1)
    5      1    uint8    message type (MessageType)
    6      2    uint16   payload length [bytes] (fixed per type, checked)
    8      4    uint32   sequence number (per sender, +1 per datagram, wraps at 2^32; starts at
                         the sender's wall clock in ms mod 2^32, see `initial_sequence`)
    12     8    int64    sender timestamp [ns] (sender's clock; see hydroarm_control.bridge)
    20     n    payload  (float64 values in SI units, then uint32 fields)
    20+n   4    uint32   CRC-32 (zlib.crc32, IEEE 802.3) of bytes [0, 20+n)

Payloads (SI: rad, rad/s, Pa, m^3/s; valve opening dimensionless in [-1, 1]):

- VALVE_COMMAND (host -> target, 56 bytes): 7 float64 valve openings u_i in [-1, 1].
- SETPOINT (host -> target, 112 bytes): 7 float64 positions [rad], 7 float64 velocities [rad/s],
  for a target that runs its own PID (the paper's arrangement).
- STATE (target -> host, 272 bytes): 7 positions [rad], 7 velocities [rad/s], supply pressure
  [Pa] and pump flow [m^3/s] (the pressure sensor and flow meter at the pump outlet), relief
  flow [m^3/s] (0 unless status has RELIEF_FLOW_MEASURED), the pump station's pressure setpoint
  [Pa] and maximum flow setting Q_max [m^3/s], 14 chamber pressures [Pa] ordered joint1 a
  (rodless), joint1 b (rod side), joint2 a, ..., then uint32 status (TargetStatus bits) and
  uint32 ack sequence (the sequence number of the last command the target accepted).

Versioning: the first 8 bytes (magic, version, type, payload length) and the trailing CRC-32 keep
their place in every version; any other change of layout or meaning bumps the version, and a
decoder drops datagrams of a version it does not speak (`BadVersion`).

Decoding checks, in order: size (`ShortDatagram` / `LongDatagram`), magic (`BadMagic`), CRC
(`BadChecksum`), version (`BadVersion`), type (`UnknownMessageType`), payload length
(`BadPayloadLength`: the length field or the datagram's size disagrees with the type, e.g. a
truncated STATE of 200 bytes; `short`/`long` are only the absolute bounds), values
(`NonFiniteValue`, `OutOfRangeValue`). Encoding refuses non-finite and out-of-range values
(`EncodeError`), so nothing non-finite can be put on the wire.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import ClassVar

from hydroarm_base.errors import HydroarmError

MAGIC = b"HYDA"
PROTOCOL_VERSION = 1
N_JOINTS = 7
SEQUENCE_MODULO = 1 << 32

_HEADER = struct.Struct("<4sBBHIq")
_CRC = struct.Struct("<I")
HEADER_SIZE = _HEADER.size  # 20
CRC_SIZE = _CRC.size  # 4

_VALVES = struct.Struct(f"<{N_JOINTS}d")
_SETPOINT = struct.Struct(f"<{2 * N_JOINTS}d")
_STATE_SCALARS = 5  # supply pressure, pump flow, relief flow, pressure setpoint, Q_max
_STATE_FLOATS = 2 * N_JOINTS + _STATE_SCALARS + 2 * N_JOINTS
_STATE = struct.Struct(f"<{_STATE_FLOATS}dII")

_INT64_MIN = -(1 << 63)
_INT64_MAX = (1 << 63) - 1


class MessageType(IntEnum):
    VALVE_COMMAND = 1
    SETPOINT = 2
    STATE = 3


class TargetStatus(IntFlag):
    """Bits of the STATE message's status word."""

    NONE = 0
    ENABLED = 1  # valves are live (the target drives them from the commands it receives)
    COMMAND_TIMEOUT = 2  # the target's own watchdog nulled the valves (no command in time)
    FAULT = 4  # the target reports a plant or sensor fault; valves at null
    ESTOP = 8  # emergency stop pressed on the target side; valves at null
    RELIEF_FLOW_MEASURED = 16  # the relief_flow field is a measurement (else 0)
    SETPOINT_MODE = 32  # the target is running its own PID on SETPOINT messages


PAYLOAD_SIZES: dict[MessageType, int] = {
    MessageType.VALVE_COMMAND: _VALVES.size,
    MessageType.SETPOINT: _SETPOINT.size,
    MessageType.STATE: _STATE.size,
}
MIN_DATAGRAM_SIZE = HEADER_SIZE + min(PAYLOAD_SIZES.values()) + CRC_SIZE
MAX_DATAGRAM_SIZE = HEADER_SIZE + max(PAYLOAD_SIZES.values()) + CRC_SIZE


# --------------------------------------------------------------------------------------------
# Errors


class CodecError(HydroarmError, ValueError):
    """Root of the codec's errors (under HydroarmError, like every error hydroarm raises)."""


class EncodeError(CodecError):
    """A message cannot be put on the wire (non-finite or out-of-range value, bad field)."""


class NonFiniteField(EncodeError):
    """A field holds NaN or an infinity."""


class DecodeError(CodecError):
    """A datagram is not a valid message. `reason` is the drop-counter key of the subclass."""

    reason: ClassVar[str] = "invalid"


class ShortDatagram(DecodeError):
    reason = "short"


class LongDatagram(DecodeError):
    reason = "long"


class BadMagic(DecodeError):
    reason = "magic"


class BadChecksum(DecodeError):
    reason = "checksum"


class BadVersion(DecodeError):
    reason = "version"


class UnknownMessageType(DecodeError):
    reason = "type"


class BadPayloadLength(DecodeError):
    reason = "length"


class NonFiniteValue(DecodeError):
    reason = "non_finite"


class OutOfRangeValue(DecodeError):
    reason = "out_of_range"


DECODE_ERRORS: tuple[type[DecodeError], ...] = (
    ShortDatagram, LongDatagram, BadMagic, BadChecksum, BadVersion, UnknownMessageType,
    BadPayloadLength, NonFiniteValue, OutOfRangeValue,
)
DECODE_REASONS: tuple[str, ...] = tuple(e.reason for e in DECODE_ERRORS)


# --------------------------------------------------------------------------------------------
# Messages


def _floats(values: object, n: int, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as err:
        raise EncodeError(f"{name}: expected {n} numbers, got {values!r}") from err
    if len(out) != n:
        raise EncodeError(f"{name}: expected {n} values, got {len(out)}")
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise NonFiniteField(f"{name}[{i}] = {v!r}: expected a finite number")
    return out


def _check_header_fields(sequence: int, stamp_ns: int) -> None:
    if isinstance(sequence, bool) or not isinstance(sequence, int) or not (
            0 <= sequence < SEQUENCE_MODULO):
        raise EncodeError(f"sequence = {sequence!r}: expected an integer in [0, 2^32)")
    if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, int) or not (
            _INT64_MIN <= stamp_ns <= _INT64_MAX):
        raise EncodeError(f"stamp_ns = {stamp_ns!r}: expected a 64-bit signed integer [ns]")


@dataclass(frozen=True)
class ValveCommand:
    """Host -> target: servo valve openings u_i in [-1, 1] (0 = null, valve centred)."""

    sequence: int
    stamp_ns: int  # sender timestamp [ns]
    valves: tuple[float, ...]

    msg_type: ClassVar[MessageType] = MessageType.VALVE_COMMAND

    def __post_init__(self) -> None:
        _check_header_fields(self.sequence, self.stamp_ns)
        valves = _floats(self.valves, N_JOINTS, "valves")
        for i, u in enumerate(valves):
            if not -1.0 <= u <= 1.0:
                raise EncodeError(f"valves[{i}] = {u!r}: expected a valve opening in [-1, 1]")
        object.__setattr__(self, "valves", valves)

    @classmethod
    def null(cls, sequence: int, stamp_ns: int) -> ValveCommand:
        """All valves centred: no flow to any cylinder, the arm holds."""
        return cls(sequence, stamp_ns, (0.0,) * N_JOINTS)


@dataclass(frozen=True)
class Setpoint:
    """Host -> target: joint position [rad] and velocity [rad/s] setpoints for the target's PID."""

    sequence: int
    stamp_ns: int
    positions: tuple[float, ...]
    velocities: tuple[float, ...]

    msg_type: ClassVar[MessageType] = MessageType.SETPOINT

    def __post_init__(self) -> None:
        _check_header_fields(self.sequence, self.stamp_ns)
        object.__setattr__(self, "positions", _floats(self.positions, N_JOINTS, "positions"))
        object.__setattr__(self, "velocities", _floats(self.velocities, N_JOINTS, "velocities"))


@dataclass(frozen=True)
class TargetState:
    """Target -> host: encoders, pump-outlet sensors and chamber pressures, SI.

    `chamber_pressures` is 7 pairs (a = rodless, b = rod side) [Pa].
    """

    sequence: int
    stamp_ns: int
    positions: tuple[float, ...]  # [rad]
    velocities: tuple[float, ...]  # [rad/s]
    supply_pressure: float  # pump outlet pressure [Pa]
    pump_flow: float  # pump outlet flow (flow meter) [m^3/s]
    relief_flow: float  # [m^3/s], 0 unless RELIEF_FLOW_MEASURED
    pressure_setpoint: float  # pump station pressure setting [Pa]
    q_max: float  # pump station maximum flow setting [m^3/s]
    chamber_pressures: tuple[tuple[float, float], ...]  # [Pa]
    status: TargetStatus
    ack_sequence: int  # sequence of the last command the target accepted

    msg_type: ClassVar[MessageType] = MessageType.STATE

    def __post_init__(self) -> None:
        _check_header_fields(self.sequence, self.stamp_ns)
        object.__setattr__(self, "positions", _floats(self.positions, N_JOINTS, "positions"))
        object.__setattr__(self, "velocities", _floats(self.velocities, N_JOINTS, "velocities"))
        for name in ("supply_pressure", "pump_flow", "relief_flow", "pressure_setpoint",
                     "q_max"):
            object.__setattr__(self, name, _floats((getattr(self, name),), 1, name)[0])
        try:
            pairs = [tuple(p) for p in self.chamber_pressures]
        except TypeError as err:
            raise EncodeError(f"chamber_pressures: expected {N_JOINTS} pairs") from err
        if len(pairs) != N_JOINTS or any(len(p) != 2 for p in pairs):
            raise EncodeError(f"chamber_pressures: expected {N_JOINTS} (a, b) pairs, "
                              f"got {pairs!r}")
        flat = _floats([v for p in pairs for v in p], 2 * N_JOINTS, "chamber_pressures")
        object.__setattr__(self, "chamber_pressures",
                           tuple((flat[2 * i], flat[2 * i + 1]) for i in range(N_JOINTS)))
        status = self.status
        if isinstance(status, bool) or not isinstance(status, int) or not (
                0 <= int(status) < SEQUENCE_MODULO):
            raise EncodeError(f"status = {status!r}: expected a uint32 bit field")
        object.__setattr__(self, "status", TargetStatus(int(status)))
        ack = self.ack_sequence
        if isinstance(ack, bool) or not isinstance(ack, int) or not 0 <= ack < SEQUENCE_MODULO:
            raise EncodeError(f"ack_sequence = {ack!r}: expected an integer in [0, 2^32)")


Message = ValveCommand | Setpoint | TargetState


# --------------------------------------------------------------------------------------------
# Encoding and decoding


def encode(msg: Message) -> bytes:
    """The datagram of `msg` (header, payload, CRC-32). Values were validated on construction."""
    if isinstance(msg, ValveCommand):
        payload = _VALVES.pack(*msg.valves)
    elif isinstance(msg, Setpoint):
        payload = _SETPOINT.pack(*msg.positions, *msg.velocities)
    elif isinstance(msg, TargetState):
        flat = [v for pair in msg.chamber_pressures for v in pair]
        payload = _STATE.pack(*msg.positions, *msg.velocities, msg.supply_pressure, msg.pump_flow,
                              msg.relief_flow, msg.pressure_setpoint, msg.q_max, *flat,
                              int(msg.status), msg.ack_sequence)
    else:
        raise EncodeError(f"cannot encode {type(msg).__name__}")
    head = _HEADER.pack(MAGIC, PROTOCOL_VERSION, int(msg.msg_type), len(payload), msg.sequence,
                        msg.stamp_ns)
    body = head + payload
    return body + _CRC.pack(zlib.crc32(body))


def checksum_ok(data: bytes) -> bool:
    """True when the trailing CRC-32 matches the bytes before it."""
    if len(data) < HEADER_SIZE + CRC_SIZE:
        return False
    (crc,) = _CRC.unpack_from(data, len(data) - CRC_SIZE)
    return zlib.crc32(memoryview(data)[:-CRC_SIZE]) == crc


def peek_type(data: bytes) -> MessageType | None:
    """The message type byte of a datagram if it names a known type (no other check)."""
    if len(data) < HEADER_SIZE:
        return None
    try:
        return MessageType(data[5])
    except ValueError:
        return None


def decode(data: bytes) -> Message:
    """Parse one datagram; raises the DecodeError subclass of the first check that fails."""
    n = len(data)
    if n < MIN_DATAGRAM_SIZE:
        raise ShortDatagram(f"{n} bytes: a datagram has at least {MIN_DATAGRAM_SIZE}")
    if n > MAX_DATAGRAM_SIZE:
        raise LongDatagram(f"{n} bytes: a datagram has at most {MAX_DATAGRAM_SIZE}")
    magic, version, raw_type, length, sequence, stamp_ns = _HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        raise BadMagic(f"magic {magic!r}: expected {MAGIC!r}")
    if not checksum_ok(data):
        raise BadChecksum("CRC-32 mismatch")
    if version != PROTOCOL_VERSION:
        raise BadVersion(f"protocol version {version}: this decoder speaks {PROTOCOL_VERSION}")
    try:
        msg_type = MessageType(raw_type)
    except ValueError:
        raise UnknownMessageType(f"message type {raw_type}: expected one of "
                                 f"{[int(t) for t in MessageType]}") from None
    expected = PAYLOAD_SIZES[msg_type]
    if length != expected:
        raise BadPayloadLength(f"{msg_type.name} payload length field {length}: "
                               f"expected {expected}")
    total = HEADER_SIZE + expected + CRC_SIZE
    if n != total:  # docs/hardware_bridge.md: `short`/`long` are the absolute bounds only
        raise BadPayloadLength(f"{msg_type.name} datagram of {n} bytes: expected {total}")
    try:
        if msg_type is MessageType.VALVE_COMMAND:
            return ValveCommand(sequence, stamp_ns, _VALVES.unpack_from(data, HEADER_SIZE))
        if msg_type is MessageType.SETPOINT:
            v = _SETPOINT.unpack_from(data, HEADER_SIZE)
            return Setpoint(sequence, stamp_ns, v[:N_JOINTS], v[N_JOINTS:])
        v = _STATE.unpack_from(data, HEADER_SIZE)
        k = 2 * N_JOINTS
        m = k + _STATE_SCALARS
        cp = v[m:m + 2 * N_JOINTS]
        supply, pump, relief, setting, q_max = v[k:m]
        return TargetState(
            sequence, stamp_ns, v[:N_JOINTS], v[N_JOINTS:k], supply, pump, relief, setting, q_max,
            tuple((cp[2 * i], cp[2 * i + 1]) for i in range(N_JOINTS)),
            TargetStatus(v[-2]), v[-1])
    except NonFiniteField as err:
        raise NonFiniteValue(str(err)) from None
    except EncodeError as err:
        raise OutOfRangeValue(str(err)) from None


def initial_sequence(wall_ns: int) -> int:
    """A sender's first sequence number: its wall clock in milliseconds, modulo 2^32.

    A restarted sender then always continues *after* its previous run as long as it sent fewer
    than one datagram per millisecond (100 Hz here) and restarts within 24 days, so the receiver
    accepts it at once instead of dropping it as a replay until its resync silence has passed.
    """
    return (wall_ns // 1_000_000) % SEQUENCE_MODULO


def sequence_newer(seq: int, last: int) -> bool:
    """RFC 1982 serial-number order on uint32: True when `seq` comes after `last`."""
    diff = (seq - last) % SEQUENCE_MODULO
    return 0 < diff < SEQUENCE_MODULO // 2
