"""Independent reference computations for the node tests (no hydroarm algorithm code)."""

from __future__ import annotations

import math

import numpy as np

from hydroarm_control.model.config import HydroarmConfig


def dh_tool_position(cfg: HydroarmConfig, q: np.ndarray) -> np.ndarray:
    """Eqs 1-3 written out: the product of standard DH transforms, theta_i = q_i + offset_i."""
    t = np.eye(4)
    for j, qi in zip(cfg.joints, q, strict=True):
        th = qi + j.theta_offset
        ct, st = math.cos(th), math.sin(th)
        ca, sa = math.cos(j.alpha), math.sin(j.alpha)
        t = t @ np.array([[ct, -st * ca, st * sa, j.a * ct],
                          [st, ct * ca, -ct * sa, j.a * st],
                          [0.0, sa, ca, j.d],
                          [0.0, 0.0, 0.0, 1.0]])
    return t[:3, 3]


def fd_jacobian(cfg: HydroarmConfig, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central-difference position Jacobian of `dh_tool_position` [m/rad]."""
    cols = []
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = h
        cols.append((dh_tool_position(cfg, q + dq) - dh_tool_position(cfg, q - dq)) / (2 * h))
    return np.column_stack(cols)


def eq37(k_v: float, max_speed: float, target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """xdot = k_v (x_t - x_c), norm clipped to max_speed."""
    v = k_v * (np.asarray(target) - np.asarray(current))
    s = float(np.linalg.norm(v))
    return v * (max_speed / s) if s > max_speed else v


def eq36(center: tuple[float, float, float], radius: float, omega: float, t: float
         ) -> np.ndarray:
    x0, y0, z0 = center
    return np.array([x0, y0 + radius * math.cos(omega * t), z0 + radius * math.sin(omega * t)])
