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

import numpy as np

from hydroarm_control.planning.planner import CircleTarget
from hydroarm_control.resolution.preview import path_points
from hydroarm_msgs_py.convert import TargetPoint, TargetSchedule, ns_to_seconds
from hydroarm_msgs_py.preview import TargetPreview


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

    def preview(self, stamp_ns: int, reach_ns: int, period_ns: int) -> TargetPreview | None:
        """The points this core publishes at stamp_ns, + period, .. up to stamp_ns + reach_ns,
        within its window (`target_preview`, the preview method's input); None when none."""
        s = self.settings
        end = self.end_ns
        last = stamp_ns + reach_ns if end is None else min(stamp_ns + reach_ns, end)
        first = max(stamp_ns, s.start_ns)
        if period_ns <= 0 or last < first:
            return None
        k0 = -((stamp_ns - first) // period_ns)  # first whole period at or after `first`
        count = (last - stamp_ns) // period_ns - k0 + 1
        if count < 1:
            return None
        stamps = stamp_ns + period_ns * (k0 + np.arange(count, dtype=np.int64))
        # the same times as on_tick's (ns_to_seconds), so the points are the ones it publishes
        times = np.array([ns_to_seconds(int(v) - s.start_ns) for v in stamps.tolist()])
        points = path_points(s.circle, times)
        return TargetPreview(stamp_ns, stamps, points, s.frame_id)

    def rewind(self) -> None:
        """The clock went back (a new simulation run): start over."""
        self._last_ns = None
