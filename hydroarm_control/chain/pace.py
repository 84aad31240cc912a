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

Pump pace (teleop): under teleop near the end of the reach the pseudo-inverse (eq 14) and the
flow optimisation (eq 34) ask for up to 3.5x the pump's Q_max (scripts/teleop_limits.py sim,
"own Q_d max"). The pump then delivers Q_max, the plant shares it among the valves by their loads
rather than by the joint velocities, and the endpoint leaves the commanded line (85.9 mm and
209.1 mm measured). By design: the paper's Section 4.3 shows exactly this for eq 14, and the
Section 4 runs keep it. An operator, though, expects the arm to go where the stick points with
any method. So while teleop is in force (`TeleopSpan`: from the first teleop step to the end of
the planner's ramp after it), a step whose joint flows exceed Q_f is slowed by the eq 20
coefficient of its own joint flows, k = `pump_factor` = min(1, Q_f / Q_n) (eq 19 flows, eq 18
sum): the optimizer core solves the task again at k xdot (so the resolution still holds the
acceleration and braking limits; a uniform scaling of q_dot alone was held back by a braking
joint) and scales what is left of k uniformly. The demand is then at most Q_f + Q_l <= Q_max
(eq 23) and J q_dot stays along xdot (eq 24), as the valve pace keeps it. For the
anti-saturating methods (eqs 20-21 already applied, the optimal method's flow constraint) k is
1 but where their limit handling lifts a step above Q_f. It is the eq 20-24 correction applied
after any method, only in teleop; `OptimizerSettings.pump_pace` (resolution.teleop_pump_pace,
node parameter `pump_pace`) switches it; the experiments switch it off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hydroarm_control.resolution.flow_cap import correction_coefficient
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


def pump_factor(joint_flows: FloatArray, q_f: float) -> float:
    """Eq 20 for the step's joint flows Q_i (eq 19) [m^3/s]: k = min(1, Q_f / sum Q_i), the
    factor on every joint velocity that keeps the demand within Q_f + Q_l (eqs 21-23)."""
    return correction_coefficient(float(np.sum(joint_flows)), q_f)


@dataclass
class TeleopSpan:
    """Whether a step belongs to teleop: from a teleop step until the planner's acceleration
    ramp after it (the ramp to zero or the blend back to the target stream) has ended."""

    active: bool = False

    def update(self, source: str, ramping: bool) -> bool:
        """`source` of the planner's step ("teleop", "target", ...), `ramping`: its
        acceleration limit is still engaged after the step."""
        self.active = source == "teleop" or (self.active and ramping)
        return self.active
