"""The reusable pieces: damped pseudo-inverse (eq 14), null space (eq 25), flow gradient (eq 29),
joint-limit index and gradient (eqs 32-33), one-step velocity bounds, flow cap (eqs 20-23)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.resolution.flow_cap import cap_flow, correction_coefficient
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import (
    joint_velocity_bounds,
    limit_gradient,
    limit_index,
    near_limit,
)
from hydroarm_control.resolution.pinv import (
    damped_pseudo_inverse,
    manipulability,
    null_space_projector,
    project_null,
)

# A pose where the position Jacobian loses rank (found by minimising sqrt(det(J J^T))); it lies
# outside the joint limits: inside them the manipulability never drops below ~0.049 m^3.
SINGULAR_Q = np.array([-0.871104, -1.673621, 0.0, 3.401533, -1.032598, 0.0, -0.093578])


def jacobian_with_singular_values(s: list[float], seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    v, _ = np.linalg.qr(rng.normal(size=(7, 7)))
    return u @ np.diag(s) @ v[:3]


# ---- damped pseudo-inverse ----------------------------------------------------------------

def test_manipulability_is_sqrt_det_j_jt(arm) -> None:
    rng = np.random.default_rng(31)
    for _ in range(100):
        jac = arm.position_jacobian(arm.random_configuration(rng))
        assert manipulability(jac) == pytest.approx(math.sqrt(np.linalg.det(jac @ jac.T)),
                                                    rel=1e-10)


def test_far_from_a_singularity_the_inverse_is_exactly_eq_14(arm) -> None:
    rng = np.random.default_rng(32)
    for _ in range(300):
        jac = arm.position_jacobian(arm.random_configuration(rng))
        inv = damped_pseudo_inverse(jac, threshold=0.01, max_damping=0.05)
        assert not inv.damped and inv.damping == 0.0
        np.testing.assert_allclose(inv.matrix, jac.T @ np.linalg.inv(jac @ jac.T), atol=1e-12)
        np.testing.assert_allclose(inv.matrix, np.linalg.pinv(jac), atol=1e-10)
        np.testing.assert_allclose(jac @ inv.matrix, np.eye(3), atol=1e-12)


def test_below_the_threshold_it_is_damped_least_squares_with_the_documented_lambda() -> None:
    jac = jacobian_with_singular_values([1.0, 0.5, 1e-3], seed=1)
    w = math.sqrt(np.linalg.det(jac @ jac.T))
    threshold, max_damping = 0.01, 0.05
    inv = damped_pseudo_inverse(jac, threshold, max_damping)
    lam2 = max_damping**2 * (1.0 - w / threshold) ** 2
    assert inv.damped and inv.damping == pytest.approx(lam2, rel=1e-12)
    assert inv.manipulability == pytest.approx(w, rel=1e-9)
    np.testing.assert_allclose(inv.matrix, jac.T @ np.linalg.inv(jac @ jac.T + lam2 * np.eye(3)),
                               rtol=1e-9, atol=1e-12)


def test_damped_inverse_stays_bounded_approaching_a_singularity() -> None:
    max_damping = 0.05
    for s in [1e-2, 1e-4, 1e-6, 1e-9, 0.0]:
        jac = jacobian_with_singular_values([1.0, 0.5, s], seed=2)
        inv = damped_pseudo_inverse(jac, threshold=0.01, max_damping=max_damping)
        assert inv.damped and np.all(np.isfinite(inv.matrix))
        # sigma / (sigma^2 + lambda^2) <= 1 / (2 lambda) ...
        lam = math.sqrt(inv.damping)
        assert np.linalg.norm(inv.matrix, 2) <= 1.0 / (2.0 * lam) + 1e-9
        if s <= 1e-6:  # ... and lambda -> max_damping as w -> 0: at most 1 / (2 * 0.05) = 10
            assert np.linalg.norm(inv.matrix, 2) <= 10.0 + 1e-6


def test_damping_switches_on_continuously_at_the_threshold() -> None:
    # Scale the smallest singular value so that w crosses the threshold.
    values = []
    for s in np.linspace(0.018, 0.022, 41):
        jac = jacobian_with_singular_values([1.0, 0.5, s], seed=3)  # w = 0.5 s
        values.append(damped_pseudo_inverse(jac, 0.01, 0.05).matrix)
    steps = [np.max(np.abs(b - a)) for a, b in zip(values, values[1:], strict=False)]
    assert max(steps) < 3.0 * np.median(steps)  # no jump at w = w0 (s = 0.02)


@pytest.mark.parametrize("s", [0.0, 1e-9])
def test_without_damping_a_singular_jacobian_gets_a_finite_truncated_pseudo_inverse(s) -> None:
    jac = jacobian_with_singular_values([1.0, 0.5, s], seed=4)
    for threshold, max_damping in [(0.01, 0.0), (0.0, 0.05)]:
        x = damped_pseudo_inverse(jac, threshold=threshold, max_damping=max_damping).matrix
        assert np.all(np.isfinite(x)) and np.linalg.norm(x, 2) < 1e3
        # Moore-Penrose conditions of the rank-2 part: J X J = J, X J X = X, (X J)^T = X J.
        np.testing.assert_allclose(jac @ x @ jac, jac, atol=1e-8)
        np.testing.assert_allclose(x @ jac @ x, x, atol=1e-8)
        np.testing.assert_allclose((x @ jac).T, x @ jac, atol=1e-8)


def test_the_real_arm_near_its_singular_pose_gets_bounded_joint_velocities(arm) -> None:
    jac = arm.position_jacobian(SINGULAR_Q)
    assert manipulability(jac) < 1e-5  # the pose really is singular
    inv = damped_pseudo_inverse(jac, 0.01, 0.05)
    assert inv.damped
    assert np.linalg.norm(inv.matrix, 2) <= 10.0 + 1e-9
    plain = np.linalg.norm(jac.T @ np.linalg.pinv(jac @ jac.T), 2)
    assert plain > 1e3  # what eq 14 alone would command


def test_null_space_projector_annihilates_the_task_and_is_idempotent(arm) -> None:
    rng = np.random.default_rng(33)
    for _ in range(100):
        jac = arm.position_jacobian(arm.random_configuration(rng))
        inv = damped_pseudo_inverse(jac, 0.01, 0.05).matrix
        n = null_space_projector(jac, inv)
        np.testing.assert_allclose(jac @ n, 0.0, atol=1e-12)
        np.testing.assert_allclose(n @ n, n, atol=1e-12)
        np.testing.assert_allclose(n, n.T, atol=1e-12)
        v = rng.normal(size=7)
        np.testing.assert_allclose(project_null(jac, inv, v), n @ v, atol=1e-12)


# ---- flow gradient (eq 29) ----------------------------------------------------------------

def test_flow_gradient_is_the_derivative_of_the_flow_index_wrt_joint_velocity(arm) -> None:
    """Eq 29 vs central differences of H(q_dot) = sum Q_i + Q_l (eq 26) away from q_dot_i = 0."""
    rng = np.random.default_rng(34)
    h = 1e-7
    for _ in range(200):
        q = arm.random_configuration(rng)
        qdot = rng.uniform(0.05, 1.0, 7) * rng.choice([-1.0, 1.0], 7)
        rates = FlowRates.at(arm.cylinders, q)
        grad = rates.gradient(qdot)
        for i in range(7):
            e = np.zeros(7)
            e[i] = h
            fd = (arm.demand_flow(q, qdot + e) - arm.demand_flow(q, qdot - e)) / (2 * h)
            # dH/dq_dot_i = G_i sign(q_dot_i); eq 29's f_i A_i is its magnitude.
            assert grad[i] == pytest.approx(abs(fd), rel=1e-6)
            assert math.copysign(1.0, fd) == math.copysign(1.0, qdot[i])
        np.testing.assert_allclose(rates.joint_flows(qdot), arm.joint_flows(q, qdot), rtol=1e-14)


# ---- joint limits (eqs 32-33) -------------------------------------------------------------

def index_by_hand(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Eq 32 written out."""
    n = len(q)
    return sum((hi[i] - lo[i]) ** 2 / ((hi[i] - q[i]) * (q[i] - lo[i])) / n for i in range(n))


def test_limit_index_is_eq_32_and_its_gradient_matches_central_differences(arm) -> None:
    rng = np.random.default_rng(35)
    h = 1e-5
    lo, hi = arm.lower, arm.upper
    for _ in range(300):
        q = arm.random_configuration(rng, margin=0.02)
        assert limit_index(q, lo, hi) == pytest.approx(index_by_hand(q, lo, hi), rel=1e-12)
        grad = limit_gradient(q, lo, hi)
        for i in range(7):
            e = np.zeros(7)
            e[i] = h
            fd = (index_by_hand(q + e, lo, hi) - index_by_hand(q - e, lo, hi)) / (2 * h)
            assert grad[i] == pytest.approx(fd, rel=1e-5, abs=1e-7)


def test_limit_gradient_is_zero_at_mid_range_and_points_outward_near_each_limit(arm) -> None:
    lo, hi = arm.lower, arm.upper
    mid = 0.5 * (lo + hi)
    np.testing.assert_allclose(limit_gradient(mid, lo, hi), 0.0, atol=1e-12)
    near_hi = hi - 0.01 * (hi - lo)
    near_lo = lo + 0.01 * (hi - lo)
    assert np.all(limit_gradient(near_hi, lo, hi) > 0)  # -k_m grad M pushes back down
    assert np.all(limit_gradient(near_lo, lo, hi) < 0)


def test_limit_gradient_is_finite_on_and_beyond_the_limits(arm) -> None:
    lo, hi = arm.lower, arm.upper
    for q in [lo, hi, lo - 0.3, hi + 0.3, np.where(np.arange(7) % 2 == 0, lo, hi)]:
        g = limit_gradient(q, lo, hi)
        assert np.all(np.isfinite(g))
    assert np.all(limit_gradient(hi + 0.3, lo, hi) > 0)
    assert np.all(limit_gradient(lo - 0.3, lo, hi) < 0)


def test_near_limit_means_within_the_fraction_of_the_range(arm) -> None:
    lo, hi = arm.lower, arm.upper
    mid = 0.5 * (lo + hi)
    assert not near_limit(mid, lo, hi, 0.1)
    for i in range(7):
        q = mid.copy()
        q[i] = lo[i] + 0.09 * (hi[i] - lo[i])
        assert near_limit(q, lo, hi, 0.1)
        q[i] = hi[i] - 0.11 * (hi[i] - lo[i])
        assert not near_limit(q, lo, hi, 0.1)
        q[i] = hi[i] + 0.5
        assert near_limit(q, lo, hi, 0.1)


def test_joint_velocity_bounds_keep_q_inside_and_respect_velocity_limits(arm) -> None:
    rng = np.random.default_rng(36)
    dt, margin = 0.01, math.radians(1.0)
    for _ in range(2000):
        # Include states near, on and beyond the limits.
        q = rng.uniform(arm.lower - 0.05, arm.upper + 0.05)
        b = joint_velocity_bounds(arm, q, dt, margin)
        assert np.all(b.lower <= 0.0) and np.all(b.upper >= 0.0)  # holding is always allowed
        assert np.all(b.lower >= -arm.velocity_limits) and np.all(b.upper <= arm.velocity_limits)
        for qdot in (b.lower, b.upper, b.clip(rng.normal(0.0, 5.0, 7))):
            q_next = q + qdot * dt
            inside = (q >= arm.lower + margin) & (q <= arm.upper - margin)
            assert np.all(q_next[inside] >= arm.lower[inside] + margin - 1e-12)
            assert np.all(q_next[inside] <= arm.upper[inside] - margin + 1e-12)
            # A joint outside never moves further out.
            above, below = q > arm.upper - margin, q < arm.lower + margin
            assert np.all(q_next[above] <= q[above] + 1e-15)
            assert np.all(q_next[below] >= q[below] - 1e-15)


def test_joint_velocity_bounds_reach_the_velocity_limit_at_mid_range(arm) -> None:
    b = joint_velocity_bounds(arm, 0.5 * (arm.lower + arm.upper), 0.01, 0.0)
    np.testing.assert_allclose(b.upper, arm.velocity_limits)
    np.testing.assert_allclose(b.lower, -arm.velocity_limits)


def test_joint_velocity_bounds_reject_a_bad_step_or_margin(arm) -> None:
    q = np.zeros(7)
    with pytest.raises(ValueError, match="dt"):
        joint_velocity_bounds(arm, q, 0.0, 0.0)
    with pytest.raises(ValueError, match="margin"):
        joint_velocity_bounds(arm, q, 0.01, float("nan"))


# ---- flow cap (eqs 20-23) -----------------------------------------------------------------

def test_correction_coefficient_is_continuous_and_one_below_the_threshold() -> None:
    q_f = 25.0
    assert correction_coefficient(0.0, q_f) == 1.0
    assert correction_coefficient(q_f, q_f) == 1.0
    assert correction_coefficient(q_f * (1 + 1e-12), q_f) == pytest.approx(1.0, abs=1e-11)
    assert correction_coefficient(50.0, q_f) == pytest.approx(0.5)


def test_capped_flow_never_exceeds_q_f_plus_leakage(arm) -> None:
    rng = np.random.default_rng(37)
    q_f, q_l = 15.0e-3 / 60, 0.5e-3 / 60
    for _ in range(500):
        q = arm.random_configuration(rng)
        qdot = rng.normal(size=7) * 10.0 ** rng.uniform(-3, 4)
        cap = cap_flow(qdot, arm.joint_flows(q, qdot), q_f, q_l)
        recomputed = arm.demand_flow(q, cap.qdot)  # eq 22 from scratch (Q_l = 0.5 L/min)
        assert recomputed <= q_f + q_l + 1e-15
        assert cap.demand_after == pytest.approx(recomputed, rel=1e-12)
        assert cap.demand_before == pytest.approx(arm.demand_flow(q, qdot), rel=1e-12)
        np.testing.assert_allclose(cap.qdot, cap.k_n * qdot, rtol=1e-15)  # eq 21
        if cap.k_n < 1.0:
            assert cap.demand_after == pytest.approx(q_f + q_l, rel=1e-12)  # eq 23
        else:
            assert cap.demand_before - q_l <= q_f
