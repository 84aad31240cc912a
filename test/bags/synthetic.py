"""Synthetic runs with answers known in closed form, written as real bags.

Messages are serialised with rosbags' own serialiser (not hydroarm's encoders), so the reader and
the analysis are checked against an independent writer of the bytes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hydroarm_control.bags.schemas import typestore
from hydroarm_control.bags.writer import BagWriter
from hydroarm_msgs_py.topics import FLOW_VALUES_LAYOUT, HPS_VALUES_LAYOUT

LPM = 1e-3 / 60.0
PREFIX = "/hydroarm"
JOINTS = tuple(f"joint{i}" for i in range(1, 8))

_T = typestore()
Time = _T.types["builtin_interfaces/msg/Time"]
Header = _T.types["std_msgs/msg/Header"]
JointState = _T.types["sensor_msgs/msg/JointState"]
DiagnosticArray = _T.types["diagnostic_msgs/msg/DiagnosticArray"]
DiagnosticStatus = _T.types["diagnostic_msgs/msg/DiagnosticStatus"]
KeyValue = _T.types["diagnostic_msgs/msg/KeyValue"]
TwistStamped = _T.types["geometry_msgs/msg/TwistStamped"]
Twist = _T.types["geometry_msgs/msg/Twist"]
Vector3 = _T.types["geometry_msgs/msg/Vector3"]
Float64MultiArray = _T.types["std_msgs/msg/Float64MultiArray"]
MultiArrayLayout = _T.types["std_msgs/msg/MultiArrayLayout"]
MultiArrayDimension = _T.types["std_msgs/msg/MultiArrayDimension"]


def header(t_ns: int, frame: str = "base_link") -> object:
    return Header(stamp=Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id=frame)


def ser(msg: object) -> bytes:
    return bytes(_T.serialize_cdr(msg, msg.__msgtype__))  # type: ignore[attr-defined]


def joint_state(t_ns: int, q: Sequence[float], qdot: Sequence[float],
                effort: Sequence[float] | None = None) -> bytes:
    return ser(JointState(header=header(t_ns), name=list(JOINTS),
                          position=np.asarray(q, float), velocity=np.asarray(qdot, float),
                          effort=np.asarray(effort if effort is not None else [], float)))


def diagnostic(t_ns: int, name: str, values: dict[str, object]) -> bytes:
    def text(v: object) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        return v if isinstance(v, str) else repr(float(v))  # type: ignore[arg-type]

    kvs = [KeyValue(key=k, value=text(v)) for k, v in values.items()]
    return ser(DiagnosticArray(header=header(t_ns, ""), status=[DiagnosticStatus(
        level=0, name=name, message="", hardware_id="", values=kvs)]))


def values(t_ns: int, layout: Sequence[str], numbers: dict[str, object]) -> bytes:
    """A labelled Float64MultiArray (the contract's *_VALUES_LAYOUT convention)."""
    row = {"stamp_sec": t_ns // 10**9, "stamp_nanosec": t_ns % 10**9, **numbers}
    data = np.array([float(row[k]) for k in layout])  # type: ignore[arg-type]
    dim = MultiArrayDimension(label=",".join(layout), size=len(layout), stride=len(layout))
    return ser(Float64MultiArray(layout=MultiArrayLayout(dim=[dim], data_offset=0), data=data))


def twist(t_ns: int, v: Sequence[float]) -> bytes:
    return ser(TwistStamped(header=header(t_ns), twist=Twist(
        linear=Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2])),
        angular=Vector3(x=0.0, y=0.0, z=0.0))))


@dataclass
class Run:
    """Arrays of one synthetic run sampled at `t` [s]; None = topic not recorded."""

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    pump_flow: np.ndarray | None = None  # [m^3/s]
    pressure: float = 12e6
    measured_pressure: np.ndarray | None = None  # supply_pressure when it differs from the setting
    demand_after: np.ndarray | None = None
    demand_before: np.ndarray | None = None
    saturated: np.ndarray | None = None
    compute_time: np.ndarray | None = None
    setpoint_q: np.ndarray | None = None
    setpoint_qdot: np.ndarray | None = None
    xdot_cmd: np.ndarray | None = None
    method: str = "pseudo_inverse"
    run_info: dict[str, object] = field(default_factory=dict)
    # Which twin carries flow and pump numbers: the DiagnosticArrays (older bags), the numeric
    # arrays, or both with the DiagnosticArrays' numbers off by 3x (the numeric must win).
    numbers: str = "diagnostic"


def _off(numbers: dict[str, object], mode: str) -> dict[str, object]:
    """The DiagnosticArray's numbers, 3x off when the numeric twin is recorded as well."""
    if mode != "both":
        return numbers
    return {k: v * 3.0 if isinstance(v, float) and not isinstance(v, bool) else v
            for k, v in numbers.items()}


def write_run(path: Path, run: Run) -> Path:
    info = {"method": run.method, **run.run_info}
    with BagWriter(path, run_info=info) as w:
        js = w.add_topic(f"{PREFIX}/joint_states", "sensor_msgs/msg/JointState")
        chans: dict[str, int] = {}

        def ch(name: str, msgtype: str) -> int:
            if name not in chans:
                chans[name] = w.add_topic(f"{PREFIX}/{name}", msgtype)
            return chans[name]

        for i, t in enumerate(run.t):
            t_ns = int(round(t * 1e9))
            w.write(js, t_ns, joint_state(t_ns, run.q[i], run.qdot[i]))
            if run.setpoint_qdot is not None:
                sq = run.setpoint_q[i] if run.setpoint_q is not None else run.q[i]
                w.write(ch("joint_setpoint", "sensor_msgs/msg/JointState"), t_ns,
                        joint_state(t_ns, sq, run.setpoint_qdot[i]))
            if run.pump_flow is not None:
                hps = {"supply_pressure": run.pressure if run.measured_pressure is None
                       else run.measured_pressure[i], "pressure_setpoint": run.pressure,
                       "pump_flow": run.pump_flow[i], "relief_flow": 0.0, "energy": 0.0,
                       "q_max": 26.5 * LPM}
                if run.numbers != "numeric":
                    w.write(ch("hps_state", "diagnostic_msgs/msg/DiagnosticArray"), t_ns,
                            diagnostic(t_ns, "hps", _off(hps, run.numbers)))
                if run.numbers != "diagnostic":
                    w.write(ch("hps_values", "std_msgs/msg/Float64MultiArray"), t_ns,
                            values(t_ns, HPS_VALUES_LAYOUT, hps))
            if run.demand_after is not None:
                before = run.demand_before if run.demand_before is not None else run.demand_after
                sat = run.saturated if run.saturated is not None else np.zeros(len(run.t), bool)
                ct = (run.compute_time if run.compute_time is not None
                      else np.full(len(run.t), 1e-3))
                fe: dict[str, object] = {
                    "method": run.method, "demand_flow_before": before[i],
                    "demand_flow_after": run.demand_after[i], "q_f": 25 * LPM,
                    "q_max": 26.5 * LPM, "q_leak": 0.5 * LPM, "k_n": 1.0, "scale": 1.0,
                    "saturated": bool(sat[i]), "compute_time": ct[i], "manipulability": 0.1,
                    "fallback": False}
                if run.numbers != "diagnostic":
                    w.write(ch("flow_values", "std_msgs/msg/Float64MultiArray"), t_ns,
                            values(t_ns, FLOW_VALUES_LAYOUT, fe))
                if run.numbers != "numeric":
                    fe = _off(fe, run.numbers)
                    fe.update({f"joint_flow/{j}": 0.0 for j in JOINTS})
                    w.write(ch("flow_estimate", "diagnostic_msgs/msg/DiagnosticArray"), t_ns,
                            diagnostic(t_ns, "flow_optimizer", fe))
            if run.xdot_cmd is not None:
                w.write(ch("ee_velocity_cmd", "geometry_msgs/msg/TwistStamped"), t_ns,
                        twist(t_ns, run.xdot_cmd[i]))
    return path


def ik_path(model, points: np.ndarray, q0: Sequence[float] | None = None,  # type: ignore[no-untyped-def]
            walk: bool = True) -> np.ndarray:
    """Joint positions whose forward kinematics hit `points` (N, 3) to 1e-12 m (Newton with the
    pseudo-inverse, warm-started from the previous sample)."""
    q = np.radians([0, -30, 0, 60, 0, 0, 0]) if q0 is None else np.asarray(q0, float)
    out = np.empty((len(points), 7))
    start = model.tool_position(q)
    for a in np.linspace(0.0, 1.0, 40)[1:-1] if walk else ():  # Newton stays local
        q = ik_path(model, (start + a * (points[0] - start))[None, :], q, walk=False)[0]
    for i, p in enumerate(points):
        for _ in range(200):
            k = model.kinematics(q)
            err = p - k.position
            if np.linalg.norm(err) < 1e-12:
                break
            step = np.linalg.pinv(k.jacobian) @ err
            norm = np.linalg.norm(step)
            q = q + (step if norm < 0.2 else step * (0.2 / norm))  # long first moves in steps
        else:
            raise AssertionError(f"IK did not converge at point {i}: {p}")
        out[i] = q
    return out


def path_run(model, t: np.ndarray, path: Callable[[np.ndarray], np.ndarray], **kw) -> Run:  # type: ignore[no-untyped-def]
    """A run whose endpoint follows `path(t)` (N, 3) exactly."""
    pts = path(t)
    q = ik_path(model, pts)
    qdot = np.gradient(q, t, axis=0)
    return Run(t=t, q=q, qdot=qdot, **kw)


def still_run(t: np.ndarray, **kw) -> Run:  # type: ignore[no-untyped-def]
    q = np.tile(np.radians([0, -30, 0, 60, 0, 0, 0]), (len(t), 1))
    return Run(t=t, q=q, qdot=np.zeros_like(q), **kw)
