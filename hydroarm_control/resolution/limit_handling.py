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

If no s >= 0 meets the bounds with the method's null-space velocity, the previous velocity takes
its place (the task met with the least change of velocity). If that fails too (the acceleration
limits cannot be met together with the commanded direction: joints that cannot brake in time at
the end of the reach), the joints brake within their limits and the endpoint velocity is the
closest to the commanded direction they allow (`sns.closest_in_box`, `task_error` > 0): no
sudden stop, and a direction error bounded by what braking within the limits leaves.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.resolution.base import ResolutionParams
from hydroarm_control.resolution.flow_cap import correction_coefficient
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import VelocityBounds
from hydroarm_control.resolution.limits import JointLimits
from hydroarm_control.resolution.sns import closest_in_box, saturate_in_null_space, within


@dataclass(frozen=True)
class LimitedVelocity:
    """The joint velocity after limit handling."""

    qdot: FloatArray  # [rad/s], within the bounds
    task_scale: float  # s of J q_dot = s k_n xdot
    k_n: float  # eq 20 factor applied again after SNS (1.0 when none)
    saturated_joints: int
    task_error: float = 0.0  # |J q_dot - s k_n xdot| [m/s]: 0 but when braking at the reach end


def joint_limits(model: ArmModel, params: ResolutionParams, acceleration: float | None = 1.0
                 ) -> JointLimits:
    """The limits every method holds (speed, valve flow, braking-consistent position with
    `params.limit_margin`, acceleration times `acceleration`) over one step `params.dt`."""
    return JointLimits.for_model(model, params.dt, params.limit_margin, acceleration,
                                 valve_fraction=params.valve_flow_fraction)


def limit_bounds(model: ArmModel, q: FloatArray, previous: FloatArray | None,
                 params: ResolutionParams) -> VelocityBounds:
    """The bounds every method holds at q (the position the limits refer to) [rad/s]."""
    return joint_limits(model, params).bounds(q, previous)


def hard_bounds(model: ArmModel, q: FloatArray, params: ResolutionParams) -> VelocityBounds:
    return joint_limits(model, params).hard_bounds(q)


def smallest_box_factor(qdot: FloatArray, bounds: VelocityBounds) -> float:
    """The least k in [0, 1] with k q_dot within `bounds` (q_dot is within them; the box is
    convex, so every k in [k_min, 1] is too). 0 when the box contains q_dot = 0."""
    k = 0.0
    for v, lo, hi in zip(qdot.tolist(), bounds.lower.tolist(), bounds.upper.tolist(),
                         strict=True):
        if v > 0.0 and lo > 0.0:
            k = max(k, lo / v)
        elif v < 0.0 and hi < 0.0:
            k = max(k, hi / v)
    return min(k, 1.0)


def _attempts(model: ArmModel, q: FloatArray, qdot_null: FloatArray, bounds: VelocityBounds,
              hard: VelocityBounds, params: ResolutionParams, previous: FloatArray | None
              ) -> Iterator[tuple[VelocityBounds, FloatArray]]:
    """(box, q_dot_N) to try in turn: the method's null-space velocity; then the previous
    velocity (q_dot = prev + (J W)# (s xdot - J prev): the task met with the least change of
    velocity). Without a previous velocity the bounds are the hard ones, which contain 0, so
    the second attempt (q_dot_N = 0, s = 0 feasible) always succeeds."""
    yield bounds, qdot_null
    yield bounds, (np.zeros_like(qdot_null) if previous is None else previous)


def enforce_limits(model: ArmModel, q: FloatArray, jacobian: FloatArray, task: FloatArray,
                   qdot_null: FloatArray, bounds: VelocityBounds, hard: VelocityBounds,
                   params: ResolutionParams, rates: FlowRates | None,
                   previous: FloatArray | None = None) -> LimitedVelocity:
    """SNS of `task` (k_n xdot) with `qdot_null` within `bounds` at limit position `q`
    (module docstring); `rates` given: eqs 20-21 again on the result (anti-saturation)."""
    for box, qn in _attempts(model, q, qdot_null, bounds, hard, params, previous):
        res = saturate_in_null_space(jacobian, task, qn, box.lower, box.upper,
                                     params.manipulability_threshold, params.max_damping)
        if res.feasible and within(res.qdot, box.lower, box.upper):
            break
    else:  # no velocity within the bounds keeps the direction: brake within them
        box = bounds
        res = closest_in_box(jacobian, task, bounds.lower, bounds.upper)
    qdot, k_n = res.qdot, 1.0
    if rates is not None:
        k_n = correction_coefficient(float(rates.joint_flows(qdot).sum()), params.q_f)
        if k_n < 1.0:
            k_n = max(k_n, smallest_box_factor(qdot, box))
            qdot = qdot * k_n
    return LimitedVelocity(qdot, res.scale, k_n, res.saturated, res.task_error * k_n)
