"""Pose-dependent PID gain schedule: every pose keeps the hold margin of the start pose.

Why (docs/stability.md has the measurements): holding still, joint 2's loop (Table 3: P = 42 %
per degree) is a valve-controlled cylinder with a lightly damped hydraulic resonance. How much P
gain it takes before a disturbance of a degree or two (the end of a teleop segment) ends in a
sustained 7-14 Hz limit cycle depends on the pose. Measured over 32 poses (the largest P scale
from which +-2 deg kicks still decay), that critical gain follows

    rho_i(q) = V_B,i(q) / M_ii(q)        [m^3 / (kg m^2)]

within 9 % (log std; at worst 22 % below its ratio at the start pose): V_B the rod-side chamber
volume (the dead volume plus A_i2 times the stroke left to full extension: it shrinks as the
cylinder extends, so its pressure swings hardest and it cavitates first), M_ii the joint's
inertia (the arm stretched out, joint 4 near 0, raises it by a quarter to a third). Between the
start pose (q2 = -30 deg, q4 = 60 deg) and joint 2 near its upper limit with the arm stretched,
rho_2 falls to a fifth, and the Table 3 gain, which has a margin of 1.46 at the start pose, is
three times the critical one.

The schedule scales P, I and D of joint i by

    s_i(q) = min(1, rho_i(q) / (floor_i rho_i(q_start)))

so the gains are exactly the configured (Table 3) ones at the start pose and wherever rho_i is at
least as large, and elsewhere fall in proportion: the loop keeps the start pose's margin at
every pose (less the fit's error). `floor_i` = 0 turns the schedule off for joint i (s_i = 1).
Config: `pid.gains[].schedule_floor` and `schedule_dead_volume_cm3` (the controller's value of
the rod-side dead volume: cylinder clearance plus hose, the same assumption as config/sim.yaml's).

M_ii comes from the controller's own model (Pinocchio CRBA on the assumed masses of
config/hydroarm.yaml `dynamics_assumed`); the plant's small reflected actuator inertia is left
out. Swing cylinders (no rod side) use V_B = the dead volume, so rho_i = V_0 / M_ii.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.errors import InputError


def _vector(values: Sequence[float] | FloatArray, n: int, what: str) -> FloatArray:
    v = np.asarray(values, dtype=np.float64)
    if v.shape != (n,) or not np.all(np.isfinite(v)) or np.any(v < 0.0):
        raise InputError(f"{what} must be {n} finite numbers >= 0, got {values!r}")
    return v


class HoldMarginSchedule:
    """Gain factors s_i(q) in (0, 1] from the hold-margin index rho_i(q) (module docstring)."""

    def __init__(self, model: ArmModel, floors: Sequence[float] | FloatArray,
                 dead_volumes: Sequence[float] | FloatArray, reference_pose: object) -> None:
        self.model = model
        self._data = model.pin_model.createData()  # own workspace: no state shared with others
        self.floors = _vector(floors, model.n, "schedule floors")
        self.dead_volumes = _vector(dead_volumes, model.n, "schedule dead volumes [m^3]")
        on = self.floors > 0.0
        if np.any(on & (self.dead_volumes <= 0.0)):
            raise InputError("a scheduled joint needs a dead volume > 0 "
                             f"(floors {self.floors.tolist()}, volumes "
                             f"{self.dead_volumes.tolist()})")
        q_ref = np.asarray(reference_pose, dtype=np.float64)
        if q_ref.shape != (model.n,) or not np.all(np.isfinite(q_ref)):
            raise InputError(f"reference pose must be {model.n} finite angles [rad]")
        geo = model.cylinders
        self._linear = geo.linear.astype(bool)
        self._l_full = geo.lengths(model.upper)  # cylinder length at full extension [m]
        self.reference_pose = q_ref
        self.active = bool(np.any(on))
        self.reference = np.where(on, self.floors * self.index(q_ref), 0.0)

    def rod_volumes(self, q: FloatArray) -> FloatArray:
        """V_B,i(q) [m^3]: dead volume + A_i2 (l(q_upper) - l(q)); the dead volume for swing."""
        geo = self.model.cylinders
        left = np.maximum(self._l_full - geo.lengths(q), 0.0)
        return self.dead_volumes + np.where(self._linear, geo.area_retract * left, 0.0)

    def index(self, q: object) -> FloatArray:
        """rho_i(q) = V_B,i(q) / M_ii(q) [m^3 / (kg m^2)] for every joint."""
        qv = np.asarray(q, dtype=np.float64)
        mass = pin.crba(self.model.pin_model, self._data, qv)
        return self.rod_volumes(qv) / np.diag(mass)

    def factor(self, q: object) -> FloatArray:
        """s_i(q) = min(1, rho_i(q) / rho_i,ref), 1 where the schedule is off."""
        n = self.model.n
        if not self.active:
            return np.ones(n)
        on = self.reference > 0.0
        ratio = np.divide(self.index(q), self.reference, out=np.ones(n), where=on)
        return np.minimum(1.0, ratio)


__all__ = ["HoldMarginSchedule"]
