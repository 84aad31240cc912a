"""The teleop pump pace through the separate nodes (issue 11; chain/pace.py): the planner says
teleop_active, flow_optimizer scales the pseudo-inverse's joint velocities to the pump's flow
while it is true, and the arm stays on the commanded line (sim_plant in lock-step, paced at
real time, one process).

+z at 0.5 m/s from the start pose to the end of the reach, where eq 14 asks for up to 62 L/min
against Q_max 26.5 (in-process without the pump pace: 85.9 mm off the line, 1.26x the command;
test/experiments/test_teleop_limits_inprocess.py has that ablation). Measured: the endpoint
from the DH product written out (test/nodes/reference.py) of the recorded joint states.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from hydroarm_control.model import ArmModel
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.sim_plant import SimPlantNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import JointSample, clock_from_msg
from test.nodes.harness import Probe, ros_session
from test.nodes.reference import dh_tool_position

# Paced at real time in one process: one rerun absorbs a scheduling stall.
pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]

MS = 1_000_000
SPEED = 0.5  # [m/s]
START = 1000 * MS  # [ns] sim time the stick is pushed
PUSH = 2400 * MS  # [ns] how long (the +z segment of test_teleop_limits_inprocess)
DEVIATION = 0.040  # [m] the band of test_teleop_limits_inprocess


def _sim_now(probe: Probe, clock: str) -> int:
    msgs = probe.get(clock)
    return clock_from_msg(msgs[-1]) if msgs else -1


def test_the_pseudo_inverse_keeps_the_line_under_teleop_through_the_nodes(arm: ArmModel
                                                                         ) -> None:
    sim = {"use_sim_time": True}
    d = np.array([0.0, 0.0, 1.0])
    with ros_session() as ros:
        ros.add(PlannerNode(**ros.kwargs(**sim)))
        optimizer = ros.add(FlowOptimizerNode(**ros.kwargs(**sim, method="pseudo_inverse")))
        ros.add(ValveControllerNode(**ros.kwargs(**sim)))
        probe = ros.probe()
        js = probe.subscribe(topics.JOINT_STATES, JointState)
        clock = probe.subscribe(topics.CLOCK, Clock)
        active = probe.subscribe(topics.TELEOP_ACTIVE, Bool)
        twist = probe.publisher(topics.CMD_TWIST, TwistStamped)
        ros.add(SimPlantNode(**ros.kwargs(**sim, wait_for_subscribers=4, real_time_factor=1.0)))
        probe.wait_until(lambda: twist.get_subscription_count() >= 1, 10.0, "the planner")
        probe.wait_until(lambda: _sim_now(probe, clock) >= START, 30.0, "sim time")
        msg = TwistStamped()  # stamp 0: now
        msg.twist.linear.z = SPEED
        t0 = _sim_now(probe, clock)
        deadline = time.monotonic() + 60.0
        while _sim_now(probe, clock) < t0 + PUSH and time.monotonic() < deadline:
            twist.publish(msg)
            time.sleep(0.02)
        t1 = _sim_now(probe, clock)
        # the hold (0.2 s in a stream), the ramp to zero (0.5 s at 1 m/s^2), 0.3 s more
        probe.wait_until(lambda: _sim_now(probe, clock) >= t1 + 1000 * MS, 60.0, "the stop")
        probe.wait_until(lambda: len(probe.get(active)) >= 2, 10.0, "teleop_active false")
        said = [m.data for m in probe.get(active)]
        paced = optimizer.core.counters["pump_paced_steps"]
        states = [JointSample.from_msg(m, arm.joint_names) for m in probe.get(js)]
    # on change only: true for the teleop and its ramp, false after it
    assert said == [True, False], said
    assert paced > 20, paced  # the optimizer had the teleop state and scaled
    x = np.array([dh_tool_position(arm.config, s.position) for s in states
                  if s.stamp_ns >= t0])
    rel = x - x[0]
    assert rel[-1] @ d > 0.4  # the arm went up
    deviation = float(np.max(np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)))
    assert deviation <= DEVIATION, deviation
