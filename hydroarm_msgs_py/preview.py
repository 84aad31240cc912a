"""The target's future points on `target_preview` (nav_msgs/Path), for the `preview` method.

target_generator publishes, with each target point stamped t, the points it will publish at
t, t + T, .., t + (K - 1) T (T the control period): one PoseStamped per point, its header stamp
the point's time, position [m] in base_link, orientation unused (identity). flow_optimizer keeps
the newest and gives the resolution the points from its step's stamp on (issue 17 item 2,
docs/preview.md). Published only when asked for (target_generator `preview_s` > 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from numpy.typing import NDArray

from hydroarm_msgs_py.convert import (
    MAX_POINT_M,
    ConversionError,
    ns_to_stamp,
    stamp_to_ns,
)
from hydroarm_msgs_py.topics import BASE_FRAME

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
STAMP_TOLERANCE_NS = 1_000  # a window may start or end this much outside the preview


@dataclass(frozen=True, eq=False)
class TargetPreview:
    """Future target points: `stamps_ns` (K,) strictly increasing, `points` (K, 3) [m]."""

    stamp_ns: int  # the publishing tick
    stamps_ns: IntArray
    points: FloatArray
    frame_id: str = BASE_FRAME

    def __post_init__(self) -> None:
        s = np.asarray(self.stamps_ns, dtype=np.int64).reshape(-1)
        p = np.asarray(self.points, dtype=np.float64)
        if p.shape != (s.shape[0], 3):
            raise ConversionError("wrong_length", f"target preview: {s.shape[0]} stamps but "
                                                  f"points of shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ConversionError("non_finite", "target preview: a point is NaN or inf")
        if np.any(np.abs(p) > MAX_POINT_M):
            raise ConversionError("out_of_range", f"target preview: a point beyond "
                                                  f"{MAX_POINT_M} m")
        if s.shape[0] and (np.any(s < 0) or np.any(np.diff(s) <= 0)):
            raise ConversionError("bad_value", "target preview: stamps must be >= 0 and "
                                               "strictly increasing")
        s.flags.writeable = False
        p = p.copy()
        p.flags.writeable = False
        object.__setattr__(self, "stamps_ns", s)
        object.__setattr__(self, "points", p)

    def window(self, start_ns: int, count: int, period_ns: int) -> FloatArray | None:
        """The points at start, start + period, .. (count of them), linear in time between the
        preview's own (in lock-step the stamps coincide), or None when the preview does not
        cover them all (within STAMP_TOLERANCE_NS)."""
        s = self.stamps_ns
        if count < 1 or s.shape[0] == 0:
            return None
        want = start_ns + period_ns * np.arange(count, dtype=np.int64)
        if want[0] < s[0] - STAMP_TOLERANCE_NS or want[-1] > s[-1] + STAMP_TOLERANCE_NS:
            return None
        t, w = s.astype(np.float64), want.astype(np.float64)
        return np.column_stack([np.interp(w, t, self.points[:, c]) for c in range(3)])

    @classmethod
    def from_msg(cls, msg: Path, frame_id: str = BASE_FRAME) -> TargetPreview:
        if msg.header.frame_id not in ("", frame_id):
            raise ConversionError("wrong_frame", f"target preview frame_id "
                                                 f"{msg.header.frame_id!r}, expected {frame_id!r}")
        poses = msg.poses
        stamps = np.fromiter((stamp_to_ns(p.header.stamp) for p in poses), dtype=np.int64,
                             count=len(poses))
        points = np.array([(p.pose.position.x, p.pose.position.y, p.pose.position.z)
                           for p in poses], dtype=np.float64).reshape(len(poses), 3)
        return cls(stamp_to_ns(msg.header.stamp), stamps, points, frame_id)

    def to_msg(self) -> Path:
        msg = Path()
        msg.header.stamp = ns_to_stamp(self.stamp_ns)
        msg.header.frame_id = self.frame_id
        poses = []
        for t, (x, y, z) in zip(self.stamps_ns.tolist(), self.points.tolist(), strict=True):
            pose = PoseStamped()
            pose.header.stamp = ns_to_stamp(int(t))
            pose.header.frame_id = self.frame_id
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = x, y, z
            pose.pose.orientation.w = 1.0
            poses.append(pose)
        msg.poses = poses
        return msg
