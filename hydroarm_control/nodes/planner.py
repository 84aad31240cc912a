"""planner node: joint_states + target_point (or teleop) -> ee_velocity_cmd (eq 37).

Thin shell over `hydroarm_control.chain.planner_core.PlannerCore`: one endpoint velocity per joint
state, stamped with that joint state's stamp. Teleop: geometry_msgs/TwistStamped on cmd_twist
(MoveIt Servo) and on cmd_vel geometry_msgs/Twist (teleop_twist_keyboard) or TwistStamped
(`stamped:=true`): with `cmd_vel_type` auto the subscription follows its publishers' type (one
participant can hold only one type per topic). Base frame, linear part; a zero stamp is now. After
the hold (`teleop_timeout_s`, `teleop_stream_timeout_s`) it ramps back to the target stream or to
zero within `planner.max_acceleration_m_s2` and says so once. docs/nodes.md, Teleop.

    ros2 run hydroarm planner --ros-args -p use_sim_time:=true
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from hydroarm_control.chain.pace import TeleopSpan
from hydroarm_control.chain.planner_core import PlannerCore, PlannerOutput, PlannerSettings
from hydroarm_control.chain.teleop import TeleopWindow
from hydroarm_control.model import ArmModel, HydroarmConfig, load_config
from hydroarm_control.nodes.common import (
    Health,
    JointStateReceipt,
    ParameterError,
    declare_parameters,
    in_default_namespace,
    log_events,
    receive,
    ros_now_ns,
    run_node,
    sim_time_of,
    stamp_policy,
    steady_timer,
)
from hydroarm_control.nodes.parameters import ParamSpec, node_specs
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    JointSample,
    TargetPoint,
    TargetSchedule,
    seconds_to_ns,
)

CMD_VEL_TYPES = ("auto", "twist", "twist_stamped")
_TYPE_NAMES = {"geometry_msgs/msg/Twist": "twist",
               "geometry_msgs/msg/TwistStamped": "twist_stamped"}
CMD_VEL_CHECK_S = 0.25  # how often (wall time) auto looks at cmd_vel's publishers


def parameter_specs(cfg: HydroarmConfig | None = None) -> list[ParamSpec]:
    """The node's parameters (config/parameters.yaml, `planner`), defaults from `cfg`
    (default: the shipped config/hydroarm.yaml)."""
    return node_specs("planner", cfg if cfg is not None else load_config())


class PlannerNode(Node):
    # teleop_active out (flow_optimizer's pump pace); the composed chain hands it over directly
    says_teleop_active = True

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("planner", **in_default_namespace(node_kwargs))
        cfg = load_config()
        p = declare_parameters(self, parameter_specs(cfg))
        model = ArmModel(cfg)
        self.names = model.joint_names
        self.frame_id: str = p["frame_id"]
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.expect_targets = bool(p["expect_targets"])
        self.schedule_wait_ns = seconds_to_ns(p["schedule_wait_s"])
        self._schedule_wait_since: int | None = None  # steady ns: the wait for the schedule
        target_timeout = p["target_timeout_s"] or 3.0 * p["control_period_s"]
        if p["teleop_stream_timeout_s"] > p["teleop_timeout_s"]:
            raise ParameterError(self.get_name(), "teleop_stream_timeout_s",
                                 p["teleop_stream_timeout_s"],
                                 f"at most teleop_timeout_s ({p['teleop_timeout_s']})")
        self.core = PlannerCore(model, PlannerSettings(
            k_v=p["k_v"], max_speed=p["max_speed_m_s"],
            teleop_timeout_ns=seconds_to_ns(p["teleop_timeout_s"]),
            target_timeout_ns=seconds_to_ns(target_timeout),
            stamps=stamp_policy(p, sim_time_of(self)),
            frame_id=self.frame_id,
            teleop_stream_timeout_ns=seconds_to_ns(p["teleop_stream_timeout_s"]),
            teleop_window=TeleopWindow(seconds_to_ns(p["teleop_stamp_max_age_s"]),
                                       seconds_to_ns(p["teleop_stamp_max_future_s"])),
            max_acceleration=model.config.planner.max_acceleration))
        self.target_topic = topics.TARGET_POINT.name
        self.pub = self.create_publisher(TwistStamped, topics.EE_VELOCITY_CMD.name,
                                         qos.profile(topics.EE_VELOCITY_CMD))
        self.teleop_span = TeleopSpan()
        self.teleop_pub = self.create_publisher(
            Bool, topics.TELEOP_ACTIVE.name, qos.profile(topics.TELEOP_ACTIVE)) \
            if self.says_teleop_active else None  # (on change only: none without teleop)
        self.create_subscription(JointState, topics.JOINT_STATES.name,
                                 self.on_joint_state, qos.profile(topics.JOINT_STATES))
        self.create_subscription(PointStamped, self.target_topic, self.on_target,
                                 qos.profile(topics.TARGET_POINT))
        self.create_subscription(DiagnosticArray, topics.TARGET_SCHEDULE.name,
                                 self.on_schedule, qos.profile(topics.TARGET_SCHEDULE))
        self.create_subscription(TwistStamped, topics.CMD_TWIST.name,
                                 self.on_twist_stamped, qos.profile(topics.CMD_TWIST))
        self.cmd_vel_topic = self.resolve_topic_name(topics.CMD_VEL.name)  # in the namespace
        self.cmd_vel_mode: str = p["cmd_vel_type"]
        self.cmd_vel_sub: Subscription | None = None
        self.cmd_vel_type = ""
        self._cmd_vel_warned: set[str] = set()
        self._cmd_vel_pending: str | None = None  # a re-subscription waiting for the old one
        self.subscribe_cmd_vel("twist_stamped" if self.cmd_vel_mode == "twist_stamped"
                               else "twist")
        self.cmd_vel_timer = steady_timer(self, CMD_VEL_CHECK_S, self.check_cmd_vel_type)
        self.wait_timer = steady_timer(self, p["target_wait_s"], self.on_wait_timeout)
        self.wait_timer.cancel()
        self.receipt = JointStateReceipt(self, self.core.reject, plausible=cfg)
        self.health = Health(self, self.core.counters.snapshot, self.health_level)
        self.get_logger().info(
            f"planner up: eq 37 k_v={p['k_v']} 1/s, max {p['max_speed_m_s']} m/s, "
            f"teleop hold {p['teleop_timeout_s']} s ({p['teleop_stream_timeout_s']} s in a "
            f"stream), ramps <= {model.config.planner.max_acceleration:g} m/s^2, cmd_vel type "
            f"{self.cmd_vel_mode}, topics under {self.get_namespace()}")

    # ---- callbacks ------------------------------------------------------------------------

    def on_joint_state(self, msg: JointState) -> None:
        now = ros_now_ns(self)
        sample = self.receipt.receive(msg, self.names, now)
        if sample is None:
            self.log_core()
            return
        self.on_sample(sample, now)

    def on_sample(self, sample: JointSample, now: int | None) -> None:
        """The step of one accepted joint state (control_chain calls it directly)."""
        # In lock-step a target publisher's schedule decides which steps wait for a target;
        # until it has arrived (latched, right after discovery) the step waits for it.
        expected = self.sim_time and self.core.schedule is None and self.core.expects_schedule(
            target_publishers=self.count_publishers(self.target_topic),
            expect_targets=self.expect_targets)
        out = self.core.on_joint_state(sample, now, schedule_expected=expected)
        if out is not None:
            self.publish(out)
        elif self.core.waiting:
            if self.awaiting_expected_schedule():
                self.wait_timer.reset()  # the generator is expected: not gone, still coming
            elif self.count_publishers(self.target_topic) == 0:
                self.core.forget_schedule()  # the target generator is gone
                self.publish_or_none(self.core.on_wait_timeout())
            else:
                self.wait_timer.reset()
        self.log_core()

    def on_target(self, msg: PointStamped) -> None:
        target = receive(self.core.reject, "target_point", TargetPoint.from_msg, msg,
                         self.frame_id)
        if target is None:
            return
        self.publish_or_none(self.core.on_target(target, ros_now_ns(self)))
        self.log_core()

    def on_schedule(self, msg: DiagnosticArray) -> None:
        schedule = receive(self.core.reject, "target_schedule", TargetSchedule.from_msg, msg)
        if schedule is None:
            self.log_core()
            return
        self._schedule_wait_since = None  # a later wait (generator gone, a new one) starts anew
        out = self.core.on_schedule(schedule)
        if out is not None:
            self.publish(out)
        elif self.core.waiting:
            self.wait_timer.reset()  # now waiting for the step's target

    def on_twist_stamped(self, msg: TwistStamped, topic: str = "cmd_twist") -> None:
        cmd = receive(self.core.reject, topic, EndpointVelocity.from_msg, msg, self.frame_id)
        if cmd is not None:
            self.core.on_teleop(cmd, ros_now_ns(self) or 0, stamped=True, topic=topic)
        self.log_core()

    def on_cmd_vel_stamped(self, msg: TwistStamped) -> None:
        self.on_twist_stamped(msg, "cmd_vel")

    def on_twist(self, msg: Twist) -> None:
        now = ros_now_ns(self) or 0
        cmd = receive(self.core.reject, "cmd_vel", EndpointVelocity.from_twist, msg, now,
                      self.frame_id)
        if cmd is not None:
            self.core.on_teleop(cmd, now, stamped=False, topic="cmd_vel")
        self.log_core()

    # ---- cmd_vel: Twist or TwistStamped -----------------------------------------------------

    def subscribe_cmd_vel(self, kind: str) -> None:
        """(Re)subscribe cmd_vel as `kind` ("twist" / "twist_stamped").

        A participant holds one type per topic, and a subscription destroyed from a callback is
        only released once the executor lets go of it: the old one goes now, the new one is
        created on a later check (retried until the old one is gone).
        """
        if kind == self.cmd_vel_type:
            return
        if self.cmd_vel_sub is not None:
            self.destroy_subscription(self.cmd_vel_sub)
            self.cmd_vel_sub = None
            self._cmd_vel_pending = kind
            return
        msg_type, callback = (TwistStamped, self.on_cmd_vel_stamped) if kind == "twist_stamped" \
            else (Twist, self.on_twist)
        try:
            self.cmd_vel_sub = self.create_subscription(msg_type, self.cmd_vel_topic, callback,
                                                        qos.profile(topics.CMD_VEL))
        except _rclpy.RCLError:  # the old subscription is not released yet: next check
            self._cmd_vel_pending = kind
            return
        self._cmd_vel_pending = None
        if self.cmd_vel_type:
            self.get_logger().info(
                f"{self.cmd_vel_topic}: now subscribed as geometry_msgs/{msg_type.__name__}, the "
                "type of its publishers (cmd_vel_type auto)")
        self.cmd_vel_type = kind

    def check_cmd_vel_type(self) -> None:
        """Follow the type of cmd_vel's publishers (auto), or warn once about a mismatch."""
        if self._cmd_vel_pending is not None:
            self.subscribe_cmd_vel(self._cmd_vel_pending)
            return
        kinds = {_TYPE_NAMES.get(i.topic_type, i.topic_type)
                 for i in self.get_publishers_info_by_topic(self.cmd_vel_topic)}
        if self.cmd_vel_mode == "auto" and len(kinds) == 1 and kinds <= set(_TYPE_NAMES.values()):
            self.subscribe_cmd_vel(next(iter(kinds)))
            return
        for kind in sorted(kinds - {self.cmd_vel_type} - self._cmd_vel_warned):
            self._cmd_vel_warned.add(kind)
            self.get_logger().warning(
                f"{self.cmd_vel_topic} has a publisher of type {kind} but is subscribed as "
                f"{self.cmd_vel_type} (cmd_vel_type {self.cmd_vel_mode}"
                f"{', publishers of several types' if len(kinds) > 1 else ''}): its twists are "
                "not received. Publish geometry_msgs/Twist or TwistStamped, one type at a time, "
                "or set cmd_vel_type.")

    def log_core(self) -> None:
        log_events(self, self.core.events)
        log_events(self, self.core.warnings, warn=True)

    def awaiting_expected_schedule(self) -> bool:
        """expect_targets and no schedule yet: the step keeps waiting, up to schedule_wait_s."""
        if not (self.expect_targets and self.sim_time and self.core.schedule is None):
            return False
        now = time.monotonic_ns()
        if self._schedule_wait_since is None:
            self._schedule_wait_since = now
        return now - self._schedule_wait_since < self.schedule_wait_ns

    def on_wait_timeout(self) -> None:
        self.wait_timer.cancel()
        if self.core.waiting_for_schedule and self.awaiting_expected_schedule():
            self.wait_timer.reset()
            return
        self.publish_or_none(self.core.on_wait_timeout())
        log_events(self, self.core.events, warn=True)

    # ---- helpers --------------------------------------------------------------------------

    def publish_or_none(self, out: PlannerOutput | None) -> None:
        if out is not None:
            self.publish(out)

    def publish(self, out: PlannerOutput) -> None:
        self.wait_timer.cancel()
        was = self.teleop_span.active
        if self.teleop_span.update(out.source, self.core.ramping) != was and \
                self.teleop_pub is not None:
            self.teleop_pub.publish(Bool(data=self.teleop_span.active))  # before its command
        self.pub.publish(out.command.to_msg())

    def health_level(self) -> tuple[str, str]:
        c = self.core.counters
        mode = "teleop" if self.core.teleop_active else "teleop ramp" if self.core.ramping \
            else ("target schedule" if self.core.schedule is not None
                  else "target stream / idle")
        if c["rejected"]:
            return "warn", f"{mode}; {c['rejected']} inputs rejected"
        return "ok", mode


def main(args: Sequence[str] | None = None) -> int:
    return run_node(PlannerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
