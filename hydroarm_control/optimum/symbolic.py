"""The arm's kinematics and flow model as CasADi functions, for whole-task optimisation.

The per-step methods evaluate the model with Pinocchio and numpy; a whole-trajectory optimiser
needs the same functions as symbolic expressions so that IPOPT gets exact sparse derivatives.
Both are built from the same `config/hydroarm.yaml` (Tables 1 and 2), and the tests check them
against `ArmModel` (Pinocchio) and `CylinderGeometry` at random joint positions.

- `tool_position`: q -> x, the standard Denavit-Hartenberg chain of eqs 1-3 (Table 1).
- `velocity_ratio`: q -> f(q), eq 7 for linear cylinders and 1 for swing cylinders (eq 11).
- `FlowKinematics`: what the whole-task problem needs of an arm (these two functions, the areas
  of eq 19 and the limits), with numeric forward kinematics and flows to check a solution by.
  `FlowKinematics.of(arm)` checks with Pinocchio and `CylinderGeometry`, independently of CasADi.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel


@dataclass(frozen=True)
class FlowKinematics:
    """An arm as the whole-task problem sees it (SI: rad, m, m^2 or m^3/rad, rad/s).

    `ratio` must be > 0 inside the limits (extension is q_dot > 0, area A_i1; eq 19).
    """

    n: int
    lower: FloatArray
    upper: FloatArray
    velocity_limits: FloatArray
    area_extend: FloatArray  # A_i1 (rodless side) or swing displacement
    area_retract: FloatArray  # A_i2 (rod side)
    position: ca.Function  # q (n,) -> x (3,), eq 12
    ratio: ca.Function  # q (n,) -> f(q) (n,), eq 11
    tool_position: Callable[[FloatArray], FloatArray]  # numeric eq 12, to check solutions
    joint_flows: Callable[[FloatArray, FloatArray], FloatArray]  # numeric eq 19

    @classmethod
    def of(cls, arm: ArmModel) -> FlowKinematics:
        return cls(n=arm.n, lower=np.asarray(arm.lower), upper=np.asarray(arm.upper),
                   velocity_limits=np.asarray(arm.velocity_limits),
                   area_extend=np.asarray(arm.cylinders.area_extend),
                   area_retract=np.asarray(arm.cylinders.area_retract),
                   position=tool_position(arm), ratio=velocity_ratio(arm),
                   tool_position=arm.tool_position, joint_flows=arm.joint_flows)


def _dh(theta: ca.SX, d: float, a: float, alpha: float) -> ca.SX:
    """Eq 2: A = T_Rz(theta) T_z(d) T_x(a) T_Rx(alpha) as a 4x4 expression."""
    ct, st = ca.cos(theta), ca.sin(theta)
    ca_, sa = float(ca.cos(alpha)), float(ca.sin(alpha))
    return ca.vertcat(
        ca.horzcat(ct, -st * ca_, st * sa, a * ct),
        ca.horzcat(st, ct * ca_, -ct * sa, a * st),
        ca.horzcat(0.0, sa, ca_, d),
        ca.horzcat(0.0, 0.0, 0.0, 1.0),
    )


def tool_position(model: ArmModel) -> ca.Function:
    """Eq 3's translation: the tool position [m] in the base frame, q [rad] (n,) -> x (3,)."""
    q = ca.SX.sym("q", model.n)
    t = ca.SX.eye(4)
    for i, joint in enumerate(model.config.joints):
        t = t @ _dh(q[i] + joint.theta_offset, joint.d, joint.a, joint.alpha)
    return ca.Function("tool_position", [q], [t[:3, 3]], ["q"], ["x"])


def velocity_ratio(model: ArmModel) -> ca.Function:
    """Eq 11: f_i(q_i), gamma_i of eq 7 [m/rad] for linear cylinders, 1 for swing ones."""
    cyl = model.cylinders
    q = ca.SX.sym("q", model.n)
    out = []
    for i in range(model.n):
        if bool(cyl.linear[i]):
            b, c, beta = float(cyl.b[i]), float(cyl.c[i]), q[i] + float(cyl.phi[i])
            out.append(b * c * ca.sin(beta) / ca.sqrt(b * b + c * c - 2.0 * b * c * ca.cos(beta)))
        else:
            out.append(ca.SX(1.0))
    return ca.Function("velocity_ratio", [q], [ca.vertcat(*out)], ["q"], ["f"])
