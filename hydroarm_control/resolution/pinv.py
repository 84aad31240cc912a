"""Damped pseudo-inverse of the 3x7 position Jacobian and its null-space projector (eqs 14, 25).

Far from a singularity this is the paper's plain pseudo-inverse, eq 14:

    J+ = J^T (J J^T)^-1                                   [rad/m]

Near one, J J^T becomes ill-conditioned and J+ blows up, so hydroarm switches to damped least
squares (Nakamura and Hanafusa 1986; Chiaverini 1997) below a manipulability threshold w0:

    w   = sqrt(det(J J^T))                                [m^3] (Yoshikawa's manipulability)
    w >= w0:  J# = J+                                     (exactly eq 14, no damping)
    w <  w0:  J# = J^T (J J^T + lambda^2 I)^-1,  lambda^2 = max_damping^2 (1 - w / w0)^2   [m^2]

lambda^2 rises continuously from 0 at w = w0 to max_damping^2 at w = 0, so the joint velocities
stay bounded (|J#| <= 1 / (2 lambda)) and do not jump at the threshold. The null-space projector of
eq 25 is N = I - J# J; it is an exact projector (J N = 0, eq 35) only when J# = J+.

The 3x3 inverse is written out in closed form (cofactors of the symmetric matrix): the same
cofactors give det(J J^T), and it is several times faster than numpy.linalg for a 3x3 matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import numpy as np

from hydroarm_base.typing import FloatArray

# (J J^T + lambda^2 I) is treated as numerically singular when det <= _SINGULAR * trace^3, i.e.
# roughly when its eigenvalue ratio is below 1e-12 (singular values of J below 1e-6 of the
# largest). That can only happen with max_damping = 0 or threshold = 0; the truncated SVD
# pseudo-inverse (singular values below _RCOND of the largest dropped) is used then.
_SINGULAR = 1e-12
_RCOND = 1e-6


@dataclass(frozen=True)
class DampedInverse:
    """J# of one Jacobian with the diagnostics the Resolution reports."""

    matrix: FloatArray  # J# (7x3) [rad/m]
    manipulability: float  # w = sqrt(det(J J^T)) [m^3]
    damped: bool  # w < threshold: damped least squares was used
    damping: float  # lambda^2 [m^2] (0.0 when not damped)


def _sym3_cofactors(a: float, b: float, c: float, d: float, e: float, f: float
                    ) -> tuple[float, tuple[float, ...]]:
    """det and cofactors of [[a, b, c], [b, d, e], [c, e, f]] (symmetric, so adj = cofactors)."""
    c00 = d * f - e * e
    c01 = c * e - b * f
    c02 = b * e - c * d
    c11 = a * f - c * c
    c12 = b * c - a * e
    c22 = a * d - b * b
    det = a * c00 + b * c01 + c * c02
    return det, (c00, c01, c02, c01, c11, c12, c02, c12, c22)


def manipulability(jacobian: FloatArray) -> float:
    """w = sqrt(det(J J^T)) [m^3] for a 3xn Jacobian (0 at a singularity)."""
    a, b, c, _, d, e, _, _, f = (jacobian @ jacobian.T).ravel().tolist()
    det, _ = _sym3_cofactors(a, b, c, d, e, f)
    return math.sqrt(det) if det > 0.0 else 0.0


def damped_pseudo_inverse(jacobian: FloatArray, threshold: float, max_damping: float
                          ) -> DampedInverse:
    """J# of a 3xn Jacobian: eq 14 when w >= `threshold` [m^3], damped least squares below.

    `max_damping` [m] is lambda at w = 0. If the (damped) J J^T is still numerically singular
    (only possible with max_damping = 0 or threshold = 0) the truncated SVD pseudo-inverse is used,
    so the result is always finite.
    """
    a, b, c, _, d, e, _, _, f = (jacobian @ jacobian.T).ravel().tolist()
    det, cof = _sym3_cofactors(a, b, c, d, e, f)
    w = math.sqrt(det) if det > 0.0 else 0.0
    damping = 0.0
    damped = w < threshold
    if damped:
        damping = max_damping * max_damping * (1.0 - w / threshold) ** 2
        det, cof = _sym3_cofactors(a + damping, b, c, d + damping, e, f + damping)
    trace = a + d + f + 3.0 * damping
    if det <= _SINGULAR * trace * trace * trace:
        matrix = np.linalg.pinv(jacobian, rcond=_RCOND)
    else:
        inv = np.array(cof).reshape(3, 3)
        inv /= det
        matrix = jacobian.T @ inv
    return DampedInverse(matrix=cast(FloatArray, matrix), manipulability=w, damped=damped,
                         damping=damping)


def null_space_projector(jacobian: FloatArray, inverse: FloatArray) -> FloatArray:
    """N = I - J# J of eq 25 (n x n)."""
    n = jacobian.shape[1]
    return np.eye(n) - inverse @ jacobian


def project_null(jacobian: FloatArray, inverse: FloatArray, v: FloatArray) -> FloatArray:
    """N v = v - J# (J v) without forming the n x n projector (what the hot path uses)."""
    return v - inverse @ (jacobian @ v)
