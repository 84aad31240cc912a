"""The arm: Pinocchio kinematics (eqs 1-3, 12-13) plus the cylinder and flow model (eqs 4-19).

`ArmModel` is the one object every layer shares: the controller's resolution methods, the
simulator's dynamics and the bag analysis all build it from the same `config/hydroarm.yaml`.
It is immutable from the outside; the Pinocchio `Data` work buffer inside is per instance, so use
one `ArmModel` per thread.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.config import HydroarmConfig, load_config
from hydroarm_control.model.cylinders import CylinderGeometry
from hydroarm_control.model.errors import InputError
from hydroarm_control.model.urdf import generate_urdf


def as_vector(value: object, n: int, name: str) -> FloatArray:
    """`value` as a finite float64 vector of length n, or InputError saying what is wrong."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"{name} must be {n} numbers, got {value!r}") from err
    if arr.shape != (n,):
        raise InputError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if not np.isfinite(arr).all():  # (the method form is several times faster per call)
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class Kinematics:
    """Tool position [m] and its 3x7 position Jacobian [m/rad] in the base frame at one q."""

    position: FloatArray
    jacobian: FloatArray


class ArmModel:
    """Kinematics and cylinder flows of the paper's 7-DOF hydraulic arm."""

    def __init__(self, config: HydroarmConfig) -> None:
        self.config = config
        self.n = len(config.joints)
        self.urdf = generate_urdf(config)
        self.pin_model: pin.Model = pin.buildModelFromXML(self.urdf)
        self.pin_data: pin.Data = self.pin_model.createData()
        self.tool_frame_id = self.pin_model.getFrameId(config.tool_frame)
        self.cylinders = CylinderGeometry.from_config(config)
        self.lower = np.array(config.lower_limits)
        self.upper = np.array(config.upper_limits)
        self.velocity_limits = np.array([j.velocity_limit for j in config.joints])
        self.acceleration_limits = np.array([j.acceleration_limit for j in config.joints])
        for a in (self.lower, self.upper, self.velocity_limits, self.acceleration_limits):
            a.setflags(write=False)
        self.joint_names = config.joint_names
        # Pinocchio orders joints as the URDF tree; ours is a chain in config order.
        pin_names = [self.pin_model.names[i] for i in range(1, self.pin_model.njoints)]
        if pin_names != list(self.joint_names):
            raise InputError(f"URDF joint order {pin_names} differs from config "
                             f"{self.joint_names}")

    @classmethod
    def from_config(cls, path: str | os.PathLike[str] | None = None) -> ArmModel:
        """Build from `config/hydroarm.yaml` (the shipped one when `path` is None)."""
        return cls(load_config(path))

    # ---- kinematics -------------------------------------------------------------------------

    def check_q(self, q: object) -> FloatArray:
        return as_vector(q, self.n, "q")

    def forward_kinematics(self, q: object) -> FloatArray:
        """Eq 3: the 4x4 homogeneous transform base_link -> tool0 [m]."""
        qv = self.check_q(q)
        pin.framesForwardKinematics(self.pin_model, self.pin_data, qv)
        return self.pin_data.oMf[self.tool_frame_id].homogeneous.copy()

    def tool_position(self, q: object) -> FloatArray:
        """x = f(q) of eq 12: the tool position in the base frame [m]."""
        qv = self.check_q(q)
        pin.framesForwardKinematics(self.pin_model, self.pin_data, qv)
        return self.pin_data.oMf[self.tool_frame_id].translation.copy()

    def position_jacobian(self, q: object) -> FloatArray:
        """J(q) of eq 13, the first three rows (Section 4.1): 3x7, base frame [m/rad]."""
        return self.task_jacobian(self.check_q(q)).copy()

    def task_jacobian(self, q: FloatArray) -> FloatArray:
        """`position_jacobian` for a `q` the caller has validated (`check_q`): the control
        step's hot path, without re-checking. Also updates the tool placement in `pin_data`."""
        jac = pin.computeFrameJacobian(
            self.pin_model, self.pin_data, q, self.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
        )
        return jac[:3]

    def kinematics(self, q: object) -> Kinematics:
        """Tool position and position Jacobian from one forward pass (what a control step
        needs)."""
        jac = self.task_jacobian(self.check_q(q))
        pos = self.pin_data.oMf[self.tool_frame_id].translation.copy()
        return Kinematics(position=pos, jacobian=jac.copy())

    # ---- cylinders and flows (eqs 4-19) -----------------------------------------------------

    def cylinder_lengths(self, q: object) -> FloatArray:
        """Eq 4: linear cylinder lengths l_i [m]; swing joints give their swing angle [rad]."""
        return self.cylinders.lengths(self.check_q(q))

    def velocity_ratios(self, q: object) -> FloatArray:
        """f_i(q_i) of eq 11 (gamma_i of eq 7 for linear joints) [m/rad or 1]."""
        return self.cylinders.velocity_ratios(self.check_q(q))

    def cylinder_velocities(self, q: object, qdot: object) -> FloatArray:
        """Eqs 7-10: v_i = f_i(q_i) q_dot_i [m/s linear, rad/s swing]."""
        return self.cylinders.velocities(self.check_q(q), as_vector(qdot, self.n, "qdot"))

    def flow_consumption_rates(self, q: object, qdot: object) -> FloatArray:
        """Eq 16 with eq 19's direction-dependent area: G_i = f_i A_i [m^3/rad]."""
        return self.cylinders.flow_consumption_rates(
            self.check_q(q), as_vector(qdot, self.n, "qdot"))

    def joint_flows(self, q: object, qdot: object) -> FloatArray:
        """Eq 19: per-joint flows Q_i >= 0 [m^3/s]."""
        return self.cylinders.joint_flows(self.check_q(q), as_vector(qdot, self.n, "qdot"))

    def demand_flow(self, q: object, qdot: object) -> float:
        """Eqs 17-18: Q_d = sum_i Q_i + Q_l [m^3/s], Q_l from the config's hydraulics."""
        return float(np.sum(self.joint_flows(q, qdot))) + self.config.hydraulics.q_leak

    # ---- limits -----------------------------------------------------------------------------

    def within_limits(self, q: object, tol: float = 0.0) -> bool:
        qv = self.check_q(q)
        return bool(np.all(qv >= self.lower - tol) and np.all(qv <= self.upper + tol))

    def limit_margins(self, q: object) -> FloatArray:
        """Distance of each joint to its nearer limit [rad] (negative when outside)."""
        qv = self.check_q(q)
        return np.minimum(qv - self.lower, self.upper - qv)

    def random_configuration(self, rng: np.random.Generator, margin: float = 0.0) -> FloatArray:
        """A uniformly random q inside the limits shrunk by `margin` [rad] on each side."""
        return rng.uniform(self.lower + margin, self.upper - margin)
