"""The per-step flow problem of the `optimal` method (issue 7), as data that tests can inspect.

Variables x = [u+ (n), u- (n), s] with q_dot = u+ - u-, u+ >= 0, u- >= 0, 0 <= s <= 1:

    minimise   -W s + sum_i (G+_i u+_i + G-_i u-_i) / Q_ref + (rho/2) ||u+ - u- - q_dot_prev||^2
    subject to J (u+ - u-) = s xdot                                  (eq 13, scaled task)
               sum_i (G+_i u+_i + G-_i u-_i) <= Q_f - Q_l            (eqs 17-19 and 20's Q_f)
               lo_i <= q_dot_i <= hi_i, i.e. 0 <= u+_i <= hi_i, 0 <= u-_i <= -lo_i
               (max(lo_i, 0) <= u+_i <= max(hi_i, 0), max(-hi_i, 0) <= u-_i <= max(-lo_i, 0)
               in general: an acceleration limit can exclude q_dot_i = 0)

with G+_i = f_i(q_i) A_i1 and G-_i = f_i(q_i) A_i2 the flow consumption rates of eq 16 in each
direction (eq 19), lo/hi the joint speed limits intersected with the joint position limits
(shrunk by a margin) not crossed within one control period dt, and tightened to a braking speed
so joints slow down before a limit instead of stopping dead (`limit_velocity_bounds`). Always
lo <= 0 <= hi, so q_dot = 0, s = 0 is feasible whenever Q_l <= Q_f. Because G+_i + G-_i > 0, an
optimum never has u+_i and u-_i both positive (lowering both by their minimum keeps q_dot and
lowers the cost), so the linear terms are exactly the eq 19 flow of q_dot.

With rho = 0 and no flow cap this is the linear program of the instantaneous lower bound
(`flow_lower_bound` in `hydroarm_control.resolution.optimal`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.resolution.errors import ResolutionArgumentError
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import VelocityBounds, joint_velocity_bounds
from hydroarm_control.resolution.limits import (
    JointLimits,
    braking_speed,  # noqa: F401  (re-exported)
)


def directional_rates(rates: FlowRates) -> tuple[FloatArray, FloatArray]:
    """(G+, G-) of eqs 16 and 19 [m^3/rad]: flow per unit positive / negative joint speed."""
    ones = np.ones(rates.ratio.shape[0])
    return rates.gradient(ones), rates.gradient(-ones)


def limit_velocity_bounds(model: ArmModel, q: FloatArray, dt: float, margin: float,
                          deceleration: float) -> VelocityBounds:
    """Joint velocity bounds of the `optimal` method [rad/s].

    The one-step bounds of `joint_velocity_bounds` (speed limits; the position limits shrunk by
    `margin` not crossed within dt; a joint outside may only move back), tightened by the braking
    speed towards each limit: -v_b(q_i - q_min_i - margin) <= q_dot_i <= v_b(q_max_i - margin -
    q_i). Still lo <= 0 <= hi.
    """
    box = joint_velocity_bounds(model, q, dt, margin)
    if not deceleration > 0.0:
        raise ResolutionArgumentError(f"deceleration must be > 0, got {deceleration!r}")
    up = braking_speed(model.upper - margin - q, deceleration, dt)
    down = braking_speed(q - model.lower - margin, deceleration, dt)
    return VelocityBounds(lower=np.maximum(box.lower, -down), upper=np.minimum(box.upper, up))


@dataclass(frozen=True)
class FlowProblem:
    """One step's problem in SI (see the module docstring for the equations)."""

    jacobian: FloatArray  # J, 3 x n [m/rad]
    xdot: FloatArray  # commanded endpoint velocity (3,) [m/s]
    g_plus: FloatArray  # G+_i = f_i A_i1 (n,) [m^3/rad]
    g_minus: FloatArray  # G-_i = f_i A_i2 (n,) [m^3/rad]
    lower: FloatArray  # joint velocity lower bounds (n,) [rad/s], <= 0
    upper: FloatArray  # joint velocity upper bounds (n,) [rad/s], >= 0
    flow_budget: float  # Q_f - Q_l: cap on sum_i Q_i [m^3/s] (inf: no cap)
    flow_reference: float  # Q_ref [m^3/s]
    scale_weight: float  # W [1]
    smoothness_weight: float  # rho [s^2/rad^2]
    previous: FloatArray  # q_dot_prev (n,) [rad/s]

    @property
    def n(self) -> int:
        return int(self.g_plus.shape[0])

    @property
    def n_variables(self) -> int:
        return 2 * self.n + 1

    def flow(self, qdot: FloatArray) -> float:
        """Eq 18 without Q_l: sum_i Q_i of eq 19 [m^3/s]."""
        return float(self.g_plus @ np.maximum(qdot, 0.0) + self.g_minus @ np.maximum(-qdot, 0.0))

    def objective(self, qdot: FloatArray, scale: float) -> float:
        """The objective above at q_dot (split at its sign) and s."""
        d = qdot - self.previous
        return (-self.scale_weight * scale + self.flow(qdot) / self.flow_reference
                + 0.5 * self.smoothness_weight * float(d @ d))

    def split(self, qdot: FloatArray, scale: float) -> FloatArray:
        """x = [max(q_dot, 0), max(-q_dot, 0), s] (a primal point for warm starts)."""
        return np.concatenate([np.maximum(qdot, 0.0), np.maximum(-qdot, 0.0), [scale]])

    def matrices(self) -> QPMatrices:
        """The QP in solver form, flow row scaled by 1/Q_ref so every row is of order one."""
        n = self.n
        rho = self.smoothness_weight
        eye = np.eye(n)
        hessian = np.zeros((2 * n + 1, 2 * n + 1))
        hessian[:n, :n] = rho * eye
        hessian[n:2 * n, n:2 * n] = rho * eye
        hessian[:n, n:2 * n] = -rho * eye
        hessian[n:2 * n, :n] = -rho * eye
        gp, gm = self.g_plus / self.flow_reference, self.g_minus / self.flow_reference
        gradient = np.concatenate([gp - rho * self.previous, gm + rho * self.previous,
                                   [-self.scale_weight]])
        a_eq = np.hstack([self.jacobian, -self.jacobian, -self.xdot.reshape(3, 1)])
        c_row = np.concatenate([gp, gm, [0.0]]).reshape(1, -1)
        c_max = np.array([self.flow_budget / self.flow_reference])
        # lower <= u+ - u- <= upper with u+, u- >= 0; a box that excludes 0 (an acceleration
        # limit: the joint must keep moving) forces the other part to 0.
        lo, hi = self.lower, self.upper
        lb = np.concatenate([np.maximum(lo, 0.0), np.maximum(-hi, 0.0), [0.0]])
        ub = np.concatenate([np.maximum(hi, 0.0), np.maximum(-lo, 0.0), [1.0]])
        return QPMatrices(hessian, gradient, a_eq, np.zeros(3), c_row, c_max, lb, ub)

    def violation(self, qdot: FloatArray, scale: float) -> float:
        """Largest violation at (q_dot, s): task [m/s], flow / Q_ref [1], boxes [rad/s]."""
        task = float(np.max(np.abs(self.jacobian @ qdot - scale * self.xdot)))
        flow = max(0.0, (self.flow(qdot) - self.flow_budget) / self.flow_reference)
        box = float(max(np.max(self.lower - qdot), np.max(qdot - self.upper), 0.0))
        sbox = max(-scale, scale - 1.0, 0.0)
        return max(task, flow, box, sbox)


@dataclass(frozen=True)
class QPMatrices:
    """min 1/2 x'Hx + g'x  s.t.  A x = b,  C x <= c_max,  lb <= x <= ub."""

    hessian: FloatArray
    gradient: FloatArray
    a_eq: FloatArray
    b_eq: FloatArray
    c_ineq: FloatArray
    c_max: FloatArray
    lb: FloatArray
    ub: FloatArray


def build_flow_problem(model: ArmModel, q: FloatArray, xdot: FloatArray, *, jacobian: FloatArray,
                       rates: FlowRates, dt: float, margin: float, deceleration: float,
                       flow_budget: float, flow_reference: float, scale_weight: float,
                       smoothness_weight: float, previous: FloatArray | None,
                       acceleration: FloatArray | None = None,
                       limit_q: FloatArray | None = None,
                       limits: JointLimits | None = None) -> FlowProblem:
    """Gather one step's data (eqs 13, 16, 19 and the limit boxes) into a `FlowProblem`.

    Boxes: `limit_velocity_bounds(model, limit_q, dt, margin, deceleration)` (limit_q default q);
    with deceleration = inf they are exactly `joint_velocity_bounds` (the lower-bound problem
    uses that, margin 0). With `acceleration` [rad/s^2] and a `previous` velocity the boxes are
    also |q_dot - previous| <= acceleration dt, clamped into the boxes above (issue 11: the same
    acceleration limits as every other method, `limits.AccelerationLimit`). `limits` (issue 11:
    the limits every method holds, `limit_handling.joint_limits`) replace that: their hard
    limits intersected with the boxes above, their acceleration limit clamped into them.
    """
    if not flow_reference > 0.0 or not math.isfinite(flow_reference):
        raise ResolutionArgumentError(
            f"flow_reference must be finite and > 0, got {flow_reference}")
    g_plus, g_minus = directional_rates(rates)
    ql = q if limit_q is None else limit_q
    box = (joint_velocity_bounds(model, ql, dt, margin) if math.isinf(deceleration)
           else limit_velocity_bounds(model, ql, dt, margin, deceleration))
    if limits is not None:
        box = limits.bounds(ql, None if previous is None else np.asarray(previous, dtype=float),
                            within=box)
    elif acceleration is not None and previous is not None:
        step = np.asarray(acceleration, dtype=np.float64) * dt
        p = np.asarray(previous, dtype=np.float64)
        box = VelocityBounds(lower=np.clip(p - step, box.lower, box.upper),
                             upper=np.clip(p + step, box.lower, box.upper))
    prev = np.zeros(model.n) if previous is None else np.asarray(previous, dtype=np.float64)
    return FlowProblem(jacobian=jacobian, xdot=xdot, g_plus=g_plus, g_minus=g_minus,
                       lower=box.lower, upper=box.upper, flow_budget=flow_budget,
                       flow_reference=flow_reference,
                       scale_weight=scale_weight, smoothness_weight=smoothness_weight,
                       previous=prev)
