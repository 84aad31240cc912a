"""Task-consistent joint-limit handling applied after a paper method (issue 11).

    q_dot = the method's own velocity (eq 14, eqs 20-21, eq 34, Figure 5)
    if q_dot is within the bounds of `limits.JointLimits` (speed, acceleration, braking-
    consistent position): keep it, bit for bit (the paper's method, untouched);
    else: saturation in the null space (`sns`) on the method's task and null-space velocity,
    then, for the anti-saturation methods, eqs 20-21 again on the result.

The task SNS re-solves is the one the method commanded: k_n xdot with the null-space velocity
k_n q_dot_N (k_n of eq 20, 1 without anti-saturation), so J q_dot = s k_n xdot, 0 <= s <= 1, the
commanded direction. Re-solving moves work between joints and can raise the demand flow; eq 20
is then applied again (a further k_n' <= 1, still along xdot), but never below the factor that
keeps every joint within its acceleration limit (a drop in speed faster than the joints may
decelerate would break that limit; the flow stays below Q_f + Q_l in every other case).

If no s >= 0 meets the bounds (a joint's acceleration limit cannot be met together with the
task), the acceleration limit is dropped for that step, then the null-space velocity; the hard
speed and position limits always admit q_dot = 0, so the last attempt always succeeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hydroarm_control.model.arm import ArmModel
from hydroarm_control.resolution.base import FloatArray, ResolutionParams
from hydroarm_control.resolution.flow_cap import correction_coefficient
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import VelocityBounds
from hydroarm_control.resolution.limits import JointLimits
from hydroarm_control.resolution.sns import saturate_in_null_space, within


@dataclass(frozen=True)
class LimitedVelocity:
    """The joint velocity after limit handling."""

    qdot: FloatArray  # [rad/s], within the bounds
    task_scale: float  # s of J q_dot = s k_n xdot
    k_n: float  # eq 20 factor applied again after SNS (1.0 when none)
    saturated_joints: int


def limit_bounds(model: ArmModel, q: FloatArray, previous: FloatArray | None,
                 params: ResolutionParams) -> VelocityBounds:
    """The bounds every method holds at q (the position the limits refer to) [rad/s]."""
    return JointLimits.for_model(model, params.dt, params.limit_margin).bounds(q, previous)


def hard_bounds(model: ArmModel, q: FloatArray, params: ResolutionParams) -> VelocityBounds:
    return JointLimits.for_model(model, params.dt, params.limit_margin).hard_bounds(q)


def smallest_box_factor(qdot: FloatArray, bounds: VelocityBounds) -> float:
    """The least k in [0, 1] with k q_dot within `bounds` (q_dot is within them; the box is
    convex, so every k in [k_min, 1] is too). 0 when the box contains q_dot = 0."""
    k = 0.0
    for v, lo, hi in zip(qdot.tolist(), bounds.lower.tolist(), bounds.upper.tolist()):
        if v > 0.0 and lo > 0.0:
            k = max(k, lo / v)
        elif v < 0.0 and hi < 0.0:
            k = max(k, hi / v)
    return min(k, 1.0)


def enforce_limits(model: ArmModel, jacobian: FloatArray, task: FloatArray,
                   qdot_null: FloatArray, bounds: VelocityBounds, hard: VelocityBounds,
                   params: ResolutionParams, rates: FlowRates | None) -> LimitedVelocity:
    """SNS of `task` (k_n xdot) with `qdot_null` within `bounds` (module docstring); `rates`
    given: eqs 20-21 again on the result (the anti-saturation methods)."""
    attempts = ((bounds, qdot_null), (hard, qdot_null), (hard, np.zeros_like(qdot_null)))
    for box, qn in attempts:
        res = saturate_in_null_space(jacobian, task, qn, box.lower, box.upper,
                                     params.manipulability_threshold, params.max_damping)
        if res.feasible and within(res.qdot, box.lower, box.upper):
            break
    else:  # unreachable: the hard box contains 0, so s = 0 with q_dot_N = 0 is feasible
        return LimitedVelocity(np.zeros(model.n), 0.0, 1.0, 0)
    qdot, k_n = res.qdot, 1.0
    if rates is not None:
        k_n = correction_coefficient(float(rates.joint_flows(qdot).sum()), params.q_f)
        if k_n < 1.0:
            k_n = max(k_n, smallest_box_factor(qdot, box))
            qdot = qdot * k_n
    return LimitedVelocity(qdot, res.scale, k_n, res.saturated)
