"""`hydroarm-bag replay` republishes every message with the recorded timing (and /clock)."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from hydroarm_control.bags.reader import Bag
from hydroarm_control.bags.replay import schedule
from test.bags import synthetic as syn
from test.ros_env import fresh_domain_environment

rclpy = pytest.importorskip("rclpy")


def test_schedule_divides_recorded_time_by_the_rate(tmp_path):
    t = np.arange(0, 1, 0.1)
    bag = syn.write_run(tmp_path / "b", syn.still_run(t))
    with Bag(bag) as b:
        due = [i.due for i in schedule(b, ["/hydroarm/joint_states"], rate=4.0)]
    np.testing.assert_allclose(due, t / 4.0, atol=1e-9)


def test_replay_republishes_every_message_on_time(tmp_path):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    t = np.arange(0, 2, 0.01)  # 200 messages over 1.99 s
    bag = syn.write_run(tmp_path / "b", syn.still_run(t))
    env = fresh_domain_environment()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("replay_listener", context=ctx)
    got: list[tuple[float, float]] = []
    clocks: list[int] = []
    node.create_subscription(JointState, "/hydroarm/joint_states",
                             lambda m: got.append((time.monotonic(), m.position[0])),
                             QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    node.create_subscription(
        Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 1000)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    proc = subprocess.Popen(
        [sys.executable, "-m", "hydroarm_control.bags", "replay", str(bag), "--rate", "2",
         "--clock", "--wait-for-subscribers", "10"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 40
        while proc.poll() is None and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.02)
        for _ in range(50):
            executor.spin_once(timeout_sec=0.02)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert proc.returncode == 0, err
    assert "published 200 messages" in out
    assert len(got) == 200
    span = got[-1][0] - got[0][0]
    assert 0.8 < span < 1.6  # 1.99 s of recorded time at rate 2 is about 1 s
    assert len(clocks) >= 190 and clocks == sorted(clocks)
