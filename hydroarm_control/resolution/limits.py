"""Joint limits as small composable pieces: each gives per-joint bounds on q_dot for one step.

pink-style: a limit is one small class with `bounds(q, previous) -> (lower, upper)` [rad/s];
`JointLimits` intersects them into the `VelocityBounds` that saturation in the null space
(`sns`) and the `optimal` QP hold. Three limits (issue 11):

    VelocityLimit       -v_max <= q_dot <= v_max                          (arm.velocity_limits)
    ValveFlowLimit      G-_i(q) (-q_dot_i) <= c Q_v,i,  G+_i(q) q_dot_i <= c Q_v,i   (eqs 16, 19)
    PositionLimit       -v_b(q - q_min') <= q_dot <= v_b(q_max' - q)      braking-consistent
    AccelerationLimit   |q_dot - q_dot_prev| <= a dt                      (arm.acceleration_limits)

with Q_v,i the flow of joint i's valve at full command (pid.gains[].ff_flow_lpm, what the
feed-forward assumes), c = resolution.valve_flow_fraction and G+-_i the flow consumption rates of
eq 16 in each direction (eq 19: Q_i = G_i |q_dot_i|): a joint is not asked to move faster than
its valve can feed it (beyond that it lags its setpoint, and a lagging joint turns the endpoint
off its line); and q_min' = q_min + margin, q_max' = q_max - margin and v_b(d) the largest
speed from which a joint stops within d braking at its acceleration limit a (`braking_speed`,
about sqrt(2 a d)):
a joint approaching a limit slows down by at most a dt per step instead of stopping dead. A joint
already outside [q_min', q_max'] may move back (at up to v_max) but never further out.

The velocity and position limits always contain q_dot = 0 (holding still is allowed); the
acceleration limit does not (a moving joint cannot stop in one step). Where they disagree the
hard ones win: the acceleration interval is clamped into the hard box, so lower <= upper always.
Without a previous velocity (the first step, after a reset) the acceleration limit is not applied.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.cylinders import CylinderGeometry
from hydroarm_control.resolution.errors import ResolutionArgumentError
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import VelocityBounds


def braking_speed(distance: FloatArray, deceleration: FloatArray | float, dt: float
                  ) -> FloatArray:
    """Largest speed [rad/s] from which a joint stops within `distance` [rad] at `deceleration`.

    Braking by a dt per step from v = (m + theta) a dt (m whole, 0 <= theta < 1) covers
    dt (v + (v - a dt) + ... + (v - m a dt))
        = v^2 / (2 a) + v dt / 2 + a dt^2 theta (1 - theta) / 2,
    at most v^2 / (2 a) + v dt / 2 + a dt^2 / 8. So with d' = d - a dt^2 / 8,

        v_b = -a dt / 2 + sqrt((a dt / 2)^2 + 2 a d')

    stops within d exactly. A joint that rides this bound slows by a dt per step instead of
    stopping dead at the limit. v_b dt <= d, so it also keeps the joint inside over one step.
    """
    h = 0.5 * deceleration * dt
    d = np.maximum(distance - 0.125 * deceleration * dt * dt, 0.0)
    return -h + np.sqrt(h * h + 2.0 * deceleration * d)


class JointLimit(Protocol):
    """One limit: per-joint bounds lower <= q_dot <= upper [rad/s] at q [rad] for one step."""

    @property
    def hard(self) -> bool:  # hard limits always allow q_dot = 0 and win over soft ones
        ...

    def bounds(self, q: FloatArray, previous: FloatArray | None
               ) -> tuple[FloatArray, FloatArray] | None: ...


@dataclass(frozen=True)
class VelocityLimit:
    """-v_max <= q_dot <= v_max [rad/s]."""

    v_max: FloatArray
    hard: bool = True

    def bounds(self, q: FloatArray, previous: FloatArray | None
               ) -> tuple[FloatArray, FloatArray]:
        return -self.v_max, self.v_max


@dataclass(frozen=True)
class ValveFlowLimit:
    """|Q_i(q_i, q_dot_i)| <= capacity_i: the speed a joint's valve can feed at q (eq 19)."""

    cylinders: CylinderGeometry
    capacity: FloatArray  # [m^3/s] per joint (inf: no limit)
    hard: bool = True

    def bounds(self, q: FloatArray, previous: FloatArray | None
               ) -> tuple[FloatArray, FloatArray]:
        rates = FlowRates.at(self.cylinders, q)
        ones = np.ones(q.shape[0])
        g_plus, g_minus = rates.gradient(ones), rates.gradient(-ones)  # eq 16 per direction
        with np.errstate(divide="ignore"):
            return -self.capacity / g_minus, self.capacity / g_plus


@dataclass(frozen=True)
class PositionLimit:
    """Braking-consistent position limits (module docstring); `deceleration` per joint."""

    lower: FloatArray  # q_min' = Table 1 lower limit + margin [rad]
    upper: FloatArray  # q_max' [rad]
    deceleration: FloatArray  # [rad/s^2] (the acceleration limits)
    v_max: FloatArray  # a joint outside the range moves back at up to this [rad/s]
    dt: float  # [s]
    hard: bool = True

    def bounds(self, q: FloatArray, previous: FloatArray | None
               ) -> tuple[FloatArray, FloatArray]:
        up = braking_speed(self.upper - q, self.deceleration, self.dt)
        down = braking_speed(q - self.lower, self.deceleration, self.dt)
        lo = np.where(q < self.lower, 0.0, -down)
        hi = np.where(q > self.upper, 0.0, up)
        # Outside the range the way back is open (lo = 0 or hi = 0 above already bars the way
        # further out; braking_speed of a negative distance is 0).
        lo = np.where(q > self.upper, -self.v_max, lo)
        hi = np.where(q < self.lower, self.v_max, hi)
        return lo, hi


@dataclass(frozen=True)
class AccelerationLimit:
    """|q_dot - q_dot_prev| <= a dt (soft: clamped into the hard box; skipped without prev)."""

    a_max: FloatArray  # [rad/s^2]
    dt: float  # [s]
    hard: bool = False

    def bounds(self, q: FloatArray, previous: FloatArray | None
               ) -> tuple[FloatArray, FloatArray] | None:
        if previous is None:
            return None
        step = self.a_max * self.dt
        return previous - step, previous + step


@dataclass(frozen=True)
class JointLimits:
    """The limits a solver holds, composed: hard ones intersected, soft ones clamped into them."""

    limits: tuple[JointLimit, ...]

    @classmethod
    def for_model(cls, model: ArmModel, dt: float, margin: float = 0.0,
                  acceleration: float | None = 1.0, deceleration: FloatArray | None = None,
                  valve_fraction: float = 0.0) -> JointLimits:
        """Speed, valve flow (`valve_fraction` of each valve's full-command flow; 0: none),
        braking-consistent position (at the acceleration limits, or `deceleration`) and
        acceleration limits (times `acceleration`; None: none) of `model` over `dt` [s]."""
        if not dt > 0.0:
            raise ResolutionArgumentError(f"dt must be > 0, got {dt!r}")
        if not margin >= 0.0:
            raise ResolutionArgumentError(f"margin must be >= 0, got {margin!r}")
        lo_q, hi_q = model.lower + margin, model.upper - margin
        mid = 0.5 * (lo_q + hi_q)  # a margin wider than half a range shrinks it to its middle
        lo_q, hi_q = np.minimum(lo_q, mid), np.maximum(hi_q, mid)
        decel = model.acceleration_limits if deceleration is None else deceleration
        parts: list[JointLimit] = [
            VelocityLimit(model.velocity_limits),
            PositionLimit(lo_q, hi_q, np.asarray(decel, dtype=float), model.velocity_limits, dt),
        ]
        if valve_fraction > 0.0:
            full = np.array([g.ff_flow for g in model.config.pid.gains])
            cap = np.where(full > 0.0, valve_fraction * full, np.inf)
            parts.append(ValveFlowLimit(model.cylinders, cap))
        if acceleration is not None:
            parts.append(AccelerationLimit(model.acceleration_limits * acceleration, dt))
        return cls(tuple(parts))

    def hard_bounds(self, q: FloatArray, within: VelocityBounds | None = None) -> VelocityBounds:
        """The hard limits only (they always contain q_dot = 0), intersected with `within`."""
        return self._compose(q, None, within, soft=False)

    def bounds(self, q: FloatArray, previous: FloatArray | None,
               within: VelocityBounds | None = None) -> VelocityBounds:
        """All limits at q after `previous`; `within`: a further hard box (containing 0)."""
        return self._compose(q, previous, within, soft=True)

    def _compose(self, q: FloatArray, previous: FloatArray | None,
                 within: VelocityBounds | None, soft: bool) -> VelocityBounds:
        n = q.shape[0]
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        if within is not None:
            lo, hi = np.maximum(lo, within.lower), np.minimum(hi, within.upper)
        softs = []
        for limit in self.limits:
            b = limit.bounds(q, previous)
            if b is None:
                continue
            if limit.hard:
                lo, hi = np.maximum(lo, b[0]), np.minimum(hi, b[1])
            else:
                softs.append(b)
        if soft:
            for s_lo, s_hi in softs:
                lo, hi = np.clip(s_lo, lo, hi), np.clip(s_hi, lo, hi)
        return VelocityBounds(lower=lo, upper=hi)
