"""Teleop input of the planner: stamp window, command hold (timeout), acceleration ramp.

- `TeleopWindow` judges a TwistStamped's stamp against the planner's clock. A zero stamp means
  "no stamp given" (what `ros2 topic pub` sends by default) and is taken as now. Any other stamp
  must lie within [now - max_age, now + max_future]. Unlike `StampGuard` (joint states, target
  points) there is no ordering check: the newest twist received wins, as in MoveIt Servo.
- `TeleopHold` decides how long a twist stays in force. A twist that starts a command holds for
  `timeout` (long enough to bridge a keyboard's auto-repeat delay, 250-660 ms). Once twists come
  as a stream (the previous one arrived less than `stream_timeout` before), each holds only for
  `stream_timeout`, so releasing a held key stops the arm after that shorter time.
- `limit_acceleration` is one step of the endpoint acceleration limit: the velocity moves towards
  the desired one by at most a_max dt (a vector step, so the direction of the change is kept).
  Each step lies on the segment between the previous and the desired velocity, so a speed cap
  that holds for both (eq 37's `max_speed`) holds for every step of a ramp or a blend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.chain.errors import SettingsError, StampError
from hydroarm_msgs_py.convert import ns_to_seconds


@dataclass(frozen=True)
class TeleopWindow:
    """Accepted teleop stamps relative to the receiver's clock [ns]; `max_age_ns` 0: no limit."""

    max_age_ns: int
    max_future_ns: int

    def hint(self) -> str:
        past = f"{ns_to_seconds(self.max_age_ns):g}" if self.max_age_ns else "inf"
        return (f"stamp 0 is accepted as now; stamps must be within "
                f"[-{past}, +{ns_to_seconds(self.max_future_ns):g}] s of the planner's clock "
                "(sim time under use_sim_time: run the teleop node with the same use_sim_time)")

    def accept(self, stamp_ns: int, now_ns: int) -> int:
        """The effective stamp (`now_ns` for a zero stamp); StampError outside the window."""
        if stamp_ns == 0:
            return now_ns
        if stamp_ns > now_ns + self.max_future_ns:
            raise StampError(
                "stamp_future", f"stamp {ns_to_seconds(stamp_ns):.9f} s is "
                f"{ns_to_seconds(stamp_ns - now_ns):.3f} s ahead of the clock")
        if self.max_age_ns and stamp_ns < now_ns - self.max_age_ns:
            raise StampError(
                "stamp_past", f"stamp {ns_to_seconds(stamp_ns):.9f} s is "
                f"{ns_to_seconds(now_ns - stamp_ns):.3f} s old")
        return stamp_ns


@dataclass(frozen=True)
class TeleopHold:
    """How long a teleop twist stays in force [ns] (see the module docstring)."""

    timeout_ns: int
    stream_timeout_ns: int

    def __post_init__(self) -> None:
        if self.stream_timeout_ns > self.timeout_ns:
            raise SettingsError("stream_timeout_ns", self.stream_timeout_ns,
                                f"at most timeout_ns ({self.timeout_ns})")

    def hold_ns(self, gap_ns: int | None) -> int:
        """Hold of a twist that came `gap_ns` after the previous one (None: the first)."""
        if gap_ns is not None and 0 <= gap_ns <= self.stream_timeout_ns:
            return self.stream_timeout_ns
        return self.timeout_ns


def limit_acceleration(previous: FloatArray, desired: FloatArray, max_acceleration: float,
                       dt: float) -> FloatArray:
    """previous + (desired - previous) scaled so that its norm is at most a_max dt [m/s]."""
    change = np.asarray(desired, dtype=float) - previous
    norm = float(np.linalg.norm(change))
    step = max_acceleration * dt
    if math.isinf(max_acceleration) or norm <= step:
        return np.array(desired, dtype=float)
    return previous + change * (step / norm)
