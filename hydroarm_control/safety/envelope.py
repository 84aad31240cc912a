"""The safety envelope: the last check before the valves (issue 12, docs/nodes.md).

Plain, ROS-free pieces, each one small class fed from the `safety:` section of
config/hydroarm.yaml (`SafetyConfig`) and the arm's joint limits (Table 1) and velocity limits:

- `StateCheck`: a joint state is plausible when every position is within the joint limits plus
  `state_position_margin`, every |velocity| within `state_velocity_scale` x the velocity limit,
  and the position moved since the previous accepted state no more than physics allows:
  |q - q_prev| <= state_velocity_scale x v_lim x dt + state_jump_margin, dt the stamp
  difference but at least `min_dt` (the sampling period: on wall time stamps are reception
  times, and two samples bunched by the network are still a period apart physically).
- `SetpointCheck`: a joint setpoint is accepted when every position is within the joint limits
  plus `setpoint_position_margin`, every |velocity| within `setpoint_velocity_scale` x v_lim, and
  each joint's setpoint is reachable: within setpoint_rate_scale x v_lim x dt +
  setpoint_rate_margin of the previous accepted setpoint (dt the stamp difference) or of the
  latest measured position (dt since that state, at least one period). The second reference
  admits the optimizer's legitimate jumps back to the measured position (resync, resume):
  a setpoint where the arm already is cannot move it.
- `ValveRateLimiter`: a valve command moves each opening by at most `valve_rate` x dt from the
  previous command; null (all zero, the closed-centre hold) always passes at once.

A check that fails raises `EnvelopeViolation` (an `InputRejected`, so the nodes count it as a
rejection by its reason) and leaves the check's memory untouched: a rejected input never becomes
the baseline the next one is judged against. The memory expires after `baseline_timeout` of stamp
time (a restart, a hold), so a stream that legitimately starts elsewhere is judged on the limits
alone again: it cannot be locked out by its own past.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.config import HydroarmConfig
from hydroarm_control.safety.errors import EnvelopeSettingsError, EnvelopeViolation

# The reasons an input leaves the envelope (counted per reason by the cores).
STATE_REASONS = ("state_position", "state_velocity", "state_jump")
SETPOINT_REASONS = ("setpoint_position", "setpoint_velocity", "setpoint_rate")


@dataclass(frozen=True)
class EnvelopeLimits:
    """Everything the envelope checks against, SI (rad, rad/s, 1/s)."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity_limit: tuple[float, ...]
    state_position_margin: float
    state_velocity_scale: float
    state_jump_margin: float
    setpoint_position_margin: float
    setpoint_velocity_scale: float
    setpoint_rate_scale: float
    setpoint_rate_margin: float
    valve_rate: float

    @classmethod
    def from_config(cls, cfg: HydroarmConfig) -> EnvelopeLimits:
        s = cfg.safety
        return cls(
            lower=cfg.lower_limits, upper=cfg.upper_limits,
            velocity_limit=tuple(j.velocity_limit for j in cfg.joints),
            state_position_margin=s.state_position_margin,
            state_velocity_scale=s.state_velocity_scale,
            state_jump_margin=s.state_jump_margin,
            setpoint_position_margin=s.setpoint_position_margin,
            setpoint_velocity_scale=s.setpoint_velocity_scale,
            setpoint_rate_scale=s.setpoint_rate_scale,
            setpoint_rate_margin=s.setpoint_rate_margin,
            valve_rate=s.valve_rate,
        )


def _worst(excess: FloatArray) -> int:
    return int(np.argmax(excess))


class _Baseline:
    """The previous accepted (stamp, positions) of one stream; forgotten after `timeout_ns`."""

    def __init__(self, timeout_ns: int) -> None:
        self.timeout_ns = timeout_ns
        self.stamp_ns: int | None = None
        self.q: FloatArray | None = None

    def dt(self, stamp_ns: int) -> float | None:
        """Seconds since the baseline, None when there is none (or it expired / is not older)."""
        if self.stamp_ns is None or self.q is None:
            return None
        gap = stamp_ns - self.stamp_ns
        if gap <= 0 or gap > self.timeout_ns:
            return None
        return gap * 1e-9

    def set(self, stamp_ns: int, q: ArrayLike) -> None:
        self.stamp_ns = stamp_ns
        self.q = np.array(q, dtype=float)

    def reset(self) -> None:
        self.stamp_ns = None
        self.q = None


class StateCheck:
    """Plausibility of one joint-state stream (module docstring)."""

    def __init__(self, limits: EnvelopeLimits, baseline_timeout_ns: int,
                 min_dt: float = 0.0) -> None:
        self.limits = limits
        self.min_dt = min_dt
        m = limits.state_position_margin
        self._lo = np.asarray(limits.lower) - m
        self._hi = np.asarray(limits.upper) + m
        self._vmax = limits.state_velocity_scale * np.asarray(limits.velocity_limit)
        self._base = _Baseline(baseline_timeout_ns)

    def reset(self) -> None:
        self._base.reset()

    def commit(self, stamp_ns: int, q: ArrayLike) -> None:
        """`q` was accepted (also by the stamp checks): the baseline of the next check."""
        self._base.set(stamp_ns, q)

    def check(self, stamp_ns: int, q: ArrayLike, qdot: ArrayLike) -> None:
        """Raise EnvelopeViolation if the state is implausible (the baseline is kept)."""
        q = np.asarray(q, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        out = np.maximum(self._lo - q, q - self._hi)
        if not np.all(out <= 0.0):  # also catches NaN
            i = _worst(np.nan_to_num(out, nan=np.inf))
            raise EnvelopeViolation(
                "state_position", f"joint {i + 1} at {q[i]!r} rad, outside the limits "
                f"[{self._lo[i]:.4f}, {self._hi[i]:.4f}] rad (margin included)")
        fast = np.abs(qdot) - self._vmax
        if not np.all(fast <= 0.0):
            i = _worst(np.nan_to_num(fast, nan=np.inf))
            raise EnvelopeViolation(
                "state_velocity", f"joint {i + 1} at {qdot[i]!r} rad/s, beyond "
                f"{self._vmax[i]:.4f} rad/s")
        dt = self._base.dt(stamp_ns)
        if dt is not None:
            assert self._base.q is not None
            dt = max(dt, self.min_dt)
            allowed = self._vmax * dt + self.limits.state_jump_margin
            jump = np.abs(q - self._base.q) - allowed
            if not np.all(jump <= 0.0):
                i = _worst(jump)
                raise EnvelopeViolation(
                    "state_jump", f"joint {i + 1} moved {abs(q[i] - self._base.q[i]):.4f} rad "
                    f"in {dt * 1e3:.1f} ms; physics allows {allowed[i]:.4f} rad")


class SetpointCheck:
    """Limits and rate of one joint-setpoint stream (module docstring)."""

    def __init__(self, limits: EnvelopeLimits, baseline_timeout_ns: int) -> None:
        self.limits = limits
        m = limits.setpoint_position_margin
        self._lo = np.asarray(limits.lower) - m
        self._hi = np.asarray(limits.upper) + m
        v = np.asarray(limits.velocity_limit)
        self._vmax = limits.setpoint_velocity_scale * v
        self._rate = limits.setpoint_rate_scale * v
        self._base = _Baseline(baseline_timeout_ns)

    def reset(self) -> None:
        """Forget the previous setpoint (after a hold: the next one may start anywhere)."""
        self._base.reset()

    def commit(self, stamp_ns: int, q: ArrayLike) -> None:
        """`q` was accepted: the baseline of the next rate check."""
        self._base.set(stamp_ns, q)

    def check(self, stamp_ns: int, q: ArrayLike, qdot: ArrayLike,
              measured: tuple[int, ArrayLike] | None = None, period: float = 0.0) -> None:
        """Raise EnvelopeViolation if the setpoint leaves the envelope (the baseline is kept).

        `measured`: (stamp, positions) of the latest accepted joint state, or None."""
        q = np.asarray(q, dtype=float)
        qdot = np.asarray(qdot, dtype=float)
        out = np.maximum(self._lo - q, q - self._hi)
        if not np.all(out <= 0.0):
            i = _worst(np.nan_to_num(out, nan=np.inf))
            raise EnvelopeViolation(
                "setpoint_position", f"joint {i + 1} setpoint {q[i]!r} rad outside the limits "
                f"[{self._lo[i]:.4f}, {self._hi[i]:.4f}] rad (margin included)")
        fast = np.abs(qdot) - self._vmax
        if not np.all(fast <= 0.0):
            i = _worst(np.nan_to_num(fast, nan=np.inf))
            raise EnvelopeViolation(
                "setpoint_velocity", f"joint {i + 1} setpoint velocity {qdot[i]!r} rad/s beyond "
                f"{self._vmax[i]:.4f} rad/s")
        dt = self._base.dt(stamp_ns)
        if dt is None:
            return  # no recent setpoint: the limits are the whole check
        assert self._base.q is not None
        margin = self.limits.setpoint_rate_margin
        allowed = self._rate * dt + margin
        step = np.abs(q - self._base.q) - allowed
        if measured is not None:
            dt_m = max((stamp_ns - measured[0]) * 1e-9, period)
            near = np.abs(q - np.asarray(measured[1])) - (self._rate * dt_m + margin)
            step = np.minimum(step, near)
        if not np.all(step <= 0.0):
            i = _worst(step)
            raise EnvelopeViolation(
                "setpoint_rate", f"joint {i + 1} setpoint moved "
                f"{abs(q[i] - self._base.q[i]):.4f} rad in {dt * 1e3:.1f} ms (at most "
                f"{allowed[i]:.4f} rad) and is not where the arm is")


class ValveRateLimiter:
    """|u - u_prev| <= valve_rate x dt per valve; null passes at once (module docstring)."""

    def __init__(self, n: int, valve_rate: float) -> None:
        if not valve_rate > 0.0:
            raise EnvelopeSettingsError("valve_rate", valve_rate, "> 0")
        self.rate = valve_rate
        self._prev = np.zeros(n)
        self.limited = 0  # commands changed by the limit

    def reset(self) -> None:
        """The valves are at null (a null was sent)."""
        self._prev[:] = 0.0

    @property
    def previous(self) -> FloatArray:
        return self._prev.copy()

    def limit(self, u: ArrayLike, dt: float) -> FloatArray:
        """The command to send for the wanted opening `u` after `dt` [s] since the last one."""
        u = np.asarray(u, dtype=float)
        if not np.any(u):
            self._prev[:] = 0.0
            return u.copy()
        step = self.rate * max(dt, 0.0)
        out = np.clip(u, self._prev - step, self._prev + step)
        if not np.array_equal(out, u):
            self.limited += 1
        self._prev = out
        return out.copy()
