"""Teleop through the node graph in one process (sim_plant in lock-step, paced at real time):
a zero-stamp TwistStamped on cmd_twist, then one on cmd_vel, then an unstamped Twist on cmd_vel
(the planner's cmd_vel subscription follows its publishers' type) each moves the arm, and each
stop is a ramp (issue 11 items 3-4).

The motion is measured: the endpoint from forward kinematics (eqs 1-3 written out in
test/nodes/reference.py) of the recorded joint states, against the commanded velocity.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import Twist, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel
from hydroarm_control.nodes.common import ParameterError
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode
from hydroarm_control.nodes.planner import PlannerNode
from hydroarm_control.nodes.sim_plant import SimPlantNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import EndpointVelocity, JointSample, clock_from_msg
from test.nodes.harness import Probe, ros_session
from test.nodes.reference import dh_tool_position

# Paced at real time in one process: one rerun absorbs a scheduling stall.
pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]

S = 1_000_000_000
MS = 1_000_000
T = 10 * MS
V_Y = np.array([0.0, 0.15, 0.0])  # [m/s] on cmd_twist
V_Z = np.array([0.0, 0.0, 0.15])  # [m/s] on cmd_vel (TwistStamped)
V_X = np.array([0.15, 0.0, 0.0])  # [m/s] on cmd_vel (Twist)
PUSH = 1000 * MS  # [ns] sim time each twist stream lasts
SETTLE = 1700 * MS  # [ns] sim time after a push: hold, ramp, rest


def _zero_stamp_twist(v: np.ndarray) -> TwistStamped:
    msg = TwistStamped()  # header.stamp = 0, frame_id = "": what `ros2 topic pub` sends
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(x) for x in v)
    return msg


def _twist(v: np.ndarray) -> Twist:
    msg = Twist()  # teleop_twist_keyboard's default (stamped:=false)
    msg.linear.x, msg.linear.y, msg.linear.z = (float(x) for x in v)
    return msg


def _push(pub, msg: object, probe: Probe, clock: str) -> None:  # type: ignore[no-untyped-def]
    """A 50 Hz (wall) stream for PUSH of sim time (the plant may run behind under load)."""
    until, deadline = _sim_now(probe, clock) + PUSH, time.monotonic() + 60.0
    while _sim_now(probe, clock) < until and time.monotonic() < deadline:
        pub.publish(msg)
        time.sleep(0.02)


def _sim_now(probe: Probe, clock: str) -> int:
    msgs = probe.get(clock)
    return clock_from_msg(msgs[-1]) if msgs else -1


def _settle(probe: Probe, clock: str) -> None:
    """Wait in sim time (the plant may run behind the wall clock under load) for the longest
    hold (0.75 s), the ramp and 0.6 s at rest."""
    until = _sim_now(probe, clock) + SETTLE
    probe.wait_until(lambda: _sim_now(probe, clock) >= until, 60.0, "sim time to settle")


def test_zero_stamp_twists_on_cmd_twist_and_cmd_vel_move_the_arm_and_stop_ramped(
        arm: ArmModel) -> None:
    sim = {"use_sim_time": True}
    a_max = arm.config.planner.max_acceleration
    with ros_session() as ros:
        planner = ros.add(PlannerNode(**ros.kwargs(**sim)))
        ros.add(FlowOptimizerNode(**ros.kwargs(**sim, method="pseudo_inverse")))
        ros.add(ValveControllerNode(**ros.kwargs(**sim)))
        probe = ros.probe()
        js = probe.subscribe(topics.JOINT_STATES, JointState)
        ee = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
        clock = probe.subscribe(topics.CLOCK, Clock)
        twist = probe.publisher(topics.CMD_TWIST, TwistStamped)
        ros.add(SimPlantNode(**ros.kwargs(**sim, wait_for_subscribers=4, real_time_factor=1.0)))
        # cmd_vel as TwistStamped comes from another participant (one participant holds one
        # type per topic, and the planner's cmd_vel starts as Twist), like a teleop process.
        with ros_session(ros.domain_id) as teleop:
            vel = teleop.probe("teleop").publisher(topics.CMD_VEL, TwistStamped)
            probe.wait_until(lambda: twist.get_subscription_count() >= 1, 10.0, "the planner")
            # Past the 1 s stamp age limit: stamp 0 taken literally would be "from the past".
            probe.wait_until(lambda: _sim_now(probe, clock) >= 1500 * MS, 30.0, "sim time")
            t_y = _sim_now(probe, clock)
            _push(twist, _zero_stamp_twist(V_Y), probe, clock)
            _settle(probe, clock)
            # The planner re-subscribes cmd_vel as TwistStamped once it sees this publisher.
            probe.wait_until(lambda: vel.get_subscription_count() >= 1, 10.0,
                             "the planner's cmd_vel subscription as TwistStamped")
            t_z = _sim_now(probe, clock)
            _push(vel, _zero_stamp_twist(V_Z), probe, clock)
            _settle(probe, clock)
            t_x = _sim_now(probe, clock)
        assert planner.cmd_vel_type == "twist_stamped"
        # That publisher is gone; an unstamped Twist one (teleop_twist_keyboard's default) comes:
        # the planner follows it back to Twist.
        with ros_session(ros.domain_id) as keyboard:
            kb = keyboard.probe("keyboard").publisher(topics.CMD_VEL, Twist)
            probe.wait_until(lambda: kb.get_subscription_count() >= 1, 10.0,
                             "the planner's cmd_vel subscription as Twist again")
            t_x = _sim_now(probe, clock)
            _push(kb, _twist(V_X), probe, clock)
            _settle(probe, clock)
            t_end = _sim_now(probe, clock)
        assert planner.cmd_vel_type == "twist"
        assert planner.core.counters["rejected"] == 0, planner.core.counters.snapshot()
        states = {s.stamp_ns: s for s in (JointSample.from_msg(m, arm.joint_names)
                                          for m in probe.get(js))}
        commands = {c.stamp_ns: c for c in (EndpointVelocity.from_msg(m) for m in probe.get(ee))}
    cfg = arm.config
    grid = sorted(t for t in commands if t in states)
    v_cmd = np.array([commands[t].linear for t in grid])

    def endpoint(t: int) -> np.ndarray:
        return dh_tool_position(cfg, states[t].position)

    for v, start, end in ((V_Y, t_y, t_z), (V_Z, t_z, t_x), (V_X, t_x, t_end)):
        window = [t for t in grid if start <= t < end]
        cmd = np.array([commands[t].linear for t in window])
        moving = [t for t, c in zip(window, cmd, strict=True) if np.any(c)]
        assert len(moving) > 50, f"the twists never reached the planner's output ({v})"
        # Measured motion: the endpoint moved along the command, by about what was commanded.
        moved = endpoint(window[-1]) - endpoint(window[0])
        commanded = cmd.sum(axis=0) * (T / S)
        cosine = moved @ v / (np.linalg.norm(moved) * np.linalg.norm(v))
        assert cosine > 0.95, f"moved {moved} for {v}"
        assert 0.7 < np.linalg.norm(moved) / np.linalg.norm(commanded) < 1.3, (moved, commanded)
        # The stop is a ramp: the command falls by a_max dt per step from full speed to zero.
        last = max(moving)
        tail = np.linalg.norm(np.array([commands[t].linear for t in window
                                        if last - 40 * T <= t <= last]), axis=1)
        ramp = tail[tail < np.linalg.norm(v) - 1e-9]
        np.testing.assert_allclose(np.diff(ramp), -a_max * T / S, atol=1e-9)
        assert len(ramp) >= int(np.linalg.norm(v) / (a_max * T / S)) - 1
        # ... and the arm comes to rest: measured speed 0.4 s after the ramp ended.
        rest = [t for t in window if t > last + 400 * MS][:20]
        speed = np.linalg.norm(endpoint(rest[-1]) - endpoint(rest[0])) / ((rest[-1] - rest[0]) / S)
        assert speed < 0.1 * np.linalg.norm(v), f"still moving at {speed:.3f} m/s"
    # Nowhere did the command step: every change within a_max dt (ramps up and down).
    dv = np.linalg.norm(np.diff(v_cmd, axis=0), axis=1)
    assert dv.max() <= a_max * T / S + 1e-9


class _Log:
    """Stands in for a node's logger: keeps the lines by severity."""

    def __init__(self) -> None:
        self.lines: dict[str, list[str]] = {"info": [], "warning": []}

    def info(self, line: str) -> None:
        self.lines["info"].append(line)

    def warning(self, line: str) -> None:
        self.lines["warning"].append(line)


def test_a_fixed_cmd_vel_type_or_publishers_of_both_types_are_warned_about_once() -> None:
    with ros_session() as ros:
        fixed = PlannerNode(**ros.kwargs(cmd_vel_type="twist"))
        mixed = PlannerNode(**ros.kwargs(cmd_vel_type="auto"))
        # Another participant publishes TwistStamped, a third Twist, on cmd_vel.
        with ros_session(ros.domain_id) as a, ros_session(ros.domain_id) as b:
            a.probe("stamped").publisher(topics.CMD_VEL, TwistStamped)
            b.probe("plain").publisher(topics.CMD_VEL, Twist)
            name = topics.CMD_VEL.resolve()
            probe = ros.probe()
            probe.wait_until(lambda: probe.node.count_publishers(name) >= 2, 10.0,
                             "both cmd_vel publishers")
            logs = {}
            for key, node in (("fixed", fixed), ("mixed", mixed)):
                logs[key] = _Log()
                node.get_logger = lambda log=logs[key]: log  # type: ignore[method-assign]
                for _ in range(10):
                    node.check_cmd_vel_type()
        # Fixed to Twist: the TwistStamped publisher is named once, the type stays.
        assert fixed.cmd_vel_type == "twist" and len(logs["fixed"].lines["warning"]) == 1
        assert "twist_stamped" in logs["fixed"].lines["warning"][0]
        # Auto with both types at once: keeps its type, warns once, does not flip-flop.
        assert mixed.cmd_vel_type == "twist" and len(logs["mixed"].lines["warning"]) == 1
        assert logs["mixed"].lines["info"] == []
        fixed.destroy_node()
        mixed.destroy_node()


def test_a_stream_hold_longer_than_the_hold_is_refused_at_start_up() -> None:
    with ros_session() as ros:
        with pytest.raises(ParameterError) as err:
            PlannerNode(**ros.kwargs(teleop_timeout_s=0.3, teleop_stream_timeout_s=0.5))
        assert "teleop_stream_timeout_s" in str(err.value) and "0.5" in str(err.value)
