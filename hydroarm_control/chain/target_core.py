"""Target generator core: the eq 36 circle sampled at the stamps of the plant's clock.

    x(t) = x0,  y(t) = y0 + R cos(w (t - t_start)),  z(t) = z0 + R sin(w (t - t_start))   (eq 36)

for stamps t_start <= t <= t_start + duration (no end when `duration_ns` is None). Outside that
window there is no target, so the planner commands zero velocity. `schedule()` describes the
window for the planner (lock-step waiting, docs/lockstep.md). Each stamp yields its point once,
and once more for each re-sent clock tick of the same stamp: the plant re-sends a step nobody
answered (a planner that started after the first copy went out, at start-up), and the planner
then needs that step's target again, or it would give up on it with a false warning.
"""

from __future__ import annotations

from dataclasses import dataclass

from hydroarm_control.planning.planner import CircleTarget
from hydroarm_msgs_py.convert import TargetPoint, TargetSchedule, ns_to_seconds


@dataclass(frozen=True)
class TargetSettings:
    circle: CircleTarget
    start_ns: int
    duration_ns: int | None  # None: no end
    frame_id: str = "base_link"


class TargetCore:
    def __init__(self, settings: TargetSettings) -> None:
        self.settings = settings
        self._last_ns: int | None = None
        self.published = 0
        self.resent = 0

    @property
    def end_ns(self) -> int | None:
        d = self.settings.duration_ns
        return None if d is None else self.settings.start_ns + d

    def schedule(self, stamp_ns: int = 0) -> TargetSchedule:
        return TargetSchedule(stamp_ns, self.settings.start_ns, self.end_ns)

    def finished(self, stamp_ns: int) -> bool:
        end = self.end_ns
        return end is not None and stamp_ns > end

    def on_tick(self, stamp_ns: int) -> TargetPoint | None:
        """The target for this stamp, or None (outside the window, or older than the last)."""
        s = self.settings
        end = self.end_ns
        if stamp_ns < s.start_ns or (end is not None and stamp_ns > end):
            return None
        if self._last_ns is not None and stamp_ns < self._last_ns:
            return None
        if stamp_ns == self._last_ns:
            self.resent += 1  # a re-sent step (module docstring)
        else:
            self.published += 1
        self._last_ns = stamp_ns
        t = ns_to_seconds(stamp_ns - s.start_ns)
        return TargetPoint(stamp_ns, s.circle.point(t), s.frame_id)

    def rewind(self) -> None:
        """The clock went back (a new simulation run): start over."""
        self._last_ns = None
