"""Forward kinematics (eqs 1-3) and the position Jacobian (eq 13) of the Pinocchio arm.

The DH product is written out here from Table 1 of the paper, independently of the config parser
and the URDF generator, so a wrong YAML row, a wrong unit conversion or a wrong URDF origin fails.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

# Table 1 of the paper: theta_i = q_i + offset [deg], d_i [mm], a_i [mm], alpha_i [deg], limits.
# Joint 7's theta reads "97" in the OCR'd seed text; it is q_7 (offset 0).
TABLE1 = [
    (-90.0, 1015.0, 55.0, -90.0, (-45.0, 45.0)),
    (-90.0, 0.0, 225.0, 90.0, (-60.0, 40.0)),
    (0.0, 846.0, 0.0, -90.0, (-45.0, 45.0)),
    (-90.0, 0.0, 360.0, 0.0, (0.0, 120.0)),
    (0.0, 0.0, 0.0, -90.0, (-40.0, 40.0)),
    (90.0, 464.0, 0.0, 90.0, (-40.0, 40.0)),
    (0.0, 277.0, 0.0, 0.0, (-135.0, 135.0)),
]


def dh_matrix(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """Eq 2, element by element."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def dh_forward(q: np.ndarray) -> np.ndarray:
    """Eq 3: T_0^7 = A_0^1 ... A_6^7 with Table 1 in SI."""
    t = np.eye(4)
    for qi, (off, d, a, alpha, _) in zip(q, TABLE1, strict=True):
        t = t @ dh_matrix(qi + math.radians(off), d * 1e-3, a * 1e-3, math.radians(alpha))
    return t


def random_poses(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lo = np.radians([row[4][0] for row in TABLE1])
    hi = np.radians([row[4][1] for row in TABLE1])
    return rng.uniform(lo, hi, size=(count, 7))


def test_limits_in_the_model_are_table_1s(arm) -> None:
    np.testing.assert_allclose(arm.lower, np.radians([r[4][0] for r in TABLE1]), atol=1e-15)
    np.testing.assert_allclose(arm.upper, np.radians([r[4][1] for r in TABLE1]), atol=1e-15)


def test_forward_kinematics_at_the_null_position_is_the_dh_product(arm) -> None:
    t = arm.forward_kinematics(np.zeros(7))
    np.testing.assert_allclose(t, dh_forward(np.zeros(7)), atol=1e-12)
    # The null position by hand (Figure 2): a1 points back along -y, a2 up, d3 and a4 forward
    # along +y, d6 up, d7 forward: y = -a1 + d3 + a4 + d7, z = d1 + a2 + d6 [m].
    np.testing.assert_allclose(t[:3, 3], [0.0, -0.055 + 0.846 + 0.360 + 0.277,
                                          1.015 + 0.225 + 0.464], atol=1e-12)


@pytest.mark.parametrize("q_deg", [
    [0, -30, 0, 60, 0, 0, 0],  # Section 4.2 start
    [45, 40, 45, 120, 40, 40, 135],
    [-45, -60, -45, 0, -40, -40, -135],
    [10, -20, 30, 45, -15, 25, 90],
    [-30, 15, -10, 100, 35, -35, -60],
])
def test_forward_kinematics_at_several_poses_is_the_dh_product(arm, q_deg) -> None:
    q = np.radians(q_deg)
    np.testing.assert_allclose(arm.forward_kinematics(q), dh_forward(q), atol=1e-12)
    np.testing.assert_allclose(arm.tool_position(q), dh_forward(q)[:3, 3], atol=1e-12)


def test_forward_kinematics_matches_the_dh_product_at_random_poses(arm) -> None:
    for q in random_poses(100, seed=11):
        np.testing.assert_allclose(arm.forward_kinematics(q), dh_forward(q), atol=1e-12)


def test_position_jacobian_matches_central_differences_of_fk_at_random_poses(arm) -> None:
    h = 1e-6
    poses = random_poses(250, seed=12)
    worst = 0.0
    for q in poses:
        jac = arm.position_jacobian(q)
        assert jac.shape == (3, 7)
        fd = np.empty((3, 7))
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = h
            fd[:, i] = (dh_forward(q + dq)[:3, 3] - dh_forward(q - dq)[:3, 3]) / (2 * h)
        worst = max(worst, float(np.max(np.abs(jac - fd))))
    assert worst < 1e-8


def test_kinematics_returns_position_and_jacobian_of_the_same_q(arm) -> None:
    for q in random_poses(20, seed=13):
        kin = arm.kinematics(q)
        np.testing.assert_allclose(kin.position, dh_forward(q)[:3, 3], atol=1e-12)
        np.testing.assert_allclose(kin.jacobian, arm.position_jacobian(q), atol=1e-15)


def test_the_hot_path_jacobian_is_the_position_jacobian_and_fk_moves_with_it(arm) -> None:
    """`task_jacobian` (validated q, what the methods use) is the one Jacobian: equal to the
    checked `position_jacobian` and to central differences of the DH product."""
    h = 1e-6
    for q in random_poses(30, seed=14):
        jac = arm.task_jacobian(np.asarray(q, dtype=float))
        np.testing.assert_array_equal(jac, arm.position_jacobian(q))
        fd = np.column_stack([(dh_forward(q + h * e)[:3, 3] - dh_forward(q - h * e)[:3, 3])
                              / (2 * h) for e in np.eye(7)])
        np.testing.assert_allclose(jac, fd, atol=1e-8)
        # the tool placement it leaves in pin_data is the one of q (kinematics reads it)
        np.testing.assert_allclose(arm.pin_data.oMf[arm.tool_frame_id].translation,
                                   dh_forward(q)[:3, 3], atol=1e-12)
