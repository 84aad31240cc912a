"""The chain nodes in-process: an executor in a background thread, a probe node publishing
inputs and asserting on the outputs (wall clock, no sim time)."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Int8
from std_srvs.srv import SetBool

from hydroarm_control.model import ArmModel
from hydroarm_control.model.errors import ConfigError
from hydroarm_control.nodes.common import ParameterError
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.target_generator import TargetGeneratorNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    FlowEstimate,
    JointSample,
    JointSetpoint,
    TargetPoint,
    ValveCommand,
    health_values,
    named_values,
    stamp_to_ns,
    values_stamp_ns,
)
from hydroarm_msgs_py.status import Status
from test.nodes.harness import Probe, RosSession, ros_session
from test.nodes.reference import dh_tool_position, eq37, fd_jacobian

pytestmark = pytest.mark.ros

ChainFixture = tuple[RosSession, dict[str, Node], Probe]


@pytest.fixture(scope="module")
def chain() -> Iterator[ChainFixture]:
    """planner, flow_optimizer and valve_controller in one executor, plus a probe."""
    with ros_session() as ros:
        nodes = {
            "planner": ros.add(PlannerNode(**ros.kwargs())),
            "flow_optimizer": ros.add(FlowOptimizerNode(**ros.kwargs(method="pseudo_inverse"))),
            "valve_controller": ros.add(ValveControllerNode(**ros.kwargs())),
        }
        probe = ros.probe()
        for topic, kind in ((topics.EE_VELOCITY_CMD, TwistStamped),
                            (topics.JOINT_SETPOINT, JointState),
                            (topics.VALVE_COMMAND, JointState),
                            (topics.FLOW_ESTIMATE, DiagnosticArray),
                            (topics.JOINT_FLOWS, JointState),
                            (topics.FLOW_VALUES, Float64MultiArray),
                            (topics.STATUS, Int8), (topics.DIAGNOSTICS, DiagnosticArray)):
            probe.subscribe(topic, kind)
        js = probe.publisher(topics.JOINT_STATES, JointState)
        tp = probe.publisher(topics.TARGET_POINT, PointStamped)
        probe.wait_for_subscribers(js.topic_name, 3)
        probe.wait_for_subscribers(tp.topic_name, 1)
        probe.wait_for_publishers("/hydroarm/valve_command")
        time.sleep(0.5)  # the chain's inner links
        yield ros, nodes, probe


def _now(probe: Probe) -> int:
    return probe.node.get_clock().now().nanoseconds


def _send(probe: Probe, q: np.ndarray, target: np.ndarray | None) -> int:
    # Stamped a little ahead (within the nodes' future tolerance), the target sent first with
    # the same stamp: the planner pairs them exactly and the state is fresh when it arrives.
    stamp = _now(probe) + 20_000_000
    names = tuple(f"joint{i}" for i in range(1, 8))
    if target is not None:
        probe.publisher(topics.TARGET_POINT, PointStamped).publish(
            TargetPoint(stamp, target).to_msg())
        time.sleep(0.02)
    probe.publisher(topics.JOINT_STATES, JointState).publish(
        JointSample(stamp, names, q, np.zeros(7)).to_msg())
    return stamp


def _by_stamp(probe: Probe, topic: str, stamp: int, timeout: float = 5.0):
    found: list = []

    def has() -> bool:
        found[:] = [m for m in probe.get(topic) if stamp_to_ns(m.header.stamp) == stamp]
        return bool(found)

    probe.wait_until(has, timeout, f"{topic} stamped {stamp}")
    return found[-1]


def test_a_joint_state_yields_eq37_a_matching_setpoint_and_a_finite_valve_command(
        arm: ArmModel, chain) -> None:
    _, nodes, probe = chain
    q = np.array(arm.config.planner.start_joints)
    target = dh_tool_position(arm.config, q) + np.array([0.0, 0.05, -0.03])
    stamp = _send(probe, q, target)
    cmd = EndpointVelocity.from_msg(_by_stamp(probe, "/hydroarm/ee_velocity_cmd", stamp))
    xdot = eq37(arm.config.planner.k_v, arm.config.planner.max_speed, target,
                dh_tool_position(arm.config, q))
    np.testing.assert_allclose(cmd.linear, xdot, atol=1e-9)
    assert np.linalg.norm(xdot) > 0.01
    sp = JointSetpoint.from_msg(_by_stamp(probe, "/hydroarm/joint_setpoint", stamp),
                                arm.joint_names)
    np.testing.assert_allclose(fd_jacobian(arm.config, q) @ sp.velocity, cmd.linear, atol=1e-6)
    u = ValveCommand.from_msg(_by_stamp(probe, "/hydroarm/valve_command", stamp),
                              arm.joint_names)
    assert np.all(np.isfinite(u.opening)) and np.all(np.abs(u.opening) <= 1.0)
    est = FlowEstimate.from_msg(_by_stamp(probe, "/hydroarm/flow_estimate", stamp),
                                arm.joint_names)
    assert est.method == "pseudo_inverse"
    np.testing.assert_allclose(est.joint_flows, arm.joint_flows(q, sp.velocity))
    # The plottable twins: eq 19 flows in effort beside the commanded velocity, and the
    # scalars by the layout label, at the same stamp.
    jf = _by_stamp(probe, "/hydroarm/joint_flows", stamp)
    np.testing.assert_allclose(np.array(jf.effort), arm.joint_flows(q, sp.velocity))
    np.testing.assert_array_equal(np.array(jf.velocity), sp.velocity)
    found: list = []

    def has_values() -> bool:
        found[:] = [v for v in (named_values(m) for m in probe.get("/hydroarm/flow_values"))
                    if values_stamp_ns(v) == stamp]
        return bool(found)

    probe.wait_until(has_values, 5.0, f"flow_values stamped {stamp}")
    for key in ("demand_flow_before", "demand_flow_after", "q_f", "q_max", "k_n", "scale"):
        assert found[-1][key] == getattr(est, key), key


def test_the_method_parameter_changes_at_run_time_and_refuses_unknown_names(
        arm: ArmModel, chain) -> None:
    _, nodes, probe = chain
    opt = nodes["flow_optimizer"]
    bad = opt.set_parameters([Parameter("method", value="teleport")])[0]
    assert not bad.successful and "flow_optimization" in bad.reason
    assert opt.get_parameter("method").value == "pseudo_inverse"
    ok = opt.set_parameters([Parameter("method", value="flow_optimization")])[0]
    assert ok.successful
    q = np.array(arm.config.planner.start_joints)
    stamp = _send(probe, q, dh_tool_position(arm.config, q) + np.array([0.0, 0.05, 0.05]))
    est = FlowEstimate.from_msg(_by_stamp(probe, "/hydroarm/flow_estimate", stamp),
                                arm.joint_names)
    assert est.method == "flow_optimization"
    ro = opt.set_parameters([Parameter("q_f_lpm", value=3.0)])[0]
    assert not ro.successful  # read-only parameters say so
    opt.set_parameters([Parameter("method", value="pseudo_inverse")])


def test_the_pause_service_holds_the_arm_with_null_valves_until_resumed(
        arm: ArmModel, chain: ChainFixture) -> None:
    _, _, probe = chain
    client = probe.node.create_client(SetBool, "/hydroarm/pause")
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(SetBool.Request(data=True))
    probe.wait_until(future.done, 5.0, "pause response")
    assert future.result().success
    q = np.array(arm.config.planner.start_joints)
    stamp = _send(probe, q, dh_tool_position(arm.config, q) + np.array([0.0, 0.1, 0.1]))
    sp = JointSetpoint.from_msg(_by_stamp(probe, "/hydroarm/joint_setpoint", stamp),
                                arm.joint_names)
    assert sp.hold
    u = ValveCommand.from_msg(_by_stamp(probe, "/hydroarm/valve_command", stamp),
                              arm.joint_names)
    np.testing.assert_array_equal(u.opening, np.zeros(7))
    assert any(m.data == Status.PAUSED for m in probe.get("/hydroarm/status"))
    future = client.call_async(SetBool.Request(data=False))
    probe.wait_until(future.done, 5.0, "resume response")
    stamp = _send(probe, q, dh_tool_position(arm.config, q) + np.array([0.0, 0.1, 0.1]))
    sp = JointSetpoint.from_msg(_by_stamp(probe, "/hydroarm/joint_setpoint", stamp),
                                arm.joint_names)
    assert not sp.hold


def test_every_node_reports_its_counters_on_diagnostics(chain: ChainFixture) -> None:
    _, nodes, probe = chain

    def names() -> set[str]:
        return {st.name for m in probe.get("/diagnostics") for st in m.status}

    # status names are the nodes' full names (so two arms' nodes stay apart on /diagnostics)
    expected = {"hydroarm/planner", "hydroarm/flow_optimizer", "hydroarm/valve_controller"}
    probe.wait_until(lambda: expected <= names(), 5.0, "diagnostics of the three nodes")
    last = [m for m in probe.get("/diagnostics")
            if m.status[0].name == "hydroarm/flow_optimizer"][-1]
    values = health_values(last, "hydroarm/flow_optimizer")
    assert values is not None and "rejected" in values and "method" in values


def test_valves_go_to_null_when_joint_states_go_stale(arm: ArmModel, chain: ChainFixture) -> None:
    _, nodes, probe = chain
    q = np.array(arm.config.planner.start_joints)
    stamp = _send(probe, q, dh_tool_position(arm.config, q) + np.array([0.0, 0.2, 0.0]))
    _by_stamp(probe, "/hydroarm/valve_command", stamp)
    probe.clear("/hydroarm/valve_command")
    time.sleep(0.3)  # no joint state for 300 ms > 50 ms

    def nulled() -> bool:
        later = [m for m in probe.get("/hydroarm/valve_command")
                 if stamp_to_ns(m.header.stamp) > stamp]
        return bool(later) and all(not any(m.effort) for m in later)

    probe.wait_until(nulled, 3.0, "null valve commands after the joint states stopped")
    assert nodes["valve_controller"].core.stale_reason == "stale_joint_state"


def test_bad_parameters_fail_at_start_up_naming_parameter_value_and_expectation() -> None:
    with ros_session() as ros:
        with pytest.raises(ParameterError) as err:
            FlowOptimizerNode(**ros.kwargs(method="teleport"))
        assert "method" in str(err.value) and "teleport" in str(err.value)
        assert "pseudo_inverse" in str(err.value)
        with pytest.raises(ConfigError) as err:
            PlannerNode(**ros.kwargs(k_v=-1.0))
        assert "k_v" in str(err.value) and "-1.0" in str(err.value)
        with pytest.raises(ConfigError) as err:
            TargetGeneratorNode(**ros.kwargs(center_m=[0.0, 1.4]))
        assert "center_m" in str(err.value) and "3 values" in str(err.value)
        with pytest.raises(ConfigError) as err:
            FlowOptimizerNode(**ros.kwargs(q_f_lpm=30.0, q_max_lpm=26.5))
        assert "q_f_lpm" in str(err.value)
        # An integer for a float parameter is accepted (ros2 run -p start_time_s:=10).
        node = TargetGeneratorNode(**ros.kwargs(start_time_s=10, duration_s=30))
        assert node.get_parameter("start_time_s").value == 10.0
        node.destroy_node()


def test_parameters_are_declared_with_descriptions_and_ranges() -> None:
    with ros_session() as ros:
        node = PlannerNode(**ros.kwargs())
        d = node.describe_parameter("k_v")
        assert d.description and d.read_only
        assert d.floating_point_range[0].from_value > 0.0
        assert node.get_parameter("k_v").value == pytest.approx(
            __import__("hydroarm_control.model", fromlist=["load_config"]).load_config()
            .planner.k_v)  # the default is the shipped config's
        node.destroy_node()
        opt = FlowOptimizerNode(**ros.kwargs())
        assert not opt.describe_parameter("method").read_only
        assert "pseudo_inverse" in opt.describe_parameter("method").additional_constraints
        opt.destroy_node()


def test_every_topic_and_service_moves_with_the_ros_namespace() -> None:
    """`-r __ns:=/robot2` (what `ros2 run ... --ros-args` and a launch file's namespace pass)
    moves every topic and the pause service; /diagnostics stays global."""
    from hydroarm_control.nodes.sim_plant import SimPlantNode

    with ros_session() as ros:
        remap = ["--ros-args", "-r", "__ns:=/robot2"]
        nodes = [ros.add(cls(**ros.kwargs(use_sim_time=True), cli_args=remap)) for cls in
                 (PlannerNode, FlowOptimizerNode, ValveControllerNode, TargetGeneratorNode,
                  SimPlantNode)]
        assert {n.get_fully_qualified_name() for n in nodes} == {
            "/robot2/planner", "/robot2/flow_optimizer", "/robot2/valve_controller",
            "/robot2/target_generator", "/robot2/sim_plant"}
        probe = ros.probe()
        for t in topics.ALL_TOPICS:
            if t.name.startswith("/") or t in (topics.CMD_TWIST, topics.CMD_VEL):
                continue  # global, or subscribed only (below)
            probe.wait_for_publishers(t.resolve("/robot2"))
            assert probe.node.count_publishers(t.resolve()) == 0, t.name  # nothing left behind
        for name in ("joint_states", "target_point", "cmd_vel", "cmd_twist", "valve_command",
                     "joint_setpoint", "ee_velocity_cmd", "target_schedule"):
            probe.wait_until(lambda t=name: probe.node.count_subscribers(f"/robot2/{t}") >= 1,
                             10.0, name)
        probe.wait_until(lambda: len(probe.node.get_publishers_info_by_topic("/diagnostics"))
                         >= 5, 10.0, "/diagnostics stays global")
        services = dict(probe.node.get_service_names_and_types())
        assert "/robot2/pause" in services and "/hydroarm/pause" not in services


def test_the_retired_prefix_parameter_is_refused_unless_it_names_the_namespace() -> None:
    with ros_session() as ros:
        with pytest.raises(ParameterError) as err:
            PlannerNode(**ros.kwargs(prefix="/robot2"))
        assert "prefix" in str(err.value) and "__ns:=/robot2" in str(err.value)
        # an old params file saying prefix: /hydroarm still loads (it is the namespace)
        node = PlannerNode(**ros.kwargs(prefix="/hydroarm"))
        assert node.get_fully_qualified_name() == "/hydroarm/planner"
        node.destroy_node()
