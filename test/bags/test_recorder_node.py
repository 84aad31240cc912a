"""The bag_recorder node as a process: no message lost, clean SIGTERM, kill -9 + recover,
unwritable output. ROS traffic on loopback, on a domain of the test's own."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from hydroarm_control.bags.reader import Bag
from hydroarm_control.bags.recover import recover
from test.ros_env import fresh_domain_environment

rclpy = pytest.importorskip("rclpy")
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def _start_recorder(out: Path, env: dict[str, str], *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "hydroarm_control.nodes.bag_recorder", "--ros-args",
           "-p", f"output:={out}", "-p", "method:=flow_optimization",
           # ROS parameters are YAML: quote the JSON so it stays a string.
           "-p", "run_info:='{\"q_max_lpm\": 26.5}'", *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


class _Publishers:
    """A node in this process publishing on the recorder's domain."""

    def __init__(self, env: dict[str, str]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Int8

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("test_publisher", context=self.context)
        self.pubs = {
            "/hydroarm/joint_states": (self.node.create_publisher(
                JointState, "/hydroarm/joint_states", RELIABLE), JointState),
            "/hydroarm/flow_estimate": (self.node.create_publisher(
                DiagnosticArray, "/hydroarm/flow_estimate", RELIABLE), DiagnosticArray),
            "/hydroarm/status": (self.node.create_publisher(Int8, "/hydroarm/status", RELIABLE),
                                 Int8),
        }
        self.extra = self.node.create_publisher(Int8, "/hydroarm/not_in_contract", RELIABLE)
        # A second, silent publisher on status with other QoS: metadata.yaml lists one
        # offered profile per publisher, as rosbag2 does.
        self.second = self.node.create_publisher(Int8, "/hydroarm/status", QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=7, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def wait_matched(self, timeout: float = 20.0) -> None:
        end = time.monotonic() + timeout
        pubs = [p for p, _ in self.pubs.values()] + [self.extra]
        while time.monotonic() < end:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return
            time.sleep(0.05)
        raise AssertionError("recorder never subscribed")

    def publish_step(self, i: int) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        js = self.pubs["/hydroarm/joint_states"][1]()
        js.header.stamp.sec, js.header.stamp.nanosec = divmod(i * 10_000_000, 10**9)
        js.name = [f"joint{k}" for k in range(1, 8)]
        js.position = [float(i)] * 7
        js.velocity = [0.0] * 7
        self.pubs["/hydroarm/joint_states"][0].publish(js)
        fe = self.pubs["/hydroarm/flow_estimate"][1]()
        fe.status = [DiagnosticStatus(name="flow_optimizer",
                                      values=[KeyValue(key="step", value=str(i))])]
        self.pubs["/hydroarm/flow_estimate"][0].publish(fe)
        st = self.pubs["/hydroarm/status"][1]()
        st.data = i % 100
        self.pubs["/hydroarm/status"][0].publish(st)
        self.extra.publish(st)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def test_every_message_is_recorded_and_sigterm_closes_the_bag(tmp_path):
    env = fresh_domain_environment()
    out = tmp_path / "run"
    proc = _start_recorder(out, env, "-p", "discovery_period_s:=0.2")
    pubs = _Publishers(env)
    try:
        pubs.wait_matched()
        n = 1500
        for i in range(n):  # about 1500 messages/s: a run at 5x real time
            pubs.publish_step(i)
            time.sleep(0.002)
        time.sleep(1.5)  # reliable delivery of the tail
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    finally:
        pubs.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    with Bag(out) as bag:  # opens without recover: summary and metadata written on SIGTERM
        counts = {t: s.count for t, s in bag.topics.items()}
        assert counts["/hydroarm/joint_states"] == n
        assert counts["/hydroarm/flow_estimate"] == n
        assert counts["/hydroarm/status"] == n
        assert counts["/hydroarm/not_in_contract"] == n  # found by discovery, before the first
        js = bag.joint_series("/hydroarm/joint_states")
        np.testing.assert_array_equal(js.position[:, 0], np.arange(n))
        steps = bag.diagnostic_series("/hydroarm/flow_estimate").floats("step")
        np.testing.assert_array_equal(steps, np.arange(n))
        assert bag.run_info == {"method": "flow_optimization", "q_max_lpm": 26.5,
                                "prefix": "/hydroarm"}
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    offered = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
               for t in meta["topics_with_message_count"]}
    # (The middleware's discovery does not carry history and depth: rosbag2 records the same.)
    assert sorted(q["durability"] for q in offered["/hydroarm/status"]) == \
        ["transient_local", "volatile"]
    assert [q["reliability"] for q in offered["/hydroarm/joint_states"]] == ["reliable"]
    assert offered["/hydroarm/joint_states"][0]["deadline"]["sec"] > 0  # infinite, as offered


def test_kill_9_loses_at_most_the_last_second(tmp_path):
    env = fresh_domain_environment()
    out = tmp_path / "run"
    proc = _start_recorder(out, env)
    pubs = _Publishers(env)
    sent_at: list[float] = []
    try:
        pubs.wait_matched()
        for i in range(400):  # about 4 s of publishing at 100 Hz
            pubs.publish_step(i)
            sent_at.append(time.monotonic())
            time.sleep(0.01)
        killed = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        pubs.close()
    older = sum(1 for t in sent_at if t < killed - 1.0)
    report = recover(out)
    assert not report.was_complete
    with Bag(out) as bag:
        js = bag.joint_series("/hydroarm/joint_states")
        got = js.position[:, 0]
        assert len(got) >= older, (len(got), older)
        np.testing.assert_array_equal(got, np.arange(len(got)))  # a prefix, nothing skipped
        assert bag.run_info["method"] == "flow_optimization"


def test_unwritable_output_is_a_clear_fatal_error(tmp_path):
    (tmp_path / "file").write_text("not a directory")
    env = fresh_domain_environment()
    proc = _start_recorder(tmp_path / "file" / "bag", env)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "cannot create bag directory" in err and "Not a directory" in err


def test_sigint_while_messages_stream_in_leaves_a_bag_that_reads_to_the_end(tmp_path):
    """The experiments stop the recorder with SIGINT while messages may still arrive. A signal
    must not interrupt the MCAP writer inside a record (a KeyboardInterrupt there left a bag
    whose summary is fine but whose last chunk is cut: 'damaged data' on reading)."""
    env = fresh_domain_environment()
    out = tmp_path / "run"
    proc = _start_recorder(out, env)
    pubs = _Publishers(env)
    try:
        pubs.wait_matched()
        for i in range(3000):  # ~1 s of a fast run, SIGINT in the middle of the stream
            pubs.publish_step(i)
            if i == 1500:
                proc.send_signal(signal.SIGINT)
            time.sleep(0.0003)
        _, err = proc.communicate(timeout=30)
    finally:
        pubs.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    with Bag(out) as bag:
        summary = sum(t.count for t in bag.topics.values())
        read = sum(1 for _ in bag.raw_messages())  # every chunk decodes to its end
    assert read == summary > 0
