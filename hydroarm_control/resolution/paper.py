"""The paper's four redundancy-resolution methods (Section 3), registered by name.

    pseudo_inverse                      q_dot = J+ xdot                             eq 14
    anti_saturation                     eq 14, then q_k = k_n q_dot                 eqs 20-24
    flow_optimization                   q_e = J+ xdot + N (K grad H - k_m grad M)   eq 34
    anti_saturation_flow_optimization   eq 34, then eqs 20-21                       Figure 5

with N = I - J+ J (eq 25), K = k diag(q_s) and q_s = J+ xdot (eq 30; k <= 0 descends the flow),
grad H_i = f_i(q_i) A_i with the area of q_s_i's direction (eq 29, `flow_gradient`), grad M the
exact gradient of the joint-limit index of eq 32 (`joint_limits`; the term k_m grad M is clipped
to each joint's velocity limit, see `flow_optimized_velocity`), and k_n = min(1, Q_f / (Q_d -
Q_l)) (eq 20, `flow_cap`; applied whenever it is < 1 so the velocity never jumps).

Decisions shared by all four (docs/resolution.md):
- J+ is the damped pseudo-inverse of `pinv`: exactly eq 14 while sqrt(det(J J^T)) is at or above
  `manipulability_threshold`, damped least squares below it (`damped` flag).
- |xdot| < `idle_speed` commands q_dot = 0 ("hold"): no null-space drift when a stick is released.
- `saturated` means the demand flow before correction, Q_d (eq 17), exceeds Q_max.
- `demand_flow_before` is Q_d of the method's velocity before eqs 20-21, `demand_flow_after` is
  eq 22 of the velocity commanded; `flow_scale` is the k_n applied and `scale` = k_n times the
  limits' `task_scale`, so J q_dot = scale xdot (eq 24) above the
  damping threshold.

Inputs arrive validated (`registry.resolve`, `Resolver.step`); the hot path avoids re-checking.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.errors import InputError
from hydroarm_control.resolution.base import Resolution, ResolutionParams
from hydroarm_control.resolution.flow_cap import cap_flow
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import limit_gradient, near_limit
from hydroarm_control.resolution.limit_handling import enforce_limits, hard_bounds, limit_bounds
from hydroarm_control.resolution.pinv import damped_pseudo_inverse, project_null
from hydroarm_control.resolution.registry import register
from hydroarm_control.resolution.sns import within


def task_jacobian(model: ArmModel, q: FloatArray) -> FloatArray:
    """The first three rows of eq 13's Jacobian (Section 4.1), base frame [m/rad]: an alias of
    `ArmModel.task_jacobian` (validated `q`, no re-checking), kept for existing callers."""
    return model.task_jacobian(q)


def flow_optimized_velocity(jacobian: FloatArray, inverse: FloatArray, qs: FloatArray,
                            grad_h: FloatArray, grad_m: FloatArray, k: float, k_m: float,
                            velocity_limits: FloatArray) -> FloatArray:
    """Eq 34: q_e = q_s + N (K grad H - k_m grad M) with K = k diag(q_s) (eq 30) [rad/s].

    The joint-limit term k_m grad M is clipped to each joint's velocity limit: eq 32's gradient
    grows without bound at a limit (and is floored, not infinite, on or beyond it), and a joint
    cannot follow a faster null-space push anyway. Whenever |k_m dM/dq_i| <= v_max,i (for
    joint 5 with k_m = 0.01: more than 2.5 deg from a limit) this is eq 34 exactly.
    """
    return qs + project_null(jacobian, inverse,
                             null_velocity(qs, grad_h, grad_m, k, k_m, velocity_limits))


def null_velocity(qs: FloatArray, grad_h: FloatArray, grad_m: FloatArray, k: float, k_m: float,
                  velocity_limits: FloatArray) -> FloatArray:
    """Eq 34's secondary velocity before projection: K grad H - k_m grad M (clipped as above)."""
    limit_term = np.clip(k_m * grad_m, -velocity_limits, velocity_limits)
    return k * qs * grad_h - limit_term


@dataclass(frozen=True)
class PaperMethod:
    """One of the paper's methods: eq 14 or eq 34, optionally followed by eqs 20-21."""

    name: str
    flow_optimization: bool  # eq 34 instead of eq 14
    anti_saturation: bool  # eqs 20-21 after it

    def solve(self, model: ArmModel, q: FloatArray, xdot: FloatArray, params: ResolutionParams,
              previous: FloatArray | None = None, limit_q: FloatArray | None = None
              ) -> Resolution:
        """One step; `limit_q` is the position the joint limits refer to (default q: the
        optimizer node passes its setpoint, which the limits must keep inside)."""
        start = time.perf_counter()
        jac = model.task_jacobian(q)
        inv = damped_pseudo_inverse(jac, params.manipulability_threshold, params.max_damping)
        rates = FlowRates.at(model.cylinders, q)
        x0, x1, x2 = xdot.tolist()
        speed = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if not speed < 1e100:  # |xdot| overflowing a double: no velocity to command
            raise InputError(f"{self.name}: |xdot| is not a finite speed, xdot={xdot.tolist()}")
        if speed < params.idle_speed:
            qdot = np.zeros(model.n)
        else:
            qdot = inv.matrix @ xdot  # q_s, eq 14
            if self.flow_optimization:
                qdot = flow_optimized_velocity(
                    jac, inv.matrix, qdot, rates.gradient(qdot),
                    limit_gradient(q, model.lower, model.upper), params.k, params.k_m,
                    model.velocity_limits)
        flows = rates.joint_flows(qdot)
        if self.anti_saturation:
            cap = cap_flow(qdot, flows, params.q_f, params.q_leak)
            qdot, flows, k_n = cap.qdot, cap.joint_flows, cap.k_n
            before, after = cap.demand_before, cap.demand_after
        else:
            k_n = 1.0
            before = after = float(flows.sum()) + params.q_leak
        active, task_scale, saturated_joints, task_error = False, 1.0, 0, 0.0
        if params.limit_handling and speed >= params.idle_speed:
            q_ref = q if limit_q is None else limit_q
            bounds = limit_bounds(model, q_ref, previous, params)
            if not within(qdot, bounds.lower, bounds.upper):
                qn = np.zeros(model.n)
                if self.flow_optimization:
                    qs = inv.matrix @ xdot
                    qn = k_n * null_velocity(qs, rates.gradient(qs),
                                             limit_gradient(q, model.lower, model.upper),
                                             params.k, params.k_m, model.velocity_limits)
                lim = enforce_limits(model, q_ref, jac, k_n * xdot, qn, bounds,
                                     hard_bounds(model, q_ref, params), params,
                                     rates if self.anti_saturation else None, previous)
                qdot, active = lim.qdot, True
                task_scale, saturated_joints = lim.task_scale, lim.saturated_joints
                task_error = lim.task_error
                k_n *= lim.k_n
                flows = rates.joint_flows(qdot)
                after = float(flows.sum()) + params.q_leak
        if not (math.isfinite(before) and np.isfinite(qdot).all()):
            raise InputError(f"{self.name}: non-finite joint velocity for q={q.tolist()}, "
                             f"xdot={xdot.tolist()} (is xdot absurdly large?)")
        return Resolution(
            method=self.name,
            qdot=qdot,
            joint_flows=flows,
            demand_flow_before=before,
            demand_flow_after=after,
            flow_scale=k_n,
            scale=k_n * task_scale,
            saturated=before > params.q_max,
            manipulability=inv.manipulability,
            damped=inv.damped,
            near_limit=near_limit(q, model.lower, model.upper, params.near_limit_fraction),
            compute_time=time.perf_counter() - start,
            limit_active=active,
            task_scale=task_scale,
            saturated_joints=saturated_joints,
            limit_handling=params.limit_handling,
            task_error=task_error,
        )


PSEUDO_INVERSE = register(PaperMethod("pseudo_inverse", False, False))
ANTI_SATURATION = register(PaperMethod("anti_saturation", False, True))
FLOW_OPTIMIZATION = register(PaperMethod("flow_optimization", True, False))
ANTI_SATURATION_FLOW_OPTIMIZATION = register(
    PaperMethod("anti_saturation_flow_optimization", True, True))

PAPER_METHODS: tuple[str, ...] = (
    PSEUDO_INVERSE.name, ANTI_SATURATION.name, FLOW_OPTIMIZATION.name,
    ANTI_SATURATION_FLOW_OPTIMIZATION.name,
)
