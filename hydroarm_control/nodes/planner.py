"""planner node: joint_states + target_point (or teleop) -> ee_velocity_cmd (eq 37).

Thin shell over `hydroarm_control.chain.planner_core.PlannerCore`: one endpoint velocity per joint
state, stamped with that joint state's stamp. Teleop: geometry_msgs/TwistStamped on cmd_twist
(MoveIt Servo) and geometry_msgs/Twist on cmd_vel (teleop_twist_keyboard), base frame, linear
part; after `teleop_timeout_s` without a twist it commands zero velocity and says so once.

    ros2 run hydroarm planner --ros-args -p use_sim_time:=true
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydroarm_control.chain.planner_core import PlannerCore, PlannerOutput, PlannerSettings
from hydroarm_control.model import ArmModel, load_config
from hydroarm_control.nodes.common import (
    PREFIX_SPEC,
    STAMP_SPECS,
    ClockMismatchWarner,
    Health,
    ParamSpec,
    declare_parameters,
    log_events,
    ros_now_ns,
    run_node,
    stamp_policy,
    steady_timer,
)
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import (
    ConversionError,
    EndpointVelocity,
    JointSample,
    TargetPoint,
    TargetSchedule,
    seconds_to_ns,
)


def parameter_specs() -> list[ParamSpec]:
    cfg = load_config()
    p = cfg.planner
    return [
        PREFIX_SPEC,
        ParamSpec("control_period_s", p.control_period,
                  "Nominal control period [s] (the paper's 10 ms); the planner runs on joint-state "
                  "events, this sets the default target freshness.", lo=1e-4, hi=1.0),
        ParamSpec("k_v", p.k_v, "Eq 37 gain k_v [1/s].", lo=1e-6, hi=1000.0),
        ParamSpec("max_speed_m_s", p.max_speed, "Endpoint speed limit [m/s] on eq 37 and teleop.",
                  lo=1e-6, hi=10.0),
        ParamSpec("teleop_timeout_s", 0.2,
                  "Teleop twist timeout [s]; then zero velocity (said once).", lo=0.001, hi=10.0),
        ParamSpec("target_wait_s", 1.0,
                  "Wall time [s] a step inside the target schedule waits for its target point "
                  "(lock-step); then zero velocity, counted.", lo=0.001, hi=60.0),
        ParamSpec("target_timeout_s", 0.0,
                  "Without a schedule: a target older than this [s] is ignored (0: 3 control "
                  "periods).", lo=0.0, hi=10.0),
        *STAMP_SPECS,
        ParamSpec("frame_id", cfg.base_frame, "Base frame of target points and twists."),
    ]


class PlannerNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("planner", **node_kwargs)
        p = declare_parameters(self, parameter_specs())
        model = ArmModel(load_config())
        self.names = model.joint_names
        self.frame_id: str = p["frame_id"]
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        target_timeout = p["target_timeout_s"] or 3.0 * p["control_period_s"]
        self.core = PlannerCore(model, PlannerSettings(
            k_v=p["k_v"], max_speed=p["max_speed_m_s"],
            teleop_timeout_ns=seconds_to_ns(p["teleop_timeout_s"]),
            target_timeout_ns=seconds_to_ns(target_timeout),
            stamps=stamp_policy(p),
            frame_id=self.frame_id))
        prefix = p["prefix"]
        self.target_topic = topics.TARGET_POINT.resolve(prefix)
        self.pub = self.create_publisher(TwistStamped, topics.EE_VELOCITY_CMD.resolve(prefix),
                                         qos.profile(topics.EE_VELOCITY_CMD))
        self.create_subscription(JointState, topics.JOINT_STATES.resolve(prefix),
                                 self.on_joint_state, qos.profile(topics.JOINT_STATES))
        self.create_subscription(PointStamped, self.target_topic, self.on_target,
                                 qos.profile(topics.TARGET_POINT))
        self.create_subscription(DiagnosticArray, topics.TARGET_SCHEDULE.resolve(prefix),
                                 self.on_schedule, qos.profile(topics.TARGET_SCHEDULE))
        self.create_subscription(TwistStamped, topics.CMD_TWIST.resolve(prefix),
                                 self.on_twist_stamped, qos.profile(topics.CMD_TWIST))
        self.create_subscription(Twist, topics.CMD_VEL.resolve(prefix), self.on_twist,
                                 qos.profile(topics.CMD_VEL))
        self.wait_timer = steady_timer(self, p["target_wait_s"], self.on_wait_timeout)
        self.wait_timer.cancel()
        self.mismatch = ClockMismatchWarner(self)
        self.health = Health(self, self.core.counters.snapshot, self.health_level)
        self.get_logger().info(
            f"planner up: eq 37 k_v={p['k_v']} 1/s, max {p['max_speed_m_s']} m/s, "
            f"teleop timeout {p['teleop_timeout_s']} s, topics under {prefix}")

    # ---- callbacks ------------------------------------------------------------------------

    def on_joint_state(self, msg: JointState) -> None:
        now = ros_now_ns(self)
        sample = self.mismatch.joint_sample(msg, self.names, self.core, now)
        if sample is None:
            return
        self.on_sample(sample, now)

    def on_sample(self, sample: JointSample, now: int | None) -> None:
        """The step of one accepted joint state (control_chain calls it directly)."""
        # In lock-step a target publisher's schedule decides which steps wait for a target;
        # until it has arrived (latched, right after discovery) the step waits for it.
        expected = self.sim_time and self.core.schedule is None and \
            self.count_publishers(self.target_topic) > 0
        out = self.core.on_joint_state(sample, now, schedule_expected=expected)
        if out is not None:
            self.publish(out)
        elif self.core.waiting:
            if self.count_publishers(self.target_topic) == 0:
                self.core.forget_schedule()  # the target generator is gone
                self.publish_or_none(self.core.on_wait_timeout())
            else:
                self.wait_timer.reset()
        log_events(self, self.core.events)

    def on_target(self, msg: PointStamped) -> None:
        try:
            target = TargetPoint.from_msg(msg, self.frame_id)
        except ConversionError as err:
            self.core.reject("target_point", err)
            return
        self.publish_or_none(self.core.on_target(target, ros_now_ns(self)))

    def on_schedule(self, msg: DiagnosticArray) -> None:
        try:
            schedule = TargetSchedule.from_msg(msg)
        except ConversionError as err:
            self.core.reject("target_schedule", err)
            return
        out = self.core.on_schedule(schedule)
        if out is not None:
            self.publish(out)
        elif self.core.waiting:
            self.wait_timer.reset()  # now waiting for the step's target

    def on_twist_stamped(self, msg: TwistStamped) -> None:
        try:
            cmd = EndpointVelocity.from_msg(msg, self.frame_id)
        except ConversionError as err:
            self.core.reject("cmd_twist", err)
            return
        self.core.on_teleop(cmd, ros_now_ns(self) or 0, stamped=True, topic="cmd_twist")
        log_events(self, self.core.events)

    def on_twist(self, msg: Twist) -> None:
        now = ros_now_ns(self) or 0
        try:
            cmd = EndpointVelocity.from_twist(msg, now, self.frame_id)
        except ConversionError as err:
            self.core.reject("cmd_vel", err)
            return
        self.core.on_teleop(cmd, now, stamped=False, topic="cmd_vel")
        log_events(self, self.core.events)

    def on_wait_timeout(self) -> None:
        self.wait_timer.cancel()
        self.publish_or_none(self.core.on_wait_timeout())
        log_events(self, self.core.events, warn=True)

    # ---- helpers --------------------------------------------------------------------------

    def publish_or_none(self, out: PlannerOutput | None) -> None:
        if out is not None:
            self.publish(out)

    def publish(self, out: PlannerOutput) -> None:
        self.wait_timer.cancel()
        self.pub.publish(out.command.to_msg())

    def health_level(self) -> tuple[str, str]:
        c = self.core.counters
        mode = "teleop" if self.core.teleop_active else (
            "target schedule" if self.core.schedule is not None else "target stream / idle")
        if c["rejected"]:
            return "warn", f"{mode}; {c['rejected']} inputs rejected"
        return "ok", mode


def main(args: Sequence[str] | None = None) -> int:
    return run_node(PlannerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
