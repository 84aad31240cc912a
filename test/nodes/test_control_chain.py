"""control_chain: the three chain nodes in one process, handing off by direct calls.

- In lock-step it gives bit-identical bags to the separate node processes and to the in-process
  runner, for the same run (every message on every topic, test/bag_equality.py).
- It keeps the outward contract: nodes /planner, /flow_optimizer, /valve_controller with their
  parameters (a run-time method switch through the parameter service) and the pause service;
  a joint state in gives a valve command out with its stamp plus ee_velocity_cmd,
  joint_setpoint, flow_estimate and status; nothing inside the process goes over DDS (no
  subscriber on ee_velocity_cmd or joint_setpoint, one on joint_states); the deadline counters
  are on /diagnostics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Int8
from std_srvs.srv import SetBool

from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess
from hydroarm_control.model import ArmModel
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    FlowEstimate,
    JointSample,
    JointSetpoint,
    ValveCommand,
    health_values,
)
from test.bag_equality import assert_same_bags
from test.chain_runs import RUN, lockstep_bag
from test.nodes.harness import chain, quiet_domain_environment, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.slow]


# One rerun: on a heavily loaded machine a DDS pair can match after the plant starts stepping
# (the plant waits for its joint_states subscribers only), so the recorder or the planner misses
# the first messages of a topic (seen at load average 20: no target points before 0.69 s). A
# real difference between the forms fails twice.
@pytest.mark.flaky(reruns=1)
def test_composed_separate_and_in_process_forms_give_bit_identical_bags(tmp_path: Path
                                                                        ) -> None:
    domain = int(quiet_domain_environment()["ROS_DOMAIN_ID"])
    separate = lockstep_bag(tmp_path / "separate", domain, "separate")
    composed = lockstep_bag(tmp_path / "composed", domain, "composed")
    inprocess = run_inprocess(InProcessRun(bag=tmp_path / "inprocess", **RUN)).bag
    assert inprocess is not None
    every = 201 * 12 + 151 + 1  # twelve topics per step, 151 targets, the target schedule
    assert assert_same_bags(separate, composed) == every
    assert assert_same_bags(composed, inprocess) == every


def test_one_process_keeps_names_parameters_services_and_publishes_valve_first(
        arm: ArmModel, tmp_path: Path) -> None:
    with chain(tmp_path) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        names = arm.joint_names
        valve = probe.subscribe(topics.VALVE_COMMAND, JointState)
        ee = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
        sp = probe.subscribe(topics.JOINT_SETPOINT, JointState)
        fe = probe.subscribe(topics.FLOW_ESTIMATE, DiagnosticArray)
        st = probe.subscribe(topics.STATUS, Int8)
        diag = probe.subscribe(topics.DIAGNOSTICS, DiagnosticArray)
        js = probe.publisher(topics.JOINT_STATES, JointState)
        procs.start("control_chain", {"flow_optimizer:method": "pseudo_inverse"})
        node = probe.node
        try:
            probe.wait_for_subscribers(js.topic_name, 1, 30.0)
            chain_names = {"planner", "flow_optimizer", "valve_controller"}
            probe.wait_until(lambda: chain_names <= set(node.get_node_names()), 10.0,
                             "the three chain nodes")
            # the hand-off is not over DDS: nobody listens on the intermediate topics
            for name in (topics.EE_VELOCITY_CMD, topics.JOINT_SETPOINT):
                assert node.count_subscribers(name.resolve("/hydroarm")) == 1  # the probe only
            assert node.count_subscribers(js.topic_name) == 1
            params = AsyncParameterClient(node, "/hydroarm/flow_optimizer")
            assert params.wait_for_services(timeout_sec=10.0)
            future = params.set_parameters([Parameter("method", value="flow_optimization")])
            probe.wait_until(future.done, 10.0, "the parameter service")
            assert future.result().results[0].successful
            bad = params.set_parameters([Parameter("method", value="no_such_method")])
            probe.wait_until(bad.done, 10.0, "the parameter service")
            assert not bad.result().results[0].successful
            pause = node.create_client(SetBool, "/hydroarm/pause")
            assert pause.wait_for_service(timeout_sec=10.0)

            q = np.array(arm.config.planner.start_joints)
            stamps = []
            for k in range(5):
                t = node.get_clock().now().nanoseconds
                stamps.append(t)
                js.publish(JointSample(t, names, q, np.zeros(arm.n)).to_msg())
                probe.wait_until(lambda k=k: len(probe.get(valve)) > k, 10.0, "a valve command")
            probe.wait_until(lambda: len(probe.get(st)) >= 5 and len(probe.get(fe)) >= 5, 5.0,
                             "the observers' topics")

            # a bad joint state: no valve command, counted by each of the three nodes
            bad_stamp = node.get_clock().now().nanoseconds
            bad = JointSample(bad_stamp, names, q, np.zeros(arm.n)).to_msg()
            bad.position[2] = float("nan")
            js.publish(bad)

            def health(name: str) -> dict[str, str] | None:
                for m in reversed(probe.get(diag)):
                    values = health_values(m, f"hydroarm/{name}")  # full node name
                    if values is not None:
                        return values
                return None

            def valve_health() -> dict[str, str] | None:
                return health("valve_controller")

            probe.wait_until(lambda: (valve_health() or {}).get("steps_timed") == "5", 20.0,
                             "valve_controller health with the deadline counters")
            for name in ("planner", "flow_optimizer", "valve_controller"):
                probe.wait_until(lambda name=name: int((health(name) or {}).get(
                    "rejected/joint_states/non_finite", 0)) == 1, 20.0, f"{name}'s rejection")
        except AssertionError as err:
            raise AssertionError(f"{err}\n{procs.logs()}") from None
        health = valve_health()
        assert health is not None and int(health["deadline_misses"]) <= 5
        assert int(health["latency_max_us"]) > 0
        valves = [ValveCommand.from_msg(m, names) for m in probe.get(valve)]
        assert bad_stamp not in {v.stamp_ns for v in valves}
        answers = [v for v in valves if v.stamp_ns in stamps]
        assert [v.stamp_ns for v in answers] == stamps
        assert all(np.all(np.isfinite(v.opening)) for v in answers)
        # the rest: the stale-input rule nulling the valves once joint states stopped
        assert all(not np.any(v.opening) and v.stamp_ns > stamps[-1] for v in valves
                   if v.stamp_ns not in stamps)
        setpoints = [JointSetpoint.from_msg(m, names) for m in probe.get(sp)]
        assert [s.stamp_ns for s in setpoints] == stamps
        assert {FlowEstimate.from_msg(m, names).method for m in probe.get(fe)} == \
            {"flow_optimization"}
        assert len(probe.get(ee)) == 5
        # the valve command of a step leaves before that step's observer topics
        first_valve = probe.timed(valve)[0][0]
        first_setpoint = probe.timed(sp)[0][0]
        assert first_valve <= first_setpoint + 0.05


def test_joint_states_handed_in_from_another_thread_give_the_valve_command_first(
        arm: ArmModel) -> None:
    """external_states (the composed bridge): no joint_states subscription; a sample handed in
    from another thread runs the step under the chain's lock, the valve sink gets the command
    before the valve_command topic does, and the executor's callbacks keep running."""
    import threading
    import time

    from hydroarm_control.nodes.control_chain import ControlChainNode

    with ros_session() as ros:
        probe = ros.probe()
        valve = probe.subscribe(topics.VALVE_COMMAND, JointState)
        node = ControlChainNode(external_states=True, **ros.kwargs())
        ros.add(node)
        for other in node.companions:
            ros.add(other)
        sunk: list[tuple[int, float]] = []
        node.valve_sink = lambda cmd: sunk.append((cmd.stamp_ns, time.monotonic()))
        probe.wait_until(lambda: probe.node.count_publishers(
            topics.VALVE_COMMAND.resolve("/hydroarm")) >= 1, 10.0, "the chain")
        assert probe.node.count_subscribers(topics.JOINT_STATES.resolve("/hydroarm")) == 0
        q = np.array(arm.config.planner.start_joints)
        stamps: list[int] = []

        def feed() -> None:
            for _ in range(20):
                t = node.get_clock().now().nanoseconds
                stamps.append(t)
                node.on_sample_in(JointSample(t, arm.joint_names, q, np.zeros(arm.n)))
                time.sleep(0.01)

        worker = threading.Thread(target=feed)
        worker.start()
        worker.join(10.0)
        probe.wait_until(lambda: len([m for m in probe.get(valve)
                                      if ValveCommand.from_msg(m, arm.joint_names).stamp_ns
                                      in stamps]) == 20, 10.0, "20 valve commands")
        assert [s for s, _ in sunk] == stamps
        received = {ValveCommand.from_msg(m, arm.joint_names).stamp_ns: t
                    for t, m in probe.timed(valve)}
        assert all(t_sink <= received[s] for s, t_sink in sunk)
        assert node.controller_node.core.counters["steps_timed"] == 20
        plain = ControlChainNode(**ros.kwargs())  # joint states from the topic
        try:
            with pytest.raises(RuntimeError):
                plain.on_sample_in(JointSample(stamps[-1], arm.joint_names, q, np.zeros(arm.n)))
        finally:
            for n in (*plain.companions, plain):
                n.destroy_node()
