"""Typed records for every topic of the contract, converted to and from standard messages.

Quick reference (node, recorder and bridge authors):

    from hydroarm_msgs_py.convert import ConversionError, JointSample, ValveCommand
    try:
        sample = JointSample.from_msg(msg, names)  # validates, reorders joints by name
    except ConversionError as err:
        counters[err.reason] += 1                  # short key, e.g. "non_finite"
    msg = ValveCommand(stamp_ns, names, opening).to_msg()

Records (frozen dataclasses; arrays are read-only float64 numpy, SI units):

    record            message                          topic(s)
    JointSample       sensor_msgs/JointState           joint_states (position rad, velocity
                                                       rad/s, effort N*m or empty)
    JointSetpoint     sensor_msgs/JointState           joint_setpoint (position, velocity);
                                                       hold = empty position, zero velocity
    ValveCommand      sensor_msgs/JointState           valve_command (effort = opening [-1, 1])
    ChamberPressures  sensor_msgs/JointState           chamber_pressures (effort Pa, names
                                                       <joint>/a rodless, <joint>/b rod side)
    TargetPoint       geometry_msgs/PointStamped       target_point [m]
    EndpointVelocity  geometry_msgs/TwistStamped       ee_velocity_cmd, cmd_twist [m/s];
                      geometry_msgs/Twist              cmd_vel via `from_twist(msg, stamp_ns)`
    FlowEstimate      diagnostic_msgs/DiagnosticArray  flow_estimate (FLOW_ESTIMATE_KEYS)
    HpsState          diagnostic_msgs/DiagnosticArray  hps_state (HPS_STATE_KEYS)
      .to_values_msg  std_msgs/Float64MultiArray       flow_values, hps_values (*_VALUES_LAYOUT);
                                                       `named_values(msg)` reads one by name
    FlowEstimate      sensor_msgs/JointState           joint_flows via `to_joint_flows_msg(qdot)`
                                                       (velocity rad/s, effort flow m^3/s)
    TargetSchedule    diagnostic_msgs/DiagnosticArray  target_schedule (TARGET_SCHEDULE_KEYS)
    status_msg / status_from_msg                       status (std_msgs/Int8, Status codes)
    clock_msg / clock_from_msg                         /clock (rosgraph_msgs/Clock)
    health_msg                                         /diagnostics (node health, any keys)

Every record has `stamp_ns`, the header stamp as integer nanoseconds (the sim or ROS time of the
step; lock-step matching compares these integers exactly) and the property `stamp` in seconds.
Constructing a record validates it (finite values, lengths, unique names, valve openings in
[-1, 1], stamps >= 0), so an invalid record cannot exist and `to_msg()` never emits NaN.
`from_msg` additionally checks message-level facts (joint names known and complete, frame ids,
keys present) and raises `ConversionError` with `.reason` in `REASONS`; nodes count rejections by
that reason. Stamps that are valid but from the past or the future are judged by the receiving
node against its clock (`hydroarm_control.chain.stamps`), not here.

DiagnosticArray-based topics carry one DiagnosticStatus whose KeyValues are the contract's keys;
values are `repr(float)` strings, booleans "true"/"false", names as they are.
"""

from __future__ import annotations

import array
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, Literal, Protocol, get_args

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Int8, MultiArrayDimension

from hydroarm_base.errors import InputRejected
from hydroarm_base.typing import FloatArray
from hydroarm_base.units import NS_PER_S
from hydroarm_msgs_py.status import Status
from hydroarm_msgs_py.topics import (
    BASE_FRAME,
    FLOW_ESTIMATE_KEYS,
    FLOW_VALUES_LAYOUT,
    HPS_STATE_KEYS,
    HPS_VALUES_LAYOUT,
    LAYOUT_SEPARATOR,
)

Reason = Literal[
    "non_finite",  # NaN or inf in a value
    "wrong_length",  # an array's length differs from the number of names (or of joints)
    "unknown_joint",  # a name that is not one of the arm's joints
    "duplicate_joint",  # a name given twice
    "missing_joint",  # a joint of the arm is not in the message
    "out_of_range",  # e.g. a valve opening outside [-1, 1]
    "bad_stamp",  # negative or malformed header stamp
    "wrong_frame",  # header frame_id is neither the expected frame nor empty
    "missing_key",  # a DiagnosticArray key of the contract is absent
    "bad_value",  # a value that does not parse or is not allowed
]  # (a stamp outside the receiver's window is hydroarm_control.chain.errors.StampError)
REASONS: tuple[str, ...] = get_args(Reason)

VALVE_TOLERANCE = 1e-9  # openings within this of +-1 are accepted (and clipped to +-1)


class ConversionError(InputRejected):
    """A message or record value violates the contract; `reason` is one of `REASONS`."""

    reason: Reason

    def __init__(self, reason: Reason, detail: str) -> None:
        super().__init__(reason, detail)


# ------------------------------------------------------------------------------------------
# Time


def seconds_to_ns(t: float) -> int:
    """Seconds to integer nanoseconds (rounded, so k * dt lands on exact integers)."""
    if not math.isfinite(t):
        raise ConversionError("bad_stamp", f"time {t!r} s is not finite")
    return int(round(t * NS_PER_S))


def ns_to_seconds(ns: int) -> float:
    return ns / NS_PER_S


def stamp_to_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time as integer nanoseconds; negative or malformed -> bad_stamp."""
    sec, nsec = int(stamp.sec), int(stamp.nanosec)
    if sec < 0 or not 0 <= nsec < NS_PER_S:
        raise ConversionError("bad_stamp", f"stamp sec={sec} nanosec={nsec} (need sec >= 0, "
                                           "0 <= nanosec < 1e9)")
    return sec * NS_PER_S + nsec


def ns_to_stamp(ns: int) -> Time:
    if ns < 0:
        raise ConversionError("bad_stamp", f"stamp {ns} ns is negative")
    sec, nsec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nsec)


def _check_stamp(ns: object) -> int:
    if isinstance(ns, bool) or not isinstance(ns, (int, np.integer)) or ns < 0:
        raise ConversionError("bad_stamp", f"stamp_ns must be an integer >= 0, got {ns!r}")
    return int(ns)


# ------------------------------------------------------------------------------------------
# Array helpers


# Magnitudes no target point [m] or endpoint twist [m/s, rad/s] of a ~2 m arm can mean: beyond,
# "out_of_range" (a 1e300 target used to become a silent zero velocity once normalised).
MAX_POINT_M = 1.0e3
MAX_TWIST = 1.0e3


def _bounded(arr: FloatArray, bound: float, what: str) -> FloatArray:
    if np.max(np.abs(arr)) > bound:
        raise ConversionError("out_of_range", f"{what} {arr.tolist()} beyond +-{bound:g}")
    return arr


def _frozen(values: object, n: int, what: str) -> FloatArray:
    """`values` as a read-only float64 vector of length n, finite; ConversionError otherwise."""
    if isinstance(values, array.array):
        arr = np.frombuffer(values, dtype=np.float64) if values.typecode == "d" else \
            np.asarray(values, dtype=np.float64)
    else:
        try:
            arr = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ConversionError("bad_value", f"{what} must be numbers, got {values!r}") from err
    if arr.shape != (n,):
        raise ConversionError("wrong_length", f"{what} has {arr.size} values, expected {n}")
    if not np.isfinite(arr).all():
        raise ConversionError("non_finite", f"{what} is not finite: {arr.tolist()}")
    out = np.array(arr, dtype=np.float64, copy=True)
    out.setflags(write=False)
    return out


def _names(names: Iterable[str], what: str = "names") -> tuple[str, ...]:
    out = tuple(str(n) for n in names)
    if len(set(out)) != len(out):
        dup = sorted({n for n in out if out.count(n) > 1})
        raise ConversionError("duplicate_joint", f"{what} repeat {dup}")
    return out


def _order(given: Sequence[str], expected: Sequence[str]) -> list[int] | None:
    """Indices into `given` that put it in `expected` order (None: already in order)."""
    given_t = tuple(given)
    if given_t == tuple(expected):
        return None
    if len(set(given_t)) != len(given_t):
        dup = sorted({n for n in given_t if given_t.count(n) > 1})
        raise ConversionError("duplicate_joint", f"joint names repeat {dup}")
    index = {n: i for i, n in enumerate(given_t)}
    unknown = [n for n in given_t if n not in set(expected)]
    if unknown:
        raise ConversionError("unknown_joint",
                              f"unknown joint names {unknown}; expected {list(expected)}")
    missing = [n for n in expected if n not in index]
    if missing:
        raise ConversionError("missing_joint", f"joints {missing} missing from {list(given_t)}")
    return [index[n] for n in expected]


def _field(values: Sequence[float], order: list[int] | None, n_given: int, what: str
           ) -> FloatArray:
    """One JointState array, checked against the message's own name count, then reordered."""
    if len(values) != n_given:
        raise ConversionError("wrong_length", f"{what} has {len(values)} values for {n_given} "
                                              "names")
    arr = _frozen(values, n_given, what)
    if order is not None:
        arr = arr[order]
        arr.setflags(write=False)
    return arr


def _to_array(values: FloatArray) -> array.array:
    return array.array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


def _arrays_equal(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if a is None or b is None:
            return False
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    return a == b


class _Record:
    """Equality by fields, arrays compared element-wise (dataclasses would compare arrays)."""

    stamp_ns: int  # every record's header stamp [ns] (a field of each dataclass)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_arrays_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in fields(self))  # type: ignore[arg-type]

    __hash__ = None  # type: ignore[assignment]

    @property
    def stamp(self) -> float:
        """The header stamp in seconds."""
        return ns_to_seconds(self.stamp_ns)


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


def _header_frame(frame_id: str, expected: str, what: str) -> None:
    if frame_id not in ("", expected):
        raise ConversionError("wrong_frame", f"{what} frame_id {frame_id!r}, expected "
                                             f"{expected!r} (or empty)")


# ------------------------------------------------------------------------------------------
# JointState-based records


@dataclass(frozen=True, eq=False)
class JointSample(_Record):
    """Measured joint state: position [rad], velocity [rad/s], effort torque [N*m] or None."""

    stamp_ns: int
    names: tuple[str, ...]
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray | None = None

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        names = _names(self.names)
        _set(self, "names", names)
        n = len(names)
        _set(self, "position", _frozen(self.position, n, "position"))
        _set(self, "velocity", _frozen(self.velocity, n, "velocity"))
        if self.effort is not None:
            _set(self, "effort", _frozen(self.effort, n, "effort"))

    @classmethod
    def from_msg(cls, msg: JointState, names: Sequence[str]) -> JointSample:
        """Validate a JointState and reorder it to `names` (the arm's joints)."""
        stamp = stamp_to_ns(msg.header.stamp)
        order = _order(msg.name, names)
        n_given = len(msg.name)
        effort = None if len(msg.effort) == 0 else _field(msg.effort, order, n_given, "effort")
        return cls(stamp, tuple(names), _field(msg.position, order, n_given, "position"),
                   _field(msg.velocity, order, n_given, "velocity"), effort)

    def to_msg(self) -> JointState:
        msg = JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.name = list(self.names)
        msg.position = _to_array(self.position)
        msg.velocity = _to_array(self.velocity)
        if self.effort is not None:
            msg.effort = _to_array(self.effort)
        return msg


@dataclass(frozen=True, eq=False)
class JointSetpoint(_Record):
    """Joint setpoint: position [rad] for the end of the step and velocity [rad/s].

    `position is None` is a hold: the optimizer is paused and the valve controller puts the valves
    to null (on the wire: empty position, zero velocity).
    """

    stamp_ns: int
    names: tuple[str, ...]
    position: FloatArray | None
    velocity: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        names = _names(self.names)
        _set(self, "names", names)
        n = len(names)
        if self.position is not None:
            _set(self, "position", _frozen(self.position, n, "position"))
        vel = _frozen(self.velocity, n, "velocity")
        if self.position is None and np.any(vel != 0.0):
            raise ConversionError("bad_value", "a hold setpoint (no position) must have zero "
                                               "velocity")
        _set(self, "velocity", vel)

    @property
    def hold(self) -> bool:
        return self.position is None

    @classmethod
    def hold_at(cls, stamp_ns: int, names: Sequence[str]) -> JointSetpoint:
        return cls(stamp_ns, tuple(names), None, np.zeros(len(names)))

    @classmethod
    def from_msg(cls, msg: JointState, names: Sequence[str]) -> JointSetpoint:
        stamp = stamp_to_ns(msg.header.stamp)
        order = _order(msg.name, names)
        n_given = len(msg.name)
        velocity = _field(msg.velocity, order, n_given, "velocity")
        position = None if len(msg.position) == 0 else \
            _field(msg.position, order, n_given, "position")
        return cls(stamp, tuple(names), position, velocity)

    def to_msg(self) -> JointState:
        msg = JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.name = list(self.names)
        if self.position is not None:
            msg.position = _to_array(self.position)
        msg.velocity = _to_array(self.velocity)
        return msg


@dataclass(frozen=True, eq=False)
class ValveCommand(_Record):
    """Servo valve openings in [-1, 1] per joint (0 = null, the valve closed)."""

    stamp_ns: int
    names: tuple[str, ...]
    opening: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        names = _names(self.names)
        _set(self, "names", names)
        u = _frozen(self.opening, len(names), "valve opening")
        if np.any(np.abs(u) > 1.0 + VALVE_TOLERANCE):
            raise ConversionError("out_of_range", f"valve openings {u.tolist()} outside [-1, 1]")
        if np.any(np.abs(u) > 1.0):
            u = np.clip(u, -1.0, 1.0)
            u.setflags(write=False)
        _set(self, "opening", u)

    @classmethod
    def null(cls, stamp_ns: int, names: Sequence[str]) -> ValveCommand:
        """Every valve to null (closed centre: the cylinders hold)."""
        return cls(stamp_ns, tuple(names), np.zeros(len(names)))

    @classmethod
    def from_msg(cls, msg: JointState, names: Sequence[str]) -> ValveCommand:
        stamp = stamp_to_ns(msg.header.stamp)
        order = _order(msg.name, names)
        return cls(stamp, tuple(names), _field(msg.effort, order, len(msg.name), "effort"))

    def to_msg(self) -> JointState:
        msg = JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.name = list(self.names)
        msg.effort = _to_array(self.opening)
        return msg


def chamber_names(joints: Sequence[str]) -> list[str]:
    """Names of chamber_pressures: <joint>/a (rodless), <joint>/b (rod side), joint by joint."""
    return [f"{j}/{side}" for j in joints for side in ("a", "b")]


@dataclass(frozen=True, eq=False)
class ChamberPressures(_Record):
    """Cylinder chamber pressures [Pa], shape (n, 2): column 0 side a, column 1 side b."""

    stamp_ns: int
    joints: tuple[str, ...]
    pressures: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        joints = _names(self.joints)
        _set(self, "joints", joints)
        n = len(joints)
        try:
            flat = np.asarray(self.pressures, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as err:
            raise ConversionError("bad_value", f"pressures must be numbers: {err}") from err
        p = np.array(_frozen(flat, 2 * n, "chamber pressures").reshape(n, 2))
        p.setflags(write=False)
        _set(self, "pressures", p)

    @classmethod
    def from_msg(cls, msg: JointState, joints: Sequence[str]) -> ChamberPressures:
        stamp = stamp_to_ns(msg.header.stamp)
        order = _order(msg.name, chamber_names(joints))
        values = _field(msg.effort, order, len(msg.name), "effort")
        return cls(stamp, tuple(joints), values.reshape(len(joints), 2))

    def to_msg(self) -> JointState:
        msg = JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.name = chamber_names(self.joints)
        msg.effort = _to_array(self.pressures.reshape(-1))
        return msg


# ------------------------------------------------------------------------------------------
# geometry_msgs-based records


@dataclass(frozen=True, eq=False)
class TargetPoint(_Record):
    """Target point x_t of eq 36 [m] in `frame_id`."""

    stamp_ns: int
    position: FloatArray
    frame_id: str = BASE_FRAME

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        _set(self, "position", _frozen(self.position, 3, "target point"))

    @classmethod
    def from_msg(cls, msg: PointStamped, frame_id: str = BASE_FRAME) -> TargetPoint:
        _header_frame(msg.header.frame_id, frame_id, "target point")
        p = msg.point
        return cls(stamp_to_ns(msg.header.stamp),
                   _bounded(_frozen((p.x, p.y, p.z), 3, "target point"), MAX_POINT_M,
                            "target point [m]"), frame_id)

    def to_msg(self) -> PointStamped:
        msg = PointStamped()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = self.frame_id
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in self.position)
        return msg


@dataclass(frozen=True, eq=False)
class EndpointVelocity(_Record):
    """Endpoint linear velocity xdot [m/s] in `frame_id` (angular part not used)."""

    stamp_ns: int
    linear: FloatArray
    frame_id: str = BASE_FRAME

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        _set(self, "linear", _frozen(self.linear, 3, "linear velocity"))

    @staticmethod
    def _linear(twist: Twist) -> FloatArray:
        lin, ang = twist.linear, twist.angular
        # NaN or an absurd magnitude anywhere is rejected
        _bounded(_frozen((ang.x, ang.y, ang.z), 3, "angular velocity"), MAX_TWIST,
                 "angular velocity [rad/s]")
        return _bounded(_frozen((lin.x, lin.y, lin.z), 3, "linear velocity"), MAX_TWIST,
                        "linear velocity [m/s]")

    @classmethod
    def from_msg(cls, msg: TwistStamped, frame_id: str = BASE_FRAME) -> EndpointVelocity:
        _header_frame(msg.header.frame_id, frame_id, "twist")
        return cls(stamp_to_ns(msg.header.stamp), cls._linear(msg.twist), frame_id)

    @classmethod
    def from_twist(cls, msg: Twist, stamp_ns: int, frame_id: str = BASE_FRAME
                   ) -> EndpointVelocity:
        """A plain Twist (teleop_twist_keyboard), stamped by the receiver with `stamp_ns`."""
        return cls(stamp_ns, cls._linear(msg), frame_id)

    def to_msg(self) -> TwistStamped:
        msg = TwistStamped()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = self.frame_id
        msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = \
            (float(v) for v in self.linear)
        return msg


# ------------------------------------------------------------------------------------------
# DiagnosticArray-based records


def format_value(value: object) -> str:
    """A KeyValue value: booleans "true"/"false", floats repr(float), the rest str()."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _key_values(status: DiagnosticStatus) -> dict[str, str]:
    out: dict[str, str] = {}
    for kv in status.values:
        if kv.key in out:
            raise ConversionError("bad_value", f"key {kv.key!r} given twice")
        out[kv.key] = kv.value
    return out


def _one_status(msg: DiagnosticArray, what: str) -> tuple[int, dict[str, str]]:
    if len(msg.status) != 1:
        raise ConversionError("wrong_length", f"{what} needs exactly one DiagnosticStatus, got "
                                              f"{len(msg.status)}")
    return stamp_to_ns(msg.header.stamp), _key_values(msg.status[0])


def _get(values: Mapping[str, str], key: str, what: str) -> str:
    try:
        return values[key]
    except KeyError:
        raise ConversionError("missing_key", f"{what} has no key {key!r}") from None


def _float(values: Mapping[str, str], key: str, what: str, *, finite: bool = True) -> float:
    text = _get(values, key, what)
    try:
        x = float(text)
    except ValueError:
        raise ConversionError("bad_value", f"{what} {key} = {text!r} is not a number") from None
    if finite and not math.isfinite(x):
        raise ConversionError("non_finite", f"{what} {key} = {text!r}")
    if math.isnan(x):
        raise ConversionError("non_finite", f"{what} {key} = {text!r}")
    return x


def _bool(values: Mapping[str, str], key: str, what: str) -> bool:
    text = _get(values, key, what)
    if text not in ("true", "false"):
        raise ConversionError("bad_value", f"{what} {key} = {text!r}, expected true or false")
    return text == "true"


def _finite(value: float, what: str) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ConversionError("non_finite", f"{what} = {value!r}")
    return x


def _status(name: str, level: bytes, message: str, items: Iterable[tuple[str, object]],
            hardware_id: str = "hydroarm") -> DiagnosticStatus:
    st = DiagnosticStatus()
    st.level = level
    st.name = name
    st.message = message
    st.hardware_id = hardware_id
    st.values = [KeyValue(key=k, value=format_value(v)) for k, v in items]
    return st


def _array(stamp_ns: int, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.status = statuses
    return msg


def _layout_value(record: _Record, key: str) -> float:
    if key in ("stamp_sec", "stamp_nanosec"):
        sec, nsec = divmod(record.stamp_ns, NS_PER_S)
        return float(sec if key == "stamp_sec" else nsec)
    value = getattr(record, key)
    return 1.0 if value is True else 0.0 if value is False else float(value)


def values_stamp_ns(values: Mapping[str, float]) -> int:
    """The stamp of a *_VALUES_LAYOUT array (stamp_sec, stamp_nanosec) as integer ns."""
    sec, nsec = values["stamp_sec"], values["stamp_nanosec"]
    if not all(math.isfinite(x) and x >= 0 and x == int(x) for x in (sec, nsec)) or \
            nsec >= NS_PER_S:
        raise ConversionError("bad_stamp", f"stamp_sec={sec!r} stamp_nanosec={nsec!r}")
    return int(sec) * NS_PER_S + int(nsec)


def values_msg(layout: Sequence[str], values: Sequence[float]) -> Float64MultiArray:
    """A Float64MultiArray whose one dimension's label names every value (the contract's
    *_VALUES_LAYOUT convention: names joined by LAYOUT_SEPARATOR, size = stride = n)."""
    if len(layout) != len(values):
        raise ConversionError("wrong_length", f"{len(values)} values for {len(layout)} names")
    msg = Float64MultiArray()
    n = len(layout)
    msg.layout.dim = [MultiArrayDimension(label=LAYOUT_SEPARATOR.join(layout), size=n,
                                          stride=n)]
    msg.layout.data_offset = 0
    msg.data = _to_array(_frozen(values, n, "values"))
    return msg


def named_values(msg: Float64MultiArray, required: Sequence[str] = (), what: str = "values"
                 ) -> dict[str, float]:
    """The values of a *_VALUES_LAYOUT array by name; ConversionError when the layout is not
    one labelled dimension matching the data, or lacks a `required` name."""
    dims = list(msg.layout.dim)
    if len(dims) != 1:
        raise ConversionError("bad_value", f"{what} needs one labelled dimension, got "
                                           f"{len(dims)}")
    names = dims[0].label.split(LAYOUT_SEPARATOR)
    offset = int(msg.layout.data_offset)
    data = list(msg.data)[offset:]
    if len(names) != len(data) or int(dims[0].size) != len(names):
        raise ConversionError("wrong_length", f"{what} label names {len(names)} values, size "
                                              f"{dims[0].size}, data has {len(data)}")
    values = dict(zip(names, (float(x) for x in data), strict=True))
    missing = [k for k in required if k not in values]
    if missing:
        raise ConversionError("missing_key", f"{what} has no {missing}")
    return values


JOINT_FLOW_PREFIX = "joint_flow/"
_FLOW_FLOATS = ("demand_flow_before", "demand_flow_after", "q_f", "q_max", "q_leak", "k_n",
                "scale", "compute_time", "manipulability")
_FLOW_BOOLS = ("saturated", "fallback")


class ResolvedStep(Protocol):
    """What `FlowEstimate.from_resolution` reads of a resolved step
    (`hydroarm_control.resolution.Resolution` is one; the contract does not import it)."""

    @property
    def method(self) -> str: ...
    @property
    def demand_flow_before(self) -> float: ...
    @property
    def demand_flow_after(self) -> float: ...
    @property
    def flow_scale(self) -> float: ...
    @property
    def scale(self) -> float: ...
    @property
    def saturated(self) -> bool: ...
    @property
    def compute_time(self) -> float: ...
    @property
    def manipulability(self) -> float: ...
    @property
    def fallback(self) -> bool: ...
    @property
    def joint_flows(self) -> FloatArray: ...


@dataclass(frozen=True, eq=False, kw_only=True)
class FlowEstimate(_Record):
    """The flow optimizer's estimate for one step (eqs 17-22), flows [m^3/s], time [s].

    Keyword-only; `from_resolution` builds it from a resolved step and `idle` for a step that
    commands no motion. The fields are the flow_estimate keys (FLOW_ESTIMATE_KEYS), whose
    meaning depends on the method for `k_n` (`Resolution.flow_scale`: for `optimal` the QP's
    task scale, not eq 20's k_n) and `demand_flow_before` (for `optimal` the pseudo-inverse's
    demand); docs/resolution.md, "What a Resolution says".
    """

    stamp_ns: int
    method: str
    demand_flow_before: float
    demand_flow_after: float
    q_f: float
    q_max: float
    q_leak: float
    k_n: float
    scale: float
    saturated: bool
    compute_time: float
    manipulability: float
    fallback: bool
    joint_names: tuple[str, ...]
    joint_flows: FloatArray

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        if not isinstance(self.method, str) or not self.method:
            raise ConversionError("bad_value", f"method {self.method!r} must be a name")
        for key in _FLOW_FLOATS:
            _set(self, key, _finite(getattr(self, key), key))
        for key in _FLOW_BOOLS:
            _set(self, key, bool(getattr(self, key)))
        names = _names(self.joint_names)
        _set(self, "joint_names", names)
        _set(self, "joint_flows", _frozen(self.joint_flows, len(names), "joint flows"))

    @classmethod
    def from_resolution(cls, resolution: ResolvedStep, *, stamp_ns: int, q_f: float,
                        q_max: float, q_leak: float, joint_names: Sequence[str],
                        joint_flows: FloatArray | None = None,
                        demand_flow_after: float | None = None) -> FlowEstimate:
        """The estimate of one resolved step with the supply settings it ran under [m^3/s].

        `joint_flows` and `demand_flow_after` replace the resolution's when the velocity
        commanded differs from the resolved one (flow_optimizer clips it to the limits)."""
        return cls(
            stamp_ns=stamp_ns, method=resolution.method,
            demand_flow_before=resolution.demand_flow_before,
            demand_flow_after=(resolution.demand_flow_after if demand_flow_after is None
                               else demand_flow_after),
            q_f=q_f, q_max=q_max, q_leak=q_leak, k_n=resolution.flow_scale,
            scale=resolution.scale, saturated=resolution.saturated,
            compute_time=resolution.compute_time, manipulability=resolution.manipulability,
            fallback=resolution.fallback, joint_names=tuple(joint_names),
            joint_flows=resolution.joint_flows if joint_flows is None else joint_flows)

    @classmethod
    def idle(cls, *, stamp_ns: int, method: str, q_f: float, q_max: float, q_leak: float,
             joint_names: Sequence[str], compute_time: float = 0.0) -> FlowEstimate:
        """A step that commands no motion: every joint flow 0, the demand the leakage Q_l
        (eq 17), no correction (k_n 1) and no endpoint motion (scale 0)."""
        return cls(stamp_ns=stamp_ns, method=method, demand_flow_before=q_leak,
                   demand_flow_after=q_leak, q_f=q_f, q_max=q_max, q_leak=q_leak, k_n=1.0,
                   scale=0.0, saturated=False, compute_time=compute_time, manipulability=0.0,
                   fallback=False, joint_names=tuple(joint_names),
                   joint_flows=np.zeros(len(joint_names)))

    @classmethod
    def from_msg(cls, msg: DiagnosticArray, names: Sequence[str] | None = None) -> FlowEstimate:
        what = "flow_estimate"
        stamp, values = _one_status(msg, what)
        flows = {k[len(JOINT_FLOW_PREFIX):]: v for k, v in values.items()
                 if k.startswith(JOINT_FLOW_PREFIX)}
        joint_names = tuple(names) if names is not None else tuple(flows)
        order = _order(list(flows), joint_names)
        keys = list(flows)
        picked = keys if order is None else [keys[i] for i in order]
        flow_values = [_float(values, JOINT_FLOW_PREFIX + k, what) for k in picked]
        missing = [k for k in FLOW_ESTIMATE_KEYS if k not in values]
        if missing:
            raise ConversionError("missing_key", f"{what} has no keys {missing}")
        # every field by its key: the parser does not depend on the order of the fields
        floats = {k: _float(values, k, what) for k in _FLOW_FLOATS}
        return cls(stamp_ns=stamp, method=_get(values, "method", what),
                   saturated=_bool(values, "saturated", what),
                   fallback=_bool(values, "fallback", what), joint_names=joint_names,
                   joint_flows=np.array(flow_values), **floats)

    def to_msg(self, name: str = "flow_estimate") -> DiagnosticArray:
        items: list[tuple[str, object]] = [(k, getattr(self, k)) for k in FLOW_ESTIMATE_KEYS]
        items += [(JOINT_FLOW_PREFIX + n, float(q)) for n, q in
                  zip(self.joint_names, self.joint_flows, strict=True)]
        level = DiagnosticStatus.WARN if self.saturated else DiagnosticStatus.OK
        lpm = 60_000.0
        message = (f"{self.method}: demand {self.demand_flow_before * lpm:.2f} -> "
                   f"{self.demand_flow_after * lpm:.2f} L/min, k_n {self.k_n:.3f}")
        return _array(self.stamp_ns, [_status(name, level, message, items)])

    def to_values_msg(self) -> Float64MultiArray:
        """flow_values: the numbers of `to_msg()` as one plottable array (FLOW_VALUES_LAYOUT)."""
        return values_msg(FLOW_VALUES_LAYOUT, [_layout_value(self, k) for k in FLOW_VALUES_LAYOUT])

    def to_joint_flows_msg(self, velocity: Sequence[float] | FloatArray | None = None
                           ) -> JointState:
        """joint_flows: effort = the per-joint flow of eq 19 [m^3/s], velocity = the commanded
        joint velocity q_dot [rad/s] it was computed from (omitted when None)."""
        msg = JointState()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.name = list(self.joint_names)
        if velocity is not None:
            msg.velocity = _to_array(_frozen(velocity, len(self.joint_names), "joint velocity"))
        msg.effort = _to_array(self.joint_flows)
        return msg


@dataclass(frozen=True, eq=False, kw_only=True)
class HpsState(_Record):
    """Pump station (HPS) state: pressures [Pa], flows [m^3/s], energy of eq 38 [J];
    keyword-only (seven numbers in a row are easy to swap)."""

    stamp_ns: int
    supply_pressure: float
    pressure_setpoint: float
    pump_flow: float
    relief_flow: float
    energy: float
    q_max: float

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        for key in HPS_STATE_KEYS:
            _set(self, key, _finite(getattr(self, key), key))

    @classmethod
    def from_msg(cls, msg: DiagnosticArray) -> HpsState:
        stamp, values = _one_status(msg, "hps_state")
        return cls(stamp_ns=stamp, **{k: _float(values, k, "hps_state") for k in HPS_STATE_KEYS})

    def to_msg(self, name: str = "hps_state") -> DiagnosticArray:
        items = [(k, getattr(self, k)) for k in HPS_STATE_KEYS]
        message = (f"{self.supply_pressure / 1e6:.2f} MPa, {self.pump_flow * 60_000.0:.2f} "
                   "L/min")
        return _array(self.stamp_ns, [_status(name, DiagnosticStatus.OK, message, items)])

    def to_values_msg(self) -> Float64MultiArray:
        """hps_values: the numbers of `to_msg()` as one plottable array (HPS_VALUES_LAYOUT)."""
        return values_msg(HPS_VALUES_LAYOUT, [_layout_value(self, k) for k in HPS_VALUES_LAYOUT])

    @classmethod
    def from_values_msg(cls, msg: Float64MultiArray) -> HpsState:
        values = named_values(msg, HPS_VALUES_LAYOUT, "hps_values")
        return cls(stamp_ns=values_stamp_ns(values), **{k: values[k] for k in HPS_STATE_KEYS})


@dataclass(frozen=True, eq=False)
class TargetSchedule(_Record):
    """Stamps [ns] at which target_generator publishes a target point: start..end inclusive
    (`end_ns` None: no end). Lets the planner wait for the target of a step in lock-step."""

    stamp_ns: int
    start_ns: int
    end_ns: int | None

    def __post_init__(self) -> None:
        _set(self, "stamp_ns", _check_stamp(self.stamp_ns))
        _set(self, "start_ns", _check_stamp(self.start_ns))
        if self.end_ns is not None:
            end = _check_stamp(self.end_ns)
            if end < self.start_ns:
                raise ConversionError("bad_value", f"schedule ends ({end} ns) before it starts "
                                                   f"({self.start_ns} ns)")
            _set(self, "end_ns", end)

    def contains(self, stamp_ns: int) -> bool:
        return stamp_ns >= self.start_ns and (self.end_ns is None or stamp_ns <= self.end_ns)

    @classmethod
    def from_msg(cls, msg: DiagnosticArray) -> TargetSchedule:
        what = "target_schedule"
        stamp, values = _one_status(msg, what)
        start = _float(values, "start_time", what)
        end = _float(values, "end_time", what, finite=False)
        if start < 0.0 or end < 0.0:
            raise ConversionError("bad_value", f"{what} times must be >= 0")
        return cls(stamp, seconds_to_ns(start), None if math.isinf(end) else seconds_to_ns(end))

    def to_msg(self, name: str = "target_schedule") -> DiagnosticArray:
        end = math.inf if self.end_ns is None else ns_to_seconds(self.end_ns)
        items = [("start_time", ns_to_seconds(self.start_ns)), ("end_time", end)]
        return _array(self.stamp_ns, [_status(name, DiagnosticStatus.OK,
                                              f"targets {items[0][1]} s .. {end} s", items)])


# ------------------------------------------------------------------------------------------
# Small messages


def status_msg(code: Status | int) -> Int8:
    return Int8(data=int(Status(code)))


def status_from_msg(msg: Int8) -> Status:
    try:
        return Status(int(msg.data))
    except ValueError:
        raise ConversionError("bad_value", f"unknown status code {msg.data}") from None


def clock_msg(stamp_ns: int) -> Clock:
    msg = Clock()
    msg.clock = ns_to_stamp(stamp_ns)
    return msg


def clock_from_msg(msg: Clock) -> int:
    return stamp_to_ns(msg.clock)


LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
          "error": DiagnosticStatus.ERROR, "stale": DiagnosticStatus.STALE}


def health_msg(stamp_ns: int, name: str, level: Literal["ok", "warn", "error", "stale"],
               message: str, values: Mapping[str, Any]) -> DiagnosticArray:
    """A node's health on /diagnostics: one DiagnosticStatus `name` with its counters."""
    return _array(stamp_ns, [_status(name, LEVELS[level], message, values.items())])


def health_values(msg: DiagnosticArray, name: str) -> dict[str, str] | None:
    """The KeyValues of the status called `name` in a /diagnostics message (None if absent)."""
    for st in msg.status:
        if st.name == name:
            return _key_values(st)
    return None
