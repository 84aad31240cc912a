"""Real-time pacing of the lock-step plant (`real_time_factor` > 0), ROS-free.

Step k is published no earlier than anchor_wall + (t_k - anchor_sim) / factor. When the loop is
more than `max_lag` behind that schedule (the chain stalled, or the plant waited for the chain at
start-up), catching up would run sim time faster than asked until the backlog is gone: the
teleop timeout and the circle would run fast for as long as the stall lasted. Instead the pacer
re-anchors at the late step, so sim time resumes at `factor` x wall time from there (a stall
costs wall time, never speed). Lags within `max_lag` (scheduling jitter) are caught up.
"""

from __future__ import annotations

from hydroarm_sim.errors import SimArgumentError

MAX_LAG_S = 0.1  # [s] behind schedule beyond this: re-anchor (10 steps of the paper's 10 ms)


class RealTimePacer:
    """How long to wait before each step so that sim time runs at `factor` x wall time."""

    def __init__(self, factor: float, max_lag_s: float = MAX_LAG_S) -> None:
        if not factor >= 0.0:
            raise SimArgumentError(f"factor = {factor}: expected >= 0 (0: no pacing)")
        if not max_lag_s > 0.0:
            raise SimArgumentError(f"max_lag_s = {max_lag_s}: expected > 0")
        self.factor = factor
        self.max_lag = max_lag_s
        self.re_anchors = 0  # stalls longer than max_lag so far
        self._anchor: tuple[float, float] | None = None  # (wall [s], sim [s])

    def delay(self, sim_s: float, wall_s: float) -> float:
        """Seconds to wait before the step at sim time `sim_s`, the wall clock reading `wall_s`
        (monotonic, any origin). The first call anchors the schedule (no wait)."""
        if self.factor <= 0.0:
            return 0.0
        if self._anchor is None:
            self._anchor = (wall_s, sim_s)
            return 0.0
        wall0, sim0 = self._anchor
        late = wall_s - (wall0 + (sim_s - sim0) / self.factor)
        if late > self.max_lag:
            self._anchor = (wall_s, sim_s)
            self.re_anchors += 1
            return 0.0
        return max(0.0, -late)
