"""Cylinder driving model and flows (eqs 4-11, 15-19), against Table 2 written out here."""

from __future__ import annotations

import math

import numpy as np
import pytest

LPM = 1e-3 / 60.0
# Table 2: joint -> (b [cm], c [cm], phi [deg], A_i1 [cm^2], A_i2 [cm^2]); swing: cm^3/deg.
LINEAR = {
    1: (20.0, 80.126, 102.83, 31.172, 21.551),
    3: (15.0, 67.319, 21.95, 31.172, 21.551),
    4: (10.0, 41.445, 80.28, 15.904, 8.836),
    5: (10.2, 41.775, 90.0, 15.904, 10.996),
}
SWING = {0: 5.52, 2: 1.24, 6: 1.24}  # cm^3/deg, A_i1 = A_i2


def gamma_by_hand(i: int, qi: float) -> float:
    """Eq 7 for linear joint index i (0-based) in SI [m/rad]."""
    b, c, phi, _, _ = LINEAR[i]
    b, c, beta = b * 1e-2, c * 1e-2, qi + math.radians(phi)
    return b * c * math.sin(beta) / math.sqrt(b * b + c * c - 2 * b * c * math.cos(beta))


def length_by_hand(i: int, qi: float) -> float:
    """Eq 4 [m]."""
    b, c, phi, _, _ = LINEAR[i]
    b, c, beta = b * 1e-2, c * 1e-2, qi + math.radians(phi)
    return math.sqrt(b * b + c * c - 2 * b * c * math.cos(beta))


def flow_by_hand(i: int, qi: float, qdi: float) -> float:
    """Eq 19 for joint index i [m^3/s]: rodless area when q_dot >= 0, rod side otherwise."""
    if i in SWING:
        disp = SWING[i] * 1e-6 * 180.0 / math.pi  # cm^3/deg -> m^3/rad
        return disp * abs(qdi)
    _, _, _, a1, a2 = LINEAR[i]
    f = gamma_by_hand(i, qi)
    return f * a1 * 1e-4 * qdi if qdi >= 0 else -f * a2 * 1e-4 * qdi


def test_velocity_ratio_is_eq_7_and_one_for_swing_joints(arm) -> None:
    rng = np.random.default_rng(21)
    for _ in range(200):
        q = arm.random_configuration(rng)
        f = arm.velocity_ratios(q)
        for i in range(7):
            want = gamma_by_hand(i, q[i]) if i in LINEAR else 1.0
            assert f[i] == pytest.approx(want, rel=1e-12, abs=0)


def test_cylinder_length_is_eq_4_and_gamma_is_its_derivative(arm) -> None:
    rng = np.random.default_rng(22)
    h = 1e-6
    for _ in range(200):
        q = arm.random_configuration(rng)
        lengths = arm.cylinder_lengths(q)
        f = arm.velocity_ratios(q)
        for i in LINEAR:
            assert lengths[i] == pytest.approx(length_by_hand(i, q[i]), rel=1e-12)
            dq = np.zeros(7)
            dq[i] = h
            fd = (arm.cylinder_lengths(q + dq)[i] - arm.cylinder_lengths(q - dq)[i]) / (2 * h)
            assert f[i] == pytest.approx(fd, rel=1e-7, abs=1e-12)
        for i in SWING:  # eq 8: the swing angle is the joint angle
            assert lengths[i] == q[i]


def test_eq_5_inverts_eq_4_over_the_joint_limits(arm) -> None:
    rng = np.random.default_rng(23)
    for _ in range(200):
        q = arm.random_configuration(rng)
        back = arm.cylinders.joint_angles(arm.cylinder_lengths(q))
        np.testing.assert_allclose(back, q, atol=1e-9)


def test_positive_joint_velocity_extends_every_cylinder_over_its_whole_range(arm) -> None:
    for i in range(7):
        grid = np.linspace(arm.lower[i], arm.upper[i], 2001)
        q = np.zeros((grid.size, 7))
        q[:, i] = grid
        lengths = np.array([arm.cylinder_lengths(row)[i] for row in q])
        assert np.all(np.diff(lengths) > 0.0), f"joint {i + 1}: length not increasing with q"
        velocities = np.array([arm.cylinder_velocities(row, np.eye(7)[i])[i] for row in q])
        assert np.all(velocities > 0.0), f"joint {i + 1}: q_dot > 0 does not extend"


def test_joint_flows_are_eq_19_by_hand_in_both_directions(arm) -> None:
    rng = np.random.default_rng(24)
    seen_pos = seen_neg = 0
    for _ in range(300):
        q = arm.random_configuration(rng)
        qdot = rng.uniform(-1.0, 1.0, 7)
        flows = arm.joint_flows(q, qdot)
        for i in range(7):
            assert flows[i] == pytest.approx(flow_by_hand(i, q[i], qdot[i]), rel=1e-12, abs=0)
        seen_pos += int(np.sum(qdot > 0))
        seen_neg += int(np.sum(qdot < 0))
        assert arm.demand_flow(q, qdot) == pytest.approx(
            sum(flow_by_hand(i, q[i], qdot[i]) for i in range(7)) + 0.5 * LPM, rel=1e-12)
    assert seen_pos > 500 and seen_neg > 500


def test_retracting_a_linear_cylinder_uses_the_smaller_rod_side_area(arm) -> None:
    q = np.radians([0, -30, 0, 60, 0, 0, 0])
    for i, (_, _, _, a1, a2) in LINEAR.items():
        e = np.zeros(7)
        e[i] = 0.1
        ratio = arm.joint_flows(q, -e)[i] / arm.joint_flows(q, e)[i]
        assert ratio == pytest.approx(a2 / a1, rel=1e-12)
    for i in SWING:
        e = np.zeros(7)
        e[i] = 0.1
        assert arm.joint_flows(q, -e)[i] == pytest.approx(arm.joint_flows(q, e)[i], rel=1e-15)


def test_flows_are_zero_at_zero_velocity_and_never_negative(arm) -> None:
    rng = np.random.default_rng(25)
    for _ in range(300):
        q = arm.random_configuration(rng)
        assert np.all(arm.joint_flows(q, np.zeros(7)) == 0.0)
        assert arm.demand_flow(q, np.zeros(7)) == pytest.approx(0.5 * LPM, rel=1e-15)
        assert np.all(arm.joint_flows(q, rng.normal(0.0, 2.0, 7)) >= 0.0)


def rate_by_hand(i: int, qi: float, qdi: float) -> float:
    """Eq 16, G_i = f_i(q_i) A_i [m^3/rad], with eq 19's area for the direction of motion."""
    if i in SWING:
        return SWING[i] * 1e-6 * 180.0 / math.pi
    _, _, _, a1, a2 = LINEAR[i]
    return abs(gamma_by_hand(i, qi)) * (a1 if qdi >= 0 else a2) * 1e-4


def test_flow_consumption_rate_is_eq_16_with_the_direction_area(arm) -> None:
    """G_i from Table 2 and eq 7 written out, not from the flows; Figure 4's ordering."""
    rng = np.random.default_rng(26)
    for _ in range(100):
        q = arm.random_configuration(rng)
        qdot = rng.uniform(-1.0, 1.0, 7)
        g = arm.flow_consumption_rates(q, qdot)
        want = [rate_by_hand(i, q[i], qdot[i]) for i in range(7)]
        np.testing.assert_allclose(g, want, rtol=1e-12)
    # Figure 4: joint 2 consumes the most, then joint 4; joints 5 and 6 much less (start pose)
    q0 = np.radians([0, -30, 0, 60, 0, 0, 0])
    g = arm.flow_consumption_rates(q0, np.ones(7))
    assert g[1] > g[3] > max(g[4], g[5])
