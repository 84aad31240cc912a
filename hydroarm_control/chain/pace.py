"""Valve pace: the task runs at the pace of a joint whose valve is at full opening (issue 11).

The optimizer integrates its position setpoint at the commanded joint velocity. A joint whose
valve is already at full opening cannot follow that: its flow at the load it meets is less than
the feed-forward assumes (`pid.gains[].ff_flow_lpm`, a typical load), so it falls behind its
setpoint while the other joints keep their pace. Two things then go wrong, both measured on the
-z teleop segment (scripts/teleop_release.py): the arm's joint velocities are no longer the
task-consistent ones, and the position error the lagging joint accumulated is closed by the PID
at full valve after the command has slowed down (after a stick release the endpoint ran at up to
1.28x the commanded speed, joint 4 3.4 deg behind).

`ValvePace` keeps the task consistent instead, by time scaling (the path is kept, the speed
falls): each step it predicts the valve command of the previous setpoint with the controller's
own law (`JointPid`: P and D on the errors, the eq 19 feed-forward; the I term is bounded and
left out), and for a joint whose predicted command is at full opening in the direction it moves
and which lags its setpoint, it measures the share of the commanded velocity the joint achieved.
The pace is the smallest such share; the optimizer scales the resolved joint velocity by it
(J k q_dot = k s xdot: the direction kept; a scaling towards 0 stays inside every speed, valve
and position limit; `paced_factor` keeps the change within the acceleration limits), so every
joint slows together to what the slowest saturated valve delivers. Without a saturated
valve the pace recovers by `recovery` per step up to 1: where no valve saturates (the Section 4
circles of the anti-saturating methods) nothing changes. Where the pump itself is short (the
method's demand above Q_max in the last `pump_hold_steps`: the paper's eq 14 and eq 34 in
Section 4.3) the pace is not applied either: that shortfall and the catch-up after it are what
eqs 20-21 are for, and the paper's methods stay as they are there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hydroarm_control.valve_control import JointPid

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PaceSettings:
    recovery: float = 0.02  # pace regained per step without a saturated valve [-]
    floor: float = 0.2  # the pace never falls below this [-] (a stuck valve is not a stop)
    saturation: float = 0.98  # |predicted command| at or above this is full opening [-]
    # Steps after the method's demand last exceeded Q_max during which the pace stays off:
    # a joint that lags then lags for want of pump flow (and catches up after), the case of the
    # paper's Section 4.3 that eqs 20-21 answer; the pace must not change it.
    pump_hold_steps: int = 200


class ValvePace:
    """The task's pace in [floor, 1] (module docstring); `update` once per optimizer step."""

    def __init__(self, pid: JointPid, settings: PaceSettings | None = None) -> None:
        self.pid = pid
        self.settings = settings or PaceSettings()
        self.pace = 1.0
        self._saturated: NDArray[np.bool_] | None = None  # per joint, of the last setpoint
        self._commanded: FloatArray | None = None  # the last setpoint's velocity [rad/s]
        self._since_pump_short = self.settings.pump_hold_steps  # steps

    def reset(self) -> None:
        self.pace = 1.0
        self._saturated = None
        self._commanded = None

    def update(self, qdot_measured: FloatArray, pump_short: bool) -> float:
        """The pace for this step from the joints' measured velocities [rad/s]; `pump_short`:
        the method's demand exceeded Q_max at the last step."""
        s = self.settings
        self._since_pump_short = 0 if pump_short else self._since_pump_short + 1
        sat, cmd = self._saturated, self._commanded
        shares = []
        if sat is not None and cmd is not None and self._since_pump_short >= s.pump_hold_steps:
            for i in np.flatnonzero(sat):
                if abs(cmd[i]) > 1e-9:
                    shares.append(min(max(float(qdot_measured[i] / cmd[i]), 0.0), 1.0))
        if shares:
            # the pace that would have given the commanded velocity the joint achieved
            self.pace = max(s.floor, min(1.0, self.pace * min(shares)))
        else:
            self.pace = min(1.0, self.pace + s.recovery)
        return self.pace

    def after_step(self, q_set: FloatArray, qdot_set: FloatArray, q: FloatArray,
                   qdot: FloatArray) -> None:
        """Remember which valves the controller will open fully for this setpoint."""
        p = self.pid.params
        gain = self.pid.schedule.factor(q)
        err = q_set - q
        u = gain * p.kp * err + gain * p.kd * (qdot_set - qdot) + \
            self.pid.feedforward(q_set, qdot_set)
        moving = np.abs(qdot_set) > 1e-9
        self._saturated = moving & (np.abs(u) >= self.settings.saturation) & \
            (np.sign(u) == np.sign(qdot_set)) & (np.sign(err) == np.sign(qdot_set))
        self._commanded = np.array(qdot_set, dtype=float)


def paced_factor(qdot: FloatArray, previous: FloatArray | None, pace: float,
                 max_change: FloatArray) -> float:
    """The factor k in [pace, 1] applied to `qdot` [rad/s]: `pace`, or the least k that keeps
    every joint within `max_change` [rad/s] (its acceleration limit over a step) of `previous`
    (k = 1 does, as the resolution holds that limit; the feasible k form an interval)."""
    if previous is None:
        return pace
    k = pace
    for v, p, m in zip(qdot.tolist(), np.asarray(previous).tolist(), max_change.tolist(),
                       strict=True):
        if v > 0.0:
            k = max(k, (p - m) / v)
        elif v < 0.0:
            k = max(k, (p + m) / v)
    return min(k, 1.0)
