"""target_generator node: the eq 36 circle as geometry_msgs/PointStamped on target_point.

With use_sim_time it publishes one target per /clock tick, stamped with that tick, for sim times
start_time_s <= t <= start_time_s + duration_s (eq 36's t is sim t - start_time_s), and a latched
target_schedule describing that window so the planner can wait for each target in lock-step.
Before the window it publishes nothing (the planner then commands zero velocity); after it, it
stops. Without sim time it publishes on a wall timer at `rate_hz`, with start_time_s counted
from the node's start, and no schedule (the planner uses the newest fresh target).

The schedule goes out with the first /clock tick received, not at start-up: a planner that
waits for the schedule (lock-step) then also waits until this node's /clock subscription is
matched to the plant's publisher, so no tick of the run can be lost to discovery still running
(seen on a busy machine: the plant stepped 3 s before this node heard its first tick, and the
first target step was nulled). With `wait_for_subscribers` N the schedule also waits until N
subscriptions match target_point (the planner, a recorder: the experiments set 2), and
target_preview too when it is on (the preview method's optimizer, a recorder), said on stderr
after 3 s of waiting. A point is volatile: a subscription matched after it went out never gets
it. In lock-step the planner waits for the point of the current step, so when a new
subscription matches the target_point publisher after the current step's point went out, the
point is sent once more (checked every 10 ms of wall time; counted as `resent_on_match`). A
subscriber that had it gets the same stamp twice (a repeat).

    ros2 run hydroarm target_generator --ros-args -p use_sim_time:=true \
        -p start_time_s:=10.0 -p duration_s:=30.0
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from hydroarm_base.errors import InputRejected
from hydroarm_control.chain.counters import Counters
from hydroarm_control.chain.target_core import TargetCore, TargetSettings
from hydroarm_control.model import HydroarmConfig, load_config
from hydroarm_control.nodes.common import (
    Health,
    declare_parameters,
    in_default_namespace,
    receive,
    ros_now_ns,
    run_node,
    steady_now,
    steady_timer,
)
from hydroarm_control.nodes.parameters import ParamSpec, node_specs
from hydroarm_control.planning.planner import CircleTarget
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import TargetPoint, clock_from_msg, seconds_to_ns
from hydroarm_msgs_py.preview import TargetPreview

MATCH_CHECK_S = 0.01  # [s] wall time between checks for a subscription matched late
HOLD_WARN_S = 3.0  # [s] the schedule held this long for its subscribers: say so


def parameter_specs(cfg: HydroarmConfig | None = None) -> list[ParamSpec]:
    """The node's parameters (config/parameters.yaml, `target_generator`), defaults from `cfg`
    (default: the shipped config/hydroarm.yaml)."""
    return node_specs("target_generator", cfg if cfg is not None else load_config())


class TargetGeneratorNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("target_generator", **in_default_namespace(node_kwargs))
        p = declare_parameters(self, parameter_specs())
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        center = p["center_m"]
        self.settings = TargetSettings(
            CircleTarget((center[0], center[1], center[2]), p["radius_m"], p["omega_rad_s"]),
            seconds_to_ns(p["start_time_s"]),
            seconds_to_ns(p["duration_s"]) if p["duration_s"] > 0.0 else None,
            p["frame_id"])
        self.counters = Counters("published", "rejected", "clock_rewinds", "resent_on_match")
        self.pub = self.create_publisher(PointStamped, topics.TARGET_POINT.name,
                                         qos.profile(topics.TARGET_POINT))
        # target_preview (preview_s > 0): the next points, for the preview method (issue 17)
        self.preview_ns = seconds_to_ns(p["preview_s"])
        self.period_ns = seconds_to_ns(1.0 / p["rate_hz"])
        self.preview_pub = self.create_publisher(
            Path, topics.TARGET_PREVIEW.name, qos.profile(topics.TARGET_PREVIEW)) \
            if self.preview_ns > 0 else None
        self.core: TargetCore
        if self.sim_time:
            self.core = TargetCore(self.settings)
            self.schedule_pub = self.create_publisher(
                DiagnosticArray, topics.TARGET_SCHEDULE.name,
                qos.profile(topics.TARGET_SCHEDULE))
            # published with the first tick (on_clock), not before: see the module docstring
            self._schedule_sent = False
            self.wait_for_subscribers = int(p["wait_for_subscribers"])
            self._held_since: float | None = None  # steady time the schedule was first held
            self._hold_warned = False
            self._last_clock: int | None = None
            # the current step's point and the subscriptions matched when it went out
            self._sent: tuple[TargetPoint, int] | None = None
            self.create_subscription(Clock, topics.CLOCK.name, self.on_clock,
                                     qos.profile(topics.CLOCK))
            steady_timer(self, MATCH_CHECK_S, self.on_match_check)
        else:
            self._t0: int | None = None
            self.create_timer(1.0 / p["rate_hz"], self.on_timer)
        self.health = Health(self, self.counters.snapshot)
        end = "no end" if self.settings.duration_ns is None else f"for {p['duration_s']} s"
        self.get_logger().info(
            f"target_generator up: circle centre {center} m, R {p['radius_m']} m, "
            f"omega {p['omega_rad_s']} rad/s from t = {p['start_time_s']} s, {end} "
            f"({'one per /clock tick' if self.sim_time else str(p['rate_hz']) + ' Hz'})")

    def on_clock(self, msg: Clock) -> None:
        t = receive(self.reject, "clock", clock_from_msg, msg)
        if t is None:
            return
        if self._last_clock is not None and t < self._last_clock:
            self.counters.inc("clock_rewinds")
            self.core.rewind()
        self._last_clock = t
        self.send_schedule()
        self.emit(t)

    def send_schedule(self) -> None:
        """The schedule, once: after the first tick and once target_point has its
        `wait_for_subscribers` (module docstring)."""
        if self._schedule_sent or self._last_clock is None:
            return
        pubs = [self.pub] if self.preview_pub is None else [self.pub, self.preview_pub]
        have = min(pub.get_subscription_count() for pub in pubs)
        if have < self.wait_for_subscribers:
            now = steady_now()
            if self._held_since is None:
                self._held_since = now
            elif now - self._held_since > HOLD_WARN_S and not self._hold_warned:
                self._hold_warned = True
                counts = ", ".join(f"{p.topic_name} has {p.get_subscription_count()}"
                                   for p in pubs)
                self.get_logger().warning(
                    f"target_generator: target_schedule held {HOLD_WARN_S:g} s for "
                    f"wait_for_subscribers={self.wait_for_subscribers}; {counts} (are the "
                    "planner and the recorder running in this namespace and ROS_DOMAIN_ID?)")
            return
        self._schedule_sent = True
        self.schedule_pub.publish(self.core.schedule().to_msg())

    def reject(self, topic: str, err: InputRejected) -> None:
        self.counters.reject(topic, err.reason)

    def on_timer(self) -> None:
        now = ros_now_ns(self)
        if now is None:
            return
        if self._t0 is None:
            self._t0 = now
            shifted = TargetSettings(self.settings.circle, self.settings.start_ns + now,
                                     self.settings.duration_ns, self.settings.frame_id)
            self.core = TargetCore(shifted)
        self.emit(now)

    def emit(self, t: int) -> None:
        target = self.core.on_tick(t)
        if self.sim_time:
            self._sent = None
        if target is not None:
            self.send(target)
            self.counters.inc("published")

    def send(self, target: TargetPoint) -> None:
        """The preview (before the point: it is there when the step needs it), then the point."""
        if self.sim_time:  # counted before the write: a match during it is caught again
            self._sent = (target, self.pub.get_subscription_count())
        if self.preview_pub is not None:
            t = target.stamp_ns
            ahead: TargetPreview | None = self.core.preview(t, self.preview_ns, self.period_ns)
            if ahead is not None:
                self.preview_pub.publish(ahead.to_msg())
        self.pub.publish(target.to_msg())

    def on_match_check(self) -> None:
        """The current step's point once more for a subscription matched after it went out
        (module docstring); a schedule held for its subscribers goes out once they are there."""
        self.send_schedule()
        if self._sent is None:
            return
        target, matched = self._sent
        now = self.pub.get_subscription_count()
        if now > matched:
            self.send(target)
            self.counters.inc("resent_on_match")
        elif now < matched:  # one left: a later one that matches is new again
            self._sent = (target, now)


def main(args: Sequence[str] | None = None) -> int:
    return run_node(TargetGeneratorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
