"""Joint PID with velocity feed-forward and anti-windup: joint setpoints -> valve commands.

Per joint i (Section 4.1: the target computer turns desired joint positions into servo-valve
signals with the Table 3 PID gains):

    e = q_set - q                                    [rad]
    u = kp e + ki int(e) dt + kd (q_dot_set - q_dot) + u_ff,   clamped to [-1, 1]
    u_ff = g_ff sign(q_dot_set) Q_i(q_set, q_dot_set) / Q_ff,i

Q_i is the joint's flow of eq 19 (direction-dependent area A_i1 / A_i2 times f_i(q) of eq 11,
so the feed-forward follows the cylinder velocity) and Q_ff,i the valve flow at full command the
controller assumes (config `pid.gains[].ff_flow_lpm`; 0 turns the feed-forward off). The
derivative acts on the measured velocity error, so no position differencing amplifies noise.

Units of Table 3 (`pid.units`): `percent_per_degree` reads P, I, D as percent of full valve
opening per degree of error (per degree-second, per degree/second); in SI that is
kp = P / 100 * 180 / pi [1/rad] (the same for I and D). `per_radian` takes them as SI.

Gain schedule (`hydroarm_control.valve_control.schedule`): P, I and D of joint i are scaled by
s_i(q) in (0, 1] at the measured pose, so that every pose keeps the hold margin the loop has at
the start pose; where the rod-side chamber is small and the inertia large (joint 2 near its upper
limit with the arm stretched) the Table 3 gains would drive a sustained 7-14 Hz limit cycle.
s_i = 1 at the start pose and wherever the margin index is at least as large: there the gains
are exactly the configured (Table 3) ones. The integral accumulates s_i e dt, so a changing s_i
never makes the I term jump:

    u = s (kp e + kd (q_dot_set - q_dot)) + ki int(s e) dt + u_ff

Anti-windup: conditional integration (the integral does not grow while the output is saturated
in the direction the error pushes) plus a hard bound on the I term (`pid.integral_limit`).
Bad inputs never produce a bad command: a joint whose inputs are NaN/inf gets command 0 (valve
closed, the joint holds) and is counted in `rejected_inputs`; wrong shapes raise InputError.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import HydroarmConfig, PidConfig, load_config
from hydroarm_control.model.errors import InputError
from hydroarm_control.valve_control.schedule import HoldMarginSchedule

PERCENT_PER_DEGREE = 180.0 / math.pi / 100.0  # (percent/deg) -> (1/rad)


_A = TypeVar("_A", bound=NDArray[Any])


def _ro(a: _A) -> _A:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PidParams:
    """Gains in SI: command per rad, per (rad s), per (rad/s); flows in m^3/s."""

    kp: FloatArray  # [1/rad]
    ki: FloatArray  # [1/(rad s)]
    kd: FloatArray  # [s/rad]
    ff_flow: FloatArray  # [m^3/s] flow at full command assumed by the feed-forward (0 = off)
    ff_gain: float  # [-]
    integral_limit: float  # [-] largest |I term|
    schedule_floor: FloatArray | None = None  # [-] per joint (valve_control.schedule; 0: off)
    schedule_dead_volume: FloatArray | None = None  # [m^3] per joint, for the schedule

    @classmethod
    def from_config(cls, pid: PidConfig) -> PidParams:
        scale = PERCENT_PER_DEGREE if pid.units == "percent_per_degree" else 1.0
        g = pid.gains
        return cls(
            kp=_ro(np.array([x.p for x in g]) * scale),
            ki=_ro(np.array([x.i for x in g]) * scale),
            kd=_ro(np.array([x.d for x in g]) * scale),
            ff_flow=_ro(np.array([x.ff_flow for x in g])),
            ff_gain=pid.feedforward_gain,
            integral_limit=pid.integral_limit,
            schedule_floor=_ro(np.array([x.schedule_floor for x in g])),
            schedule_dead_volume=_ro(np.array([x.schedule_dead_volume for x in g])),
        )


@dataclass(frozen=True)
class PidTerms:
    """The parts of the last command, for diagnostics and tests (valve command units)."""

    p: FloatArray
    i: FloatArray
    d: FloatArray
    ff: FloatArray
    command: FloatArray
    saturated: NDArray[np.bool_]
    schedule: FloatArray | None = None  # gain factors s_i(q) of the step


class JointPid:
    """Stateful PID for all joints (one integrator each); ROS-free, one instance per loop."""

    def __init__(self, params: PidParams, model: ArmModel) -> None:
        self.params = params
        self.model = model
        self.n = model.n
        if params.kp.shape != (self.n,):
            raise InputError(f"PID gains for {params.kp.shape[0]} joints, model has {self.n}")
        zeros = np.zeros(self.n)
        self.schedule = HoldMarginSchedule(
            model, zeros if params.schedule_floor is None else params.schedule_floor,
            zeros if params.schedule_dead_volume is None else params.schedule_dead_volume,
            model.config.planner.start_joints)
        self.rejected_inputs = 0
        self.reset()

    @classmethod
    def from_config(cls, config: HydroarmConfig | None = None,
                    model: ArmModel | None = None) -> JointPid:
        """From `config.pid` (default: the shipped config); `model` gives f_i(q) and areas."""
        if model is None:
            model = ArmModel(config if config is not None else load_config())
        cfg = config if config is not None else model.config
        return cls(PidParams.from_config(cfg.pid), model)

    def reset(self) -> None:
        """Zero the integrators (start of a run, or after a pause)."""
        self.integral = np.zeros(self.n)  # [rad s] int(s e) dt
        self.last: PidTerms | None = None

    def feedforward(self, q_set: FloatArray, qdot_set: FloatArray) -> FloatArray:
        """u_ff = g_ff sign(q_dot_set) Q_i / Q_ff,i with Q_i of eq 19 at (q_set, q_dot_set)."""
        p = self.params
        flows = self.model.cylinders.joint_flows(q_set, qdot_set)
        on = p.ff_flow > 0.0
        ratio = np.divide(flows, p.ff_flow, out=np.zeros(self.n), where=on)
        return p.ff_gain * np.sign(qdot_set) * ratio

    def update(self, q_set: object, qdot_set: object, q: object, qdot: object,
               dt: float) -> FloatArray:
        """Valve commands in [-1, 1] for one control period dt [s]."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise InputError(f"dt must be a positive finite time [s], got {dt!r}")
        arrays = [self._vector(v, name) for v, name in (
            (q_set, "q_set"), (qdot_set, "qdot_set"), (q, "q"), (qdot, "qdot"))]
        good = np.logical_and.reduce([np.isfinite(a) for a in arrays])
        if not good.all():
            self.rejected_inputs += 1
        qs, vs, qm, vm = (np.where(good, a, 0.0) for a in arrays)
        p = self.params
        err = qs - qm
        gain = self.schedule.factor(qm)
        u_p = gain * p.kp * err
        u_d = gain * p.kd * (vs - vm)
        u_ff = self.feedforward(qs, vs)
        # conditional integration: integrate unless saturated in the error's direction
        trial = self.integral + gain * err * dt
        u_i = np.clip(p.ki * trial, -p.integral_limit, p.integral_limit)
        raw = u_p + u_i + u_d + u_ff
        winding = (np.abs(raw) > 1.0) & (np.sign(raw) == np.sign(err))
        keep = np.where(winding, self.integral, trial)
        # the stored integral never exceeds what the I-term bound can use
        with np.errstate(divide="ignore", invalid="ignore"):
            bound = np.where(p.ki > 0.0, p.integral_limit / p.ki, np.inf)
        self.integral = np.where(good, np.clip(keep, -bound, bound), self.integral)
        u_i = np.clip(p.ki * self.integral, -p.integral_limit, p.integral_limit)
        raw = u_p + u_i + u_d + u_ff
        cmd = np.where(good, np.clip(raw, -1.0, 1.0), 0.0)
        self.last = PidTerms(p=_ro(u_p), i=_ro(u_i), d=_ro(u_d), ff=_ro(u_ff),
                             command=_ro(cmd.copy()), saturated=_ro(np.abs(raw) > 1.0),
                             schedule=_ro(gain))
        return cmd

    def _vector(self, value: object, name: str) -> FloatArray:
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InputError(f"{name} must be {self.n} numbers, got {value!r}") from err
        if arr.shape != (self.n,):
            raise InputError(f"{name} must have shape ({self.n},), got shape {arr.shape}")
        return arr


__all__ = ["PERCENT_PER_DEGREE", "JointPid", "PidParams", "PidTerms"]
