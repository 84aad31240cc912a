"""What the bridge lets through to the target: valve openings in [-1, 1], setpoints within limits.

Anything else raises `CommandRejected` (the core then sends null valves instead and counts it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from hydroarm_control.bridge.errors import CommandRejected
from hydroarm_control.model.config import HydroarmConfig
from hydroarm_msgs_py.udp_codec import N_JOINTS


@dataclass(frozen=True)
class CommandLimits:
    """Accepted setpoint ranges: positions in [lower - margin, upper + margin] [rad], |velocity|
    at most scale * velocity limit [rad/s]. Valve openings are always limited to [-1, 1]."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    max_velocity: tuple[float, ...]

    @classmethod
    def from_config(cls, arm: HydroarmConfig, margin: float = 0.0,
                    velocity_scale: float = 1.0) -> CommandLimits:
        return cls(
            lower=tuple(j.lower - margin for j in arm.joints),
            upper=tuple(j.upper + margin for j in arm.joints),
            max_velocity=tuple(j.velocity_limit * velocity_scale for j in arm.joints),
        )


def _vector(values: object, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as err:
        raise CommandRejected("malformed", f"{name}: {values!r} is not a list of numbers") \
            from err
    if len(out) != N_JOINTS:
        raise CommandRejected("length", f"{name}: {len(out)} values, expected {N_JOINTS}")
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise CommandRejected("non_finite", f"{name}[{i}] = {v!r}")
    return out


def check_valves(values: Sequence[float]) -> tuple[float, ...]:
    """Valve openings u_i [-]: 7 finite values in [-1, 1], else CommandRejected."""
    u = _vector(values, "valves")
    for i, v in enumerate(u):
        if not -1.0 <= v <= 1.0:
            raise CommandRejected("out_of_range", f"valves[{i}] = {v!r} outside [-1, 1]")
    return u


def check_setpoint(positions: Sequence[float], velocities: Sequence[float],
                   limits: CommandLimits) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Joint setpoints [rad], [rad/s] within `limits`, else CommandRejected."""
    q = _vector(positions, "positions")
    qd = _vector(velocities, "velocities")
    for i, v in enumerate(q):
        if not limits.lower[i] <= v <= limits.upper[i]:
            lo, hi = limits.lower[i], limits.upper[i]
            raise CommandRejected("out_of_range",
                                  f"positions[{i}] = {v!r} rad outside [{lo:.4f}, {hi:.4f}]")
    for i, v in enumerate(qd):
        if abs(v) > limits.max_velocity[i]:
            raise CommandRejected("out_of_range", f"velocities[{i}] = {v!r} rad/s beyond "
                                                  f"{limits.max_velocity[i]:.4f}")
    return q, qd
