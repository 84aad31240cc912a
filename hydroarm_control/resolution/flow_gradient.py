"""Flow consumption rates at one q, the flow gradient of eq 29 and the flows of eq 19.

The flow index of eq 26 is H = sum_i Q_i(q_i, q_dot_i) + Q_l with Q_i = G_i |q_dot_i| (eq 19).
Its gradient with respect to the joint *velocities* (eqs 28-29) is

    dH/dq_dot_i = f_i(q_i) A_i = G_i                       [m^3/rad]

where A_i is the area of the chamber the motion fills: A_i1 (rodless) when the cylinder extends,
A_i2 (rod side) when it retracts. hydroarm takes the direction from the special solution
q_s = J+ xdot (the velocity K multiplies in eq 30), so K grad H = k q_s_i G_i(sign q_s_i).

`FlowRates.at(cylinders, q)` evaluates f_i(q_i) once per control step and then serves both the
gradient and the flows of any number of candidate velocities, with the same direction convention
as `CylinderGeometry` (extension when f_i q_dot_i >= 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hydroarm_control.model.cylinders import CylinderGeometry

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FlowRates:
    """f_i(q_i) and both FCRs G_i = |f_i| A_i of eq 16 at one joint position (SI)."""

    ratio: FloatArray  # f_i(q_i) of eq 11 [m/rad linear, 1 swing]
    extend: FloatArray  # |f_i| A_i1 [m^3/rad]
    retract: FloatArray  # |f_i| A_i2 [m^3/rad]

    @classmethod
    def at(cls, cylinders: CylinderGeometry, q: FloatArray) -> FlowRates:
        f = cylinders.velocity_ratios(q)
        af = np.abs(f)
        return cls(ratio=f, extend=af * cylinders.area_extend, retract=af * cylinders.area_retract)

    def gradient(self, qdot: FloatArray) -> FloatArray:
        """Eq 29: grad H_i = G_i with the area of the direction of `qdot` [m^3/rad]."""
        return np.where(self.ratio * qdot >= 0.0, self.extend, self.retract)

    def joint_flows(self, qdot: FloatArray) -> FloatArray:
        """Eq 19: Q_i = G_i |q_dot_i| >= 0 [m^3/s]."""
        return self.gradient(qdot) * np.abs(qdot)
