"""Teleop through the installed executables as processes (sim_plant in lock-step at real time):
zero-stamp TwistStamped on cmd_vel, what `ros2 topic pub` and a stamped teleop send, moves the
arm; the stop is a ramp; a bad stamp is said once in the planner's log (issue 11 items 3-4).

Measured: the endpoint from forward kinematics (test/nodes/reference.py, eqs 1-3 written out) of
the recorded joint states.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import EndpointVelocity, JointSample, clock_from_msg, ns_to_stamp
from test.nodes.harness import chain, ros_session
from test.nodes.reference import dh_tool_position

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.flaky(reruns=1)]

S = 1_000_000_000
MS = 1_000_000
T = 10 * MS
V = np.array([0.0, -0.12, 0.12])  # [m/s] base frame
END = 6 * S


def _twist(v: np.ndarray, stamp: int = 0) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = ns_to_stamp(stamp)
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(x) for x in v)
    return msg


@pytest.mark.parametrize("graph", ["nodes", "control_chain"])
def test_zero_stamp_twist_stamped_on_cmd_vel_moves_the_arm_and_the_stop_is_ramped(
        arm: ArmModel, tmp_path: Path, graph: str) -> None:
    sim = {"use_sim_time": True}
    a_max = arm.config.planner.max_acceleration
    with chain(tmp_path) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        js = probe.subscribe(topics.JOINT_STATES, JointState)
        ee = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
        clock = probe.subscribe(topics.CLOCK, Clock)
        vel = probe.publisher(topics.CMD_VEL, TwistStamped)
        bad = probe.publisher(topics.CMD_TWIST, TwistStamped)
        if graph == "nodes":
            procs.start("planner", sim)
            procs.start("flow_optimizer", {**sim, "method": "pseudo_inverse"})
            procs.start("valve_controller", sim)
        else:  # the three in one process (its planner is the same node class)
            procs.start("control_chain", {**sim, "flow_optimizer:method": "pseudo_inverse"},
                        name="planner")
        procs.start("sim_plant", {**sim, "duration_s": END / S, "real_time_factor": 1.0,
                                  "wait_for_subscribers": 4 if graph == "nodes" else 2})

        def sim_now() -> int:
            msgs = probe.get(clock)
            return clock_from_msg(msgs[-1]) if msgs else -1

        try:
            # The planner's cmd_vel starts as Twist and follows this TwistStamped publisher.
            probe.wait_until(lambda: vel.get_subscription_count() >= 1, 30.0,
                             "the planner's cmd_vel subscription as TwistStamped")
            probe.wait_until(lambda: bad.get_subscription_count() >= 1, 30.0, "cmd_twist")
            probe.wait_until(lambda: sim_now() >= 1500 * MS, 60.0, "sim time")
            for _ in range(5):  # 1 ns: a real stamp, far in the past; rejected five times
                bad.publish(_twist(V, 1))
            start = sim_now()
            deadline = time.monotonic() + 60.0  # 1.5 s of sim time (behind wall time under load)
            while sim_now() < start + 1500 * MS and time.monotonic() < deadline:
                vel.publish(_twist(V))
                time.sleep(0.02)
            assert procs.wait("sim_plant", 60.0) == 0
        except AssertionError as err:
            raise AssertionError(f"{err}\n{procs.logs()}") from None
        assert procs.alive("planner"), procs.logs()
        states = {s.stamp_ns: s for s in (JointSample.from_msg(m, arm.joint_names)
                                          for m in probe.get(js))}
        commands = {c.stamp_ns: c for c in (EndpointVelocity.from_msg(m) for m in probe.get(ee))}
    log = procs.log("planner")
    # The five rejections are counted (/diagnostics) but said once, with the hint.
    said = [line for line in log.splitlines() if "rejected cmd_twist" in line]
    assert len(said) == 1 and "stamp 0 is accepted as now" in said[0], log[-2000:]

    grid = sorted(t for t in commands if t in states and t >= start)
    cmd = np.array([commands[t].linear for t in grid])
    moving = [t for t, c in zip(grid, cmd, strict=True) if np.any(c)]
    assert len(moving) > 100, f"only {len(moving)} steps with a teleop velocity\n{log[-2000:]}"

    def endpoint(t: int) -> np.ndarray:
        return dh_tool_position(arm.config, states[t].position)

    moved = endpoint(grid[-1]) - endpoint(grid[0])
    commanded = cmd.sum(axis=0) * (T / S)
    cosine = moved @ V / (np.linalg.norm(moved) * np.linalg.norm(V))
    assert cosine > 0.95, f"moved {moved} for {V}"
    assert 0.7 < np.linalg.norm(moved) / np.linalg.norm(commanded) < 1.3, (moved, commanded)
    # No step in the command; the stop falls by a_max dt per step to zero.
    assert np.linalg.norm(np.diff(cmd, axis=0), axis=1).max() <= a_max * T / S + 1e-9
    speed = np.linalg.norm(cmd, axis=1)
    last = grid.index(max(moving))
    ramp = speed[last - 40:last + 1]
    ramp = ramp[ramp < np.linalg.norm(V) - 1e-9]
    assert len(ramp) >= int(np.linalg.norm(V) / (a_max * T / S)) - 1
    np.testing.assert_allclose(np.diff(ramp), -a_max * T / S, atol=1e-9)
    # The arm comes to rest: measured over the last 0.3 s of the run.
    rest = [t for t in grid if t > END - 300 * MS]
    rest_speed = np.linalg.norm(endpoint(rest[-1]) - endpoint(rest[0])) / \
        ((rest[-1] - rest[0]) / S)
    assert rest_speed < 0.1 * np.linalg.norm(V), f"still moving at {rest_speed:.3f} m/s"
