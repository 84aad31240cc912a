"""A step the plant re-sends (same stamp) is answered again with its valve command, but the
observers' topics carry each step once: status (std_msgs/Int8) has no stamp, so a copy shifted
its series by one step in a bag (seen: a composed-chain bag whose step 0 came twice differed
from the separate nodes' bag from the first target step on). Both forms: the separate nodes
and the composed chain. Ablation (tried once): with the repeat check removed, both fail on the
status count."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Int8

from hydroarm_control.model import ArmModel
from hydroarm_control.nodes.control_chain import ControlChainNode
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import JointSample, stamp_to_ns
from test.nodes.harness import RosSession, ros_session

pytestmark = pytest.mark.ros


# Sim time, as in lock-step: the nodes' wall-time health timers (null valves and a stale
# status when nothing comes) stay quiet while the clock stands still.
SIM = {"use_sim_time": True}
STAMP = 1_000_000_000


def _separate(ros: RosSession) -> list[Node]:
    return [PlannerNode(**ros.kwargs(**SIM)),
            FlowOptimizerNode(**ros.kwargs(**SIM, method="pseudo_inverse")),
            ValveControllerNode(**ros.kwargs(**SIM))]


def _composed(ros: RosSession) -> list[Node]:
    node = ControlChainNode(**ros.kwargs(**SIM, **{"flow_optimizer:method": "pseudo_inverse"}))
    return [node, *node.companions]


@pytest.mark.parametrize("build,subscribers", [(_separate, 3), (_composed, 1)],
                         ids=["separate", "composed"])
def test_a_resent_step_gets_its_valve_command_again_and_the_observers_one_copy(
        arm: ArmModel, build: Callable[[RosSession], list[Node]], subscribers: int) -> None:
    with ros_session() as ros:
        for node in build(ros):
            ros.add(node)
        probe = ros.probe()
        valve = probe.subscribe(topics.VALVE_COMMAND, JointState)
        status = probe.subscribe(topics.STATUS, Int8)
        estimate = probe.subscribe(topics.FLOW_ESTIMATE, DiagnosticArray)
        js = probe.publisher(topics.JOINT_STATES, JointState)
        probe.wait_for_subscribers(js.topic_name, subscribers, 20.0)
        for name in (valve, status, estimate):
            probe.wait_for_publishers(name, 1, 20.0)
        clock = probe.publisher(topics.CLOCK, Clock)
        probe.wait_for_subscribers(clock.topic_name, subscribers, 20.0)
        time.sleep(0.5)  # the separate nodes' inner links
        tick = Clock()
        tick.clock.sec = STAMP // 1_000_000_000
        clock.publish(tick)
        time.sleep(0.2)
        stamp = STAMP
        msg = JointSample(stamp, arm.joint_names, np.array(arm.config.planner.start_joints),
                          np.zeros(arm.n)).to_msg()
        js.publish(msg)
        probe.wait_until(lambda: len(probe.get(valve)) == 1, 10.0, "the step's valve command")
        probe.wait_until(lambda: len(probe.get(status)) == 1, 10.0, "the step's status")
        js.publish(msg)  # the plant re-sends the step
        probe.wait_until(lambda: len(probe.get(valve)) == 2, 10.0, "the valve command again")
        time.sleep(0.5)  # time for any copy on the observers' topics to arrive
        assert [stamp_to_ns(m.header.stamp) for m in probe.get(valve)] == [stamp, stamp]
        assert len(probe.get(status)) == 1
        assert [stamp_to_ns(m.header.stamp) for m in probe.get(estimate)] == [stamp]
