"""The eq 36 circle: the one record for the config's `planner.circle` and the target path.

    x(t) = x0,  y(t) = y0 + R cos(w t),  z(t) = z0 + R sin(w t)        (eq 36)

It lives with the config because `config/hydroarm.yaml` is read into it
(`PlannerConfig.circle`); `hydroarm_control.planning` re-exports it as the target path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hydroarm_base.typing import FloatArray

if TYPE_CHECKING:
    from hydroarm_control.model.config import PlannerConfig


@dataclass(frozen=True)
class CircleTarget:
    """Eq 36: x = x0, y = y0 + R cos(w t), z = z0 + R sin(w t); t is the algorithm time [s]."""

    center: tuple[float, float, float]  # [m]
    radius: float  # [m]
    omega: float  # [rad/s]

    @classmethod
    def from_config(cls, config: PlannerConfig) -> CircleTarget:
        """The config's circle (`planner.circle` of config/hydroarm.yaml)."""
        return config.circle

    def point(self, t: float) -> FloatArray:
        x0, y0, z0 = self.center
        return np.array([x0, y0 + self.radius * math.cos(self.omega * t),
                         z0 + self.radius * math.sin(self.omega * t)])
