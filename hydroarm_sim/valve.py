"""Four-way critical-centre servo valve: spool dynamics and orifice flow per metering edge.

Orifice (turbulent) flow through one metering edge: Q = K x r(dp), with the smooth, sign-safe
regularised root

    r(dp) = dp / (dp^2 + a^2)^(1/4),     r'(dp) = (dp^2/2 + a^2) / (dp^2 + a^2)^(5/4) > 0,

which is sign(dp) sqrt(|dp|) for |dp| >> a and has the finite slope 1/sqrt(a) at dp = 0 (the
pure root has an infinite one, which no implicit step can linearise). K [m^3/(s sqrt(Pa))] is
the rated flow at full opening divided by the root of the rated edge drop.

Critical centre: for x >= 0 the edges P->A and B->T are open, for x < 0 P->B and A->T; at x = 0
every edge is closed (leakage is modelled separately, P->T, laminar).

Spool: x'' = w^2 (u - x) - 2 zeta w x' (second order) or x' = (u - x) w (first order, w = 2 pi
f_bw), discretised exactly for a command held over the sub-step (zero-order hold), travel
limited to |x| <= 1.

The compiled flow equations are in hydroarm_sim.kernel; this module holds the numpy reference
of the root and the exact spool discretisation.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm


def regularised_root(dp: ArrayLike, a: float) -> NDArray[np.float64]:
    """r(dp) [sqrt(Pa)], the regularised signed root (numpy reference of hydroarm_sim.kernel)."""
    d = np.asarray(dp, dtype=float)
    return d / (d * d + a * a) ** 0.25


def spool_transition(model: str, bandwidth_hz: float, damping: float,
                     h: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact ZOH discretisation (Phi, Gamma) of the spool over a step h [s].

    State (x, x'); x_{k+1} = Phi x_k + Gamma u_k. First order leaves x' = 0.
    """
    w = 2.0 * math.pi * bandwidth_hz
    if model == "first_order":
        e = math.exp(-w * h)
        return np.array([[e, 0.0], [0.0, 0.0]]), np.array([1.0 - e, 0.0])
    a = np.array([[0.0, 1.0], [-w * w, -2.0 * damping * w]])
    b = np.array([0.0, w * w])
    # Augmented exponential gives Phi and Gamma = int_0^h e^{A s} ds B in one go.
    aug = np.zeros((3, 3))
    aug[:2, :2] = a
    aug[:2, 2] = b
    e = expm(aug * h)
    return np.ascontiguousarray(e[:2, :2]), np.ascontiguousarray(e[:2, 2])
