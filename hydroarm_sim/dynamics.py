"""Rigid-body dynamics of the arm with Pinocchio, from the same model as the controller.

M(q) q_ddot + b(q, q_dot) = tau,  b = C(q, q_dot) q_dot + g(q)

`ArmDynamics` evaluates M (CRBA, plus the reflected actuator inertia on the diagonal) and b
(RNEA with zero acceleration, i.e. `nonLinearEffects`) at the plant's dynamics update rate; the
masses are the ASSUMED ones of config/hydroarm.yaml `dynamics_assumed` (through the URDF).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel


class ArmDynamics:
    """Mass matrix and bias torques of the arm; one instance per plant (own Pinocchio data)."""

    def __init__(self, model: ArmModel, reflected_inertia: FloatArray) -> None:
        self.model = model.pin_model
        self.data = self.model.createData()
        self.armature = np.asarray(reflected_inertia, dtype=np.float64).copy()

    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """M(q) + diag(reflected inertia) [kg m^2], symmetric."""
        m = pin.crba(self.model, self.data, q)
        m = np.triu(m) + np.triu(m, 1).T
        m[np.diag_indices_from(m)] += self.armature
        return m

    def bias(self, q: FloatArray, qdot: FloatArray) -> FloatArray:
        """b(q, q_dot) = C q_dot + g [N m]."""
        return pin.nonLinearEffects(self.model, self.data, q, qdot).copy()

    def gravity(self, q: FloatArray) -> FloatArray:
        """g(q) [N m]: the torque that holds the arm still."""
        return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
