"""Eq 36 (circle target in the x = x0 plane) and eq 37 (artificial potential field)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hydroarm_control.model.config import PlannerConfig

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class CircleTarget:
    """Eq 36: x = x0, y = y0 + R cos(w t), z = z0 + R sin(w t); t is the algorithm time [s]."""

    center: tuple[float, float, float]  # [m]
    radius: float  # [m]
    omega: float  # [rad/s]

    @classmethod
    def from_config(cls, config: PlannerConfig) -> CircleTarget:
        c = config.circle
        return cls(center=c.center, radius=c.radius, omega=c.omega)

    def point(self, t: float) -> FloatArray:
        x0, y0, z0 = self.center
        return np.array([x0, y0 + self.radius * math.cos(self.omega * t),
                         z0 + self.radius * math.sin(self.omega * t)])


@dataclass(frozen=True)
class PotentialFieldPlanner:
    """Eq 37: xdot = k_v (x_t - x_c), its norm clipped to `max_speed` (not in the paper)."""

    k_v: float  # [1/s]
    max_speed: float  # [m/s]

    @classmethod
    def from_config(cls, config: PlannerConfig) -> PotentialFieldPlanner:
        return cls(k_v=config.k_v, max_speed=config.max_speed)

    def velocity(self, target: FloatArray, current: FloatArray) -> FloatArray:
        v = self.k_v * (np.asarray(target, dtype=float) - np.asarray(current, dtype=float))
        speed = float(np.linalg.norm(v))
        if speed > self.max_speed:
            v *= self.max_speed / speed
        return v
