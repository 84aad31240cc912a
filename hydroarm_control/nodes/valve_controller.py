"""valve_controller node: joint_setpoint + joint_states -> valve_command (PID, Table 3).

Thin shell over `hydroarm_control.chain.controller_core.ControllerCore` with the PID of
`hydroarm_control.valve_control` (gains from config/hydroarm.yaml `pid`). Valve commands are
sensor_msgs/JointState with `effort` = opening in [-1, 1], stamped with the step's joint-state
stamp. When joint states go stale (`stale_timeout_s`, default 50 ms) or setpoints stop
(`setpoint_timeout_s`) the valves go to null, it logs why once and counts it on /diagnostics.

    ros2 run hydroarm valve_controller --ros-args -p use_sim_time:=true
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydroarm_control.chain.controller_core import (
    ControllerCore,
    ControllerOutput,
    ControllerSettings,
)
from hydroarm_control.model import ArmModel, HydroarmConfig, load_config
from hydroarm_control.nodes.common import (
    Health,
    JointStateReceipt,
    declare_parameters,
    in_default_namespace,
    log_events,
    receive,
    ros_now_ns,
    run_node,
    sim_time_of,
    stamp_policy,
)
from hydroarm_control.nodes.parameters import ParamSpec, node_specs
from hydroarm_control.safety import EnvelopeLimits
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import JointSetpoint, ValveCommand, seconds_to_ns


def parameter_specs(cfg: HydroarmConfig | None = None) -> list[ParamSpec]:
    """The node's parameters (config/parameters.yaml, `valve_controller`), defaults from `cfg`
    (default: the shipped config/hydroarm.yaml)."""
    return node_specs("valve_controller", cfg if cfg is not None else load_config())


class ValveControllerNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("valve_controller", **in_default_namespace(node_kwargs))
        cfg = load_config()
        p = declare_parameters(self, parameter_specs(cfg))
        model = ArmModel(cfg)
        self.names = model.joint_names
        period = p["control_period_s"]
        self.core = ControllerCore(self.names, JointPid.from_config(cfg, model),
                                   ControllerSettings(
            period=period, max_gap=p["max_gap_s"] or 5.0 * period,
            stale_timeout_ns=seconds_to_ns(p["stale_timeout_s"]),
            setpoint_timeout_ns=seconds_to_ns(p["setpoint_timeout_s"]),
            stamps=stamp_policy(p, sim_time_of(self)),
            envelope=EnvelopeLimits.from_config(cfg)))  # the node's config, not a second load
        self.pub = self.create_publisher(JointState, topics.VALVE_COMMAND.name,
                                         qos.profile(topics.VALVE_COMMAND))
        self.create_subscription(JointState, topics.JOINT_STATES.name,
                                 self.on_joint_state, qos.profile(topics.JOINT_STATES))
        self.create_subscription(JointState, topics.JOINT_SETPOINT.name,
                                 self.on_setpoint, qos.profile(topics.JOINT_SETPOINT))
        # Staleness is judged on the node clock (sim time under use_sim_time).
        self.create_timer(1.0 / p["check_rate_hz"], self.on_check)
        self.receipt = JointStateReceipt(self, self.core.reject)
        self.health = Health(self, self.core.counters.snapshot, self.health_level)
        self.get_logger().info(
            f"valve_controller up: PID ({cfg.pid.units}), stale timeout "
            f"{p['stale_timeout_s']} s, topics under {self.get_namespace()}")

    def on_joint_state(self, msg: JointState) -> None:
        now = ros_now_ns(self)
        sample = self.receipt.receive(msg, self.names, now)
        if sample is None:
            return
        self.publish(self.core.on_joint_state(sample, now))

    def on_setpoint(self, msg: JointState) -> None:
        setpoint = receive(self.core.reject, "joint_setpoint", JointSetpoint.from_msg, msg,
                           self.names)
        if setpoint is None:
            return
        self.publish(self.core.on_setpoint(setpoint, ros_now_ns(self)))

    def on_check(self) -> None:
        self.publish(self.core.check_stale(ros_now_ns(self)))

    def publish(self, out: ControllerOutput | None) -> None:
        if out is not None:
            self.pub.publish(out.command.to_msg())
        if self.core.events:
            log_events(self, self.core.events, warn=out is not None and out.reason != "pid")

    def on_callback_error(self, text: str) -> None:
        """run_node: a callback of this process raised. Null valves now and for every later
        step (ControllerCore.fault, latched); /diagnostics says ERROR (Health.fault)."""
        self.publish(self.core.fault(f"a callback raised {text}", ros_now_ns(self)))

    def close(self) -> None:
        """Stopping (SIGINT/SIGTERM; run_node calls this with ROS still up): on wall time (a
        real arm through hardware_bridge) the last word is every valve at null, stamped now.
        In lock-step on sim time nothing is sent: the plant nulls a step nobody answers itself
        (docs/lockstep.md), and a second command for an answered stamp would contradict it."""
        from rclpy.duration import Duration

        if not self.context.ok() or self.get_parameter("use_sim_time").value:
            return
        self.pub.publish(ValveCommand.null(ros_now_ns(self) or 0, self.names).to_msg())
        self.pub.wait_for_all_acked(Duration(seconds=0.2))

    def health_level(self) -> tuple[str, str]:
        c = self.core.counters
        if self.core.fault_reason is not None:
            return "error", f"valves at null: {self.core.fault_reason}"
        if self.core.stale_reason is not None:
            return "warn", f"valves at null: {self.core.stale_reason}"
        if c["rejected"]:
            return "warn", f"{c['rejected']} inputs rejected"
        return "ok", "PID running"


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ValveControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
