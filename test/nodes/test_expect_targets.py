"""expect_targets (docs/lockstep.md, "The target stream"): a lock-step planner that expects a
target generator waits for its schedule even before the generator is discovered, so a late
generator does not turn the first steps into idle ones. Ablation: without the parameter the
same late start gives idle first steps (the race the determinism test once hit in CI)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped

from hydroarm_msgs_py import topics
from test.nodes.harness import chain, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _first_commands(log_dir: Path, expect: bool) -> dict[int, np.ndarray]:
    """ee_velocity_cmd by stamp when the target generator starts 2 s (wall) after the plant."""
    sim = {"use_sim_time": True}
    log_dir.mkdir()
    with chain(log_dir) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        cmd = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
        procs.start("control_chain", {**sim, "planner:expect_targets": expect,
                                      "planner:target_wait_s": 5.0})
        probe.wait_for_publishers(cmd, 1, 30.0)  # the probe hears step 0's command
        procs.start("sim_plant", {**sim, "duration_s": 0.3, "wait_for_subscribers": 1})
        time.sleep(2.0)  # the plant runs (or waits for step 0) without any target publisher
        procs.start("target_generator", {**sim, "start_time_s": 0.0, "duration_s": 1.0})
        assert procs.wait("sim_plant", 60.0) == 0, procs.logs()
        probe.wait_until(lambda: len(probe.get(cmd)) >= 31, 10.0, "every step's command")
        out: dict[int, np.ndarray] = {}
        for m in probe.get(cmd):
            stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
            out[stamp] = np.array([m.twist.linear.x, m.twist.linear.y, m.twist.linear.z])
        return out


def test_a_late_target_generator_still_drives_the_first_step(tmp_path: Path) -> None:
    cmds = _first_commands(tmp_path / "expect", expect=True)
    assert sorted(cmds) == [k * 10_000_000 for k in range(31)]
    # eq 37 from step 0: the start pose is far from the circle, so the command is at the
    # planner's speed limit, never zero
    assert all(np.linalg.norm(v) > 0.01 for v in cmds.values())


def test_without_expect_targets_the_first_steps_go_by_idle(tmp_path: Path) -> None:
    """The ablation: the mechanism off, the same start leaves step 0 without its target."""
    cmds = _first_commands(tmp_path / "plain", expect=False)
    assert np.linalg.norm(cmds[0]) == 0.0
