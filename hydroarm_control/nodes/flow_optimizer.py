"""flow_optimizer node: ee_velocity_cmd + joint_states -> joint_setpoint, flow_estimate, status.

Thin shell over `hydroarm_control.chain.optimizer_core.OptimizerCore` (redundancy resolution of
eqs 14-34 by the `method` parameter, setpoint integration, joint-limit clamp). `method` can be
changed at run time (`ros2 param set /hydroarm/flow_optimizer method anti_saturation`); unknown
names are refused with the list of available ones. The std_srvs/SetBool service `pause` (in the
node's namespace: `/hydroarm/pause`) holds the arm still (valves to null through the valve
controller) until called with false.

    ros2 run hydroarm flow_optimizer --ros-args -p use_sim_time:=true -p method:=pseudo_inverse
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64MultiArray, Int8
from std_srvs.srv import SetBool

from hydroarm_control.chain.optimizer_core import (
    OptimizerCore,
    OptimizerOutput,
    OptimizerSettings,
)
from hydroarm_control.model import LPM, ArmModel, HydroarmConfig, load_config
from hydroarm_control.model.config import flow_threshold_problem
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
from hydroarm_control.resolution import ResolutionParams
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    seconds_to_ns,
    status_msg,
)
from hydroarm_msgs_py.preview import TargetPreview
from hydroarm_msgs_py.status import Status


def parameter_specs(cfg: HydroarmConfig | None = None) -> list[ParamSpec]:
    """The node's parameters (config/parameters.yaml, `flow_optimizer`), defaults from `cfg`
    (default: the shipped config/hydroarm.yaml)."""
    return node_specs("flow_optimizer", cfg if cfg is not None else load_config())


class FlowOptimizerNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__("flow_optimizer", **in_default_namespace(node_kwargs))
        cfg = load_config()  # once: the parameters' defaults and the model
        p = declare_parameters(self, parameter_specs(cfg))
        model = ArmModel(cfg)
        self.names = model.joint_names
        self._published_ns: int | None = None  # stamp of the last step published (publish)
        q_f, q_max, q_leak = p["q_f_lpm"] * LPM, p["q_max_lpm"] * LPM, p["q_leak_lpm"] * LPM
        problem = flow_threshold_problem(p["q_f_lpm"], p["q_leak_lpm"], p["q_max_lpm"])
        if problem is not None:
            raise ParameterError(self.get_name(), "q_f_lpm", p["q_f_lpm"], problem)
        base = ResolutionParams.from_config(cfg)
        optimal = replace(cfg.optimal, time_budget=p["optimal_time_budget_ms"] * 1e-3)
        params = replace(base, k=p["k"], k_m=p["k_m"], q_f=q_f, q_max=q_max, q_leak=q_leak,
                         dt=p["control_period_s"], optimal=optimal,
                         limit_handling=p["limit_handling"])
        self.core = OptimizerCore(model, p["method"], params, OptimizerSettings(
            period=p["control_period_s"],
            resync_threshold=math.radians(p["resync_threshold_deg"]),
            limit_margin=math.radians(p["limit_margin_deg"]),
            halt_manipulability=p["halt_manipulability"],
            joint_state_timeout_ns=seconds_to_ns(p["joint_state_timeout_s"]),
            command_timeout_ns=seconds_to_ns(p["command_timeout_s"]),
            stamps=stamp_policy(p, sim_time_of(self)), pump_pace=p["pump_pace"]))
        self.setpoint_pub = self.create_publisher(
            JointState, topics.JOINT_SETPOINT.name, qos.profile(topics.JOINT_SETPOINT))
        self.estimate_pub = self.create_publisher(
            DiagnosticArray, topics.FLOW_ESTIMATE.name,
            qos.profile(topics.FLOW_ESTIMATE))
        self.status_pub = self.create_publisher(Int8, topics.STATUS.name,
                                                qos.profile(topics.STATUS))
        # Plottable twins of flow_estimate (issue 15 item 6).
        self.joint_flows_pub = self.create_publisher(
            JointState, topics.JOINT_FLOWS.name, qos.profile(topics.JOINT_FLOWS))
        self.values_pub = self.create_publisher(
            Float64MultiArray, topics.FLOW_VALUES.name,
            qos.profile(topics.FLOW_VALUES))
        self.create_subscription(JointState, topics.JOINT_STATES.name,
                                 self.on_joint_state, qos.profile(topics.JOINT_STATES))
        self.create_subscription(TwistStamped, topics.EE_VELOCITY_CMD.name,
                                 self.on_command, qos.profile(topics.EE_VELOCITY_CMD))
        # The points ahead for the preview method (issue 17; docs/preview.md): kept, used by
        # the step whose stamp they cover.
        self.create_subscription(Path, topics.TARGET_PREVIEW.name, self.on_target_preview,
                                 qos.profile(topics.TARGET_PREVIEW))
        # The planner's teleop state, for the teleop pump pace (issue 11, chain/pace.py).
        self.create_subscription(Bool, topics.TELEOP_ACTIVE.name, self.on_teleop_active,
                                 qos.profile(topics.TELEOP_ACTIVE))
        self.create_service(SetBool, topics.PAUSE_SERVICE,
                            self.on_pause)
        # `method` is checked against the registry before a set (declare_parameters' on-set
        # check) and applied after it.
        self.add_post_set_parameters_callback(self.on_parameters_set)
        self.status_timer = steady_timer(self, 0.1, self.on_status_timer)
        self.receipt = JointStateReceipt(self, self.core.reject, plausible=cfg)
        self.health = Health(self, self.health_values, self.health_level)
        self.get_logger().info(
            f"flow_optimizer up: method {p['method']}, Q_f {p['q_f_lpm']} L/min, Q_max "
            f"{p['q_max_lpm']} L/min, T {p['control_period_s']} s, topics under "
            f"{self.get_namespace()}")

    # ---- callbacks ------------------------------------------------------------------------

    def on_joint_state(self, msg: JointState) -> None:
        now = ros_now_ns(self)
        sample = self.receipt.receive(msg, self.names, now)
        if sample is None:
            return
        self.publish(self.core.on_joint_state(sample, now))

    def on_command(self, msg: TwistStamped) -> None:
        command = receive(self.core.reject, "ee_velocity_cmd", EndpointVelocity.from_msg, msg)
        if command is None:
            return
        self.publish(self.core.on_command(command, ros_now_ns(self)))

    def on_target_preview(self, msg: Path) -> None:
        preview = receive(self.core.reject, "target_preview", TargetPreview.from_msg, msg)
        if preview is not None:
            self.core.on_target_preview(preview)

    def on_teleop_active(self, msg: Bool) -> None:
        self.core.set_teleop(bool(msg.data))
        log_events(self, self.core.events)

    def on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        response.message = self.core.pause(bool(request.data))
        response.success = True
        log_events(self, self.core.events)
        self.status_pub.publish(status_msg(Status.PAUSED if self.core.paused else Status.OK))
        return response

    def on_parameters_set(self, params: list[Parameter]) -> None:
        """Post-set: apply an accepted `method` (validated by the on-set check)."""
        for param in params:
            if param.name == "method":
                self.core.set_method(param.value)
                log_events(self, self.core.events)

    def on_status_timer(self) -> None:
        code = self.core.idle_status(ros_now_ns(self))
        if code is not None:
            self.status_pub.publish(status_msg(code))

    # ---- helpers --------------------------------------------------------------------------

    def publish(self, out: OptimizerOutput | None) -> None:
        """The step's outputs. A repeated step (the plant re-sent it) gets its setpoint again,
        which the valve controller may need, but not the observers' topics: status has no
        stamp, and a copy would shift its series by one step in a bag."""
        if out is None:
            return
        self.setpoint_pub.publish(out.setpoint.to_msg())
        stamp = out.setpoint.stamp_ns
        if stamp == self._published_ns:
            return
        self._published_ns = stamp
        self.estimate_pub.publish(out.estimate.to_msg())
        self.joint_flows_pub.publish(out.estimate.to_joint_flows_msg(out.setpoint.velocity))
        self.values_pub.publish(out.estimate.to_values_msg())
        self.status_pub.publish(status_msg(out.status))
        if self.core.events:
            log_events(self, self.core.events)

    def health_values(self) -> dict[str, object]:
        values: dict[str, object] = dict(self.core.counters.snapshot())
        values["method"] = self.core.method
        values["status"] = self.core.last_status.name
        values["paused"] = self.core.paused
        return values

    def health_level(self) -> tuple[str, str]:
        status = self.core.last_status
        c = self.core.counters
        level = "ok" if status in (Status.OK, Status.FLOW_SATURATED, Status.JOINT_NEAR_LIMIT,
                                   Status.PAUSED) else "warn"
        if c["rejected"]:
            level = "warn"
        return level, f"{self.core.method}: {status.name}, {c['rejected']} inputs rejected"


def main(args: Sequence[str] | None = None) -> int:
    return run_node(FlowOptimizerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
