"""Eq 36 (circle target in the x = x0 plane) and eq 37 (artificial potential field).

`CircleTarget` lives with the config that reads it (`hydroarm_control.model.circle`) and is
re-exported here; `clip_speed` is the one endpoint speed limit (eq 37 and teleop alike).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.circle import CircleTarget
from hydroarm_control.model.config import PlannerConfig

__all__ = ["CircleTarget", "PotentialFieldPlanner", "clip_speed"]


def clip_speed(v: FloatArray, max_speed: float) -> FloatArray:
    """`v` [m/s] with its norm clipped to `max_speed` [m/s] (a new array, direction kept)."""
    speed = float(np.linalg.norm(v))
    if speed > max_speed:
        return v * (max_speed / speed)
    return np.array(v, dtype=float)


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
        return clip_speed(v, self.max_speed)

    def predict(self, targets: FloatArray, current: FloatArray, dt: float) -> FloatArray:
        """The endpoint path eq 37 commands ahead, under perfect tracking (the preview).

        `targets` (K, 3) are x_t at now, now + dt, ...; returns x_c at now + dt .. now + K dt:
        x_(k+1) = x_k + dt v(x_t,k, x_k), v this planner's (capped) eq 37 velocity [m].
        """
        # Plain floats: the same arithmetic as `velocity`, ~30x faster than numpy per point
        # (a preview is a few hundred points, every control step).
        kv, vmax = self.k_v, self.max_speed
        x0, x1, x2 = (float(v) for v in np.asarray(current, dtype=float))
        rows = []
        for a, b, c in np.asarray(targets, dtype=float).tolist():
            v0, v1, v2 = kv * (a - x0), kv * (b - x1), kv * (c - x2)
            speed = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            if speed > vmax:
                f = vmax / speed
                v0, v1, v2 = v0 * f, v1 * f, v2 * f
            x0, x1, x2 = x0 + dt * v0, x1 + dt * v1, x2 + dt * v2
            rows.append((x0, x1, x2))
        return np.array(rows, dtype=float).reshape(len(rows), 3)
