"""Saturation in the null space (SNS) with task scaling, for one 3-D position task.

Flacco, De Luca, Khatib, "Control of redundant robots under hard joint constraints: saturation in
the null space", IEEE T-RO 31(3), 2015, Algorithm 1. Given the task xdot (eq 13), a secondary
joint velocity q_dot_N (the method's own null-space velocity: 0 for eq 14, K grad H - k_m grad M
for eq 34) and bounds lower <= q_dot <= upper (`limits.JointLimits`), with W = diag(w), w_i in
{0, 1}, marking the joints still free:

    q_dot(s) = q_dot_N + (J W)# (s xdot - J q_dot_N) = s a + b,
    a = (J W)# xdot,   b = q_dot_N - (J W)# J q_dot_N                          (Flacco eq 30)

With W = I and s = 1 this is the paper's eq 14 / eq 34 exactly. Each iteration:
1. if q_dot(1) is within the bounds: done (s = 1, the full task);
2. otherwise the largest s in [0, 1] keeping every joint within its bounds, s_max, and the most
   critical joint j (the one that bounds s_max) are found (`task_scale`); the best (s, W, q_dot_N)
   so far is remembered;
3. joint j is saturated: w_j = 0 and q_dot_N,j = the bound it hits, so (J W)# no longer uses it
   and b makes the free joints take over its share of the task (J b = J q_dot_N - J W (J W)#
   J q_dot_N = 0 on the task: q_dot_N,j's endpoint motion is cancelled by the free joints);
4. when J W has lost rank (or its manipulability falls below the damping threshold, where
   (J W)# would no longer be exact), the best remembered (s*, W*, q_dot_N*) is used.

So a joint is stopped at its bound, the remaining joints re-solve the task, and the whole task is
scaled (J q_dot = s xdot, same direction) only when the null space cannot absorb it.

(J W)# is the damped pseudo-inverse of `pinv` with the method's threshold and damping: with
W = I near a singularity it is the same damped J# the method used (only task scaling is then
available); saturating joints is tried only while J W stays above the threshold, so the task is
met exactly wherever the method meets it exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from hydroarm_base.typing import FloatArray
from hydroarm_control.resolution.pinv import damped_pseudo_inverse, manipulability

BOUND_TOL = 1e-12  # relative tolerance [1] (of the bound's size, at least 1e-12 rad/s)


@dataclass(frozen=True)
class SnsResult:
    """One SNS solve: q_dot within the bounds, J q_dot = scale xdot (exact above the threshold)."""

    qdot: FloatArray  # [rad/s]
    scale: float  # task scale s in [0, 1]
    saturated: int  # joints held at a bound
    feasible: bool  # False: no s >= 0 met the bounds (q_dot is then not usable)
    task_error: float = 0.0  # |J q_dot - scale xdot| [m/s] (nonzero only for `closest_in_box`)


def _tolerance(lower: FloatArray, upper: FloatArray) -> FloatArray:
    return BOUND_TOL * np.maximum(1.0, np.maximum(np.abs(lower), np.abs(upper)))


def within(qdot: FloatArray, lower: FloatArray, upper: FloatArray) -> bool:
    """lower <= q_dot <= upper up to round-off (`BOUND_TOL`)."""
    tol = _tolerance(lower, upper)
    return bool(np.all(qdot >= lower - tol) and np.all(qdot <= upper + tol))


def task_scale(a: FloatArray, b: FloatArray, lower: FloatArray, upper: FloatArray,
               free: FloatArray) -> tuple[float, int, bool]:
    """Flacco's getTaskScalingFactor: the largest s in [0, 1] with lower <= s a + b <= upper.

    Returns (s, j, upper_hit): s = -inf when no s in [0, 1] is feasible; j the free joint to
    saturate next (-1 when there is none): the one whose bound limits s first, or, when every
    joint allows s = 1 from above, the one needing the largest s (> 1) from below; `upper_hit`
    says which of its bounds it is held at.
    """
    tol = _tolerance(lower, upper)
    lo, hi = lower - b, upper - b  # bounds on s a_i
    pos, neg = a > 0.0, a < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s_hi = np.where(pos, hi / a, np.where(neg, lo / a, np.inf))
        s_lo = np.where(pos, lo / a, np.where(neg, hi / a, -np.inf))
    # a_i == 0: feasible for every s iff b_i is within its bounds, else for none.
    stuck = ~pos & ~neg & ((lo > tol) | (hi < -tol))
    s_hi = np.where(stuck, -np.inf, s_hi)
    s_max = float(np.min(s_hi))
    s_min = float(np.max(s_lo))
    s = min(1.0, s_max)
    feasible = s >= 0.0 and s >= s_min - 1e-12
    cand_hi = np.where(free, s_hi, np.inf)
    j = int(np.argmin(cand_hi))
    if cand_hi[j] < 1.0:
        upper_hit = bool(pos[j] or (stuck[j] and b[j] > upper[j]))
    else:
        cand_lo = np.where(free, s_lo, -np.inf)
        j = int(np.argmax(cand_lo))
        if not cand_lo[j] > 1.0:
            j = -1
        upper_hit = bool(j >= 0 and neg[j])
    return (s if feasible else -math.inf), j, upper_hit


def saturate_in_null_space(jacobian: FloatArray, xdot: FloatArray, qdot_null: FloatArray,
                           lower: FloatArray, upper: FloatArray, threshold: float,
                           max_damping: float) -> SnsResult:
    """Algorithm 1 of Flacco et al. 2015 (module docstring) for J (3 x n), xdot (3,)."""
    n = jacobian.shape[1]
    free = np.ones(n, dtype=bool)
    qn = np.array(qdot_null, dtype=np.float64)
    best: tuple[float, FloatArray, int] | None = None
    for k in range(n + 1):
        jw = jacobian * free  # J W: the saturated joints' columns zeroed
        if k > 0 and manipulability(jw) < threshold:
            break  # J W lost rank (or would need damping): no further saturation
        inv = damped_pseudo_inverse(jw, threshold, max_damping).matrix
        a = inv @ xdot
        b = qn - inv @ (jacobian @ qn)
        qdot = a + b
        if within(qdot, lower, upper):
            return SnsResult(np.minimum(np.maximum(qdot, lower), upper), 1.0, k, True)
        s, j, upper_hit = task_scale(a, b, lower, upper, free)
        if s > -math.inf and (best is None or s > best[0]):
            best = (s, s * a + b, k)
        if j < 0:
            break  # s is limited only by joints already saturated or by infeasibility
        free[j] = False
        qn[j] = upper[j] if upper_hit else lower[j]
        if not free.any():
            break
    if best is None:
        return SnsResult(np.zeros(n), 0.0, 0, False)
    s, qdot, k = best
    return SnsResult(np.minimum(np.maximum(qdot, lower), upper), s, k, True)


def closest_in_box(jacobian: FloatArray, xdot: FloatArray, lower: FloatArray,
                   upper: FloatArray) -> SnsResult:
    """When no q_dot within the bounds meets J q_dot = s xdot for any s >= 0 (joints that cannot
    brake in time at the end of the reach): the q_dot within the bounds whose endpoint velocity
    is closest to the commanded direction, least squares

        min ||J q_dot - s xdot||^2 + (w (s - 1))^2,   lower <= q_dot <= upper, 0 <= s <= 1,

    with w = 1e-3 |xdot| (a tie-break towards more of the task). The bounds, and so the joints'
    deceleration, hold; the direction error is what braking within them cannot avoid.
    """
    n = jacobian.shape[1]
    w = 1e-3 * float(np.linalg.norm(xdot))
    a = np.zeros((4, n + 1))
    a[:3, :n] = jacobian
    a[:3, n] = -xdot
    a[3, n] = w
    b = np.array([0.0, 0.0, 0.0, w])
    lo = np.concatenate([lower, [0.0]])
    hi = np.concatenate([upper, [1.0]])
    hi = np.maximum(hi, lo)  # lsq_linear wants lo < hi; equal bounds are widened by round-off
    res = lsq_linear(a, b, bounds=(lo, hi + 1e-15), method="bvls")
    qdot = np.minimum(np.maximum(res.x[:n], lower), upper)
    scale = float(min(1.0, max(0.0, res.x[n])))
    error = float(np.linalg.norm(jacobian @ qdot - scale * xdot))
    return SnsResult(qdot, scale, 0, True, error)
