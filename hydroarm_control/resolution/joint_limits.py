"""Joint limits: the avoidance index of eq 32, its gradient (eq 33) and one-step velocity bounds.

Eq 32, with r_i = q_i,max - q_i,min:

    M(q) = (1/n) sum_i r_i^2 / ((q_i,max - q_i)(q_i - q_i,min))          [1]

is 4/n per joint at mid-range and grows without bound at either limit. Differentiated exactly
(d/dq of 1/((u - q)(q - l)) = (2q - u - l) / ((u - q)^2 (q - l)^2)):

    dM/dq_i = (1/n) r_i^2 (2 q_i - q_i,max - q_i,min) / ((q_i,max - q_i)^2 (q_i - q_i,min)^2)

in 1/rad, zero at mid-range and "a larger value only near the joint limit" (Section 3.3). So that
a joint sitting on (or, after a disturbance, beyond) a limit never yields inf or NaN, the
distances to the limits are floored at `LIMIT_FLOOR` of the range in the gradient; beyond a limit
the gradient keeps pointing back inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.resolution.errors import ResolutionArgumentError

LIMIT_FLOOR = 1e-3  # smallest distance to a limit the gradient uses, as a fraction of the range


def limit_index(q: FloatArray, lower: FloatArray, upper: FloatArray) -> float:
    """Eq 32: M(q) (only meaningful strictly inside the limits)."""
    r = upper - lower
    return float(np.sum(r * r / ((upper - q) * (q - lower))) / q.shape[0])


def limit_gradient(q: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """Eq 33: grad M, eq 32 differentiated exactly [1/rad]; finite for every finite q."""
    r = upper - lower
    du = upper - q
    dl = q - lower
    numerator = r * r * (dl - du)  # r^2 (2q - u - l)
    floor = LIMIT_FLOOR * r
    prod = np.maximum(du, floor) * np.maximum(dl, floor)
    return numerator / (prod * prod * q.shape[0])


def near_limit(q: FloatArray, lower: FloatArray, upper: FloatArray, fraction: float) -> bool:
    """Some joint is within `fraction` of its range of a limit (or beyond it)."""
    return bool((np.minimum(q - lower, upper - q) < fraction * (upper - lower)).any())


@dataclass(frozen=True)
class VelocityBounds:
    """Per-joint bounds lower <= q_dot <= upper [rad/s] for one control step."""

    lower: FloatArray
    upper: FloatArray

    def clip(self, qdot: FloatArray) -> FloatArray:
        return np.minimum(np.maximum(qdot, self.lower), self.upper)

    def contains(self, qdot: FloatArray, tol: float = 0.0) -> bool:
        return bool(np.all(qdot >= self.lower - tol) and np.all(qdot <= self.upper + tol))


def joint_velocity_bounds(model: ArmModel, q: FloatArray, dt: float, margin: float = 0.0
                          ) -> VelocityBounds:
    """Joint velocity bounds that keep q inside [lower + margin, upper - margin] over one step.

    For each joint inside that range: max(-v_max, (lower + margin - q) / dt) <= q_dot <=
    min(v_max, (upper - margin - q) / dt), with v_max the model's velocity limit [rad/s], `dt` [s]
    the step and `margin` [rad] >= 0, so q + q_dot dt stays inside. A joint already outside the
    range may move back in (at up to v_max) but never further out: its bounds are [-v_max, 0]
    above the range and [0, v_max] below it. So lower <= 0 <= upper always (holding still is
    always allowed). A margin wider than half a range shrinks that range to its middle.
    """
    if not dt > 0.0:
        raise ResolutionArgumentError(f"dt must be > 0, got {dt!r}")
    if not margin >= 0.0:
        raise ResolutionArgumentError(f"margin must be >= 0, got {margin!r}")
    lo_q = model.lower + margin
    hi_q = model.upper - margin
    vmax = model.velocity_limits
    mid = 0.5 * (lo_q + hi_q)
    lo_q = np.minimum(lo_q, mid)
    hi_q = np.maximum(hi_q, mid)
    lo = np.where(q < lo_q, 0.0, np.clip((lo_q - q) / dt, -vmax, 0.0))
    hi = np.where(q > hi_q, 0.0, np.clip((hi_q - q) / dt, 0.0, vmax))
    return VelocityBounds(lower=lo, upper=hi)
