"""Lock-step makes a run independent of CPU load: the same run twice, the second with the CPU
busy, gives bit-identical joint states at every step (docs/lockstep.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import JointSample
from test.nodes.harness import chain, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BURN = "import time\nend = time.time() + 60\nwhile time.time() < end:\n    pass\n"


def _run(arm: ArmModel, log_dir: Path, busy: bool) -> dict[int, JointSample]:
    sim = {"use_sim_time": True}
    hogs: list[subprocess.Popen[bytes]] = []
    log_dir.mkdir()
    try:
        if busy:  # two busy loops: both cores of the dev machine loaded
            hogs = [subprocess.Popen([sys.executable, "-c", BURN]) for _ in range(2)]
        with chain(log_dir) as procs, ros_session(procs.domain) as ros:
            probe = ros.probe()
            js = probe.subscribe(topics.JOINT_STATES, JointState)
            procs.start("target_generator", {**sim, "start_time_s": 0.3, "duration_s": 1.5,
                                             "wait_for_subscribers": 1})  # the planner
            # the composed chain (control_chain); test_control_chain.py shows the separate
            # node processes give the same bag
            procs.start("control_chain", {
                **sim, "planner:expect_targets": True,
                "flow_optimizer:method": "anti_saturation_flow_optimization",
                "flow_optimizer:q_max_lpm": 17.0, "flow_optimizer:q_f_lpm": 15.0})
            procs.start("sim_plant", {**sim, "duration_s": 2.0, "wait_for_subscribers": 2,
                                      "q_max_lpm": 17.0})
            assert procs.wait("sim_plant", 120.0) == 0, procs.logs()
            probe.wait_until(lambda: len(probe.get(js)) >= 201, 10.0, "every joint state")
            return {s.stamp_ns: s for s in (JointSample.from_msg(m, arm.joint_names)
                                            for m in probe.get(js))}
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def test_the_same_run_on_a_busy_cpu_gives_bit_identical_joint_states(
        arm: ArmModel, tmp_path: Path) -> None:
    quiet = _run(arm, tmp_path / "quiet", busy=False)
    busy = _run(arm, tmp_path / "busy", busy=True)
    assert sorted(quiet) == sorted(busy) == [k * 10_000_000 for k in range(201)]
    moved = np.linalg.norm(quiet[2_000_000_000].position - quiet[0].position)
    assert moved > 0.05  # the arm really went somewhere
    for t in quiet:
        np.testing.assert_array_equal(quiet[t].position, busy[t].position, err_msg=f"t={t}")
        np.testing.assert_array_equal(quiet[t].velocity, busy[t].velocity, err_msg=f"t={t}")
