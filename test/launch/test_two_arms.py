"""Two whole simulated arms, /arm1 and /arm2, on one ROS_DOMAIN_ID, each started the way a
user would: `hydroarm-launch sim.launch.xml namespace:=/armN clock:=/armN/clock` (the shipped
file). Each sim_plant steps its own chain in lock-step on its own clock. Checked from outside:

- each arm's joint_states come on its own 10 ms grid, one per step (two plants on one topic,
  or two clocks in one chain, would break the grid);
- each arm's flow_estimate names the method its launch asked for;
- pausing /arm2 (its pause service) holds arm 2 while arm 1 keeps moving;
- the graph: one publisher per arm's clock and valve_command, none on a global /clock;
- SIGINT to both launchers: every process ends with 0 and no traceback.
"""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import FlowEstimate, JointSample
from test.nodes.harness import BIN, quiet_domain_environment, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]
NAMES = [f"joint{i}" for i in range(1, 8)]
T_NS = 10_000_000
METHODS = {"/arm1": "flow_optimization", "/arm2": "pseudo_inverse"}
BAD = ("Traceback", "FATAL", "context is invalid")


def _travel(samples: list[JointSample]) -> float:
    """Summed joint-space path length [rad] over the samples."""
    q = np.array([s.position for s in samples])
    return float(np.abs(np.diff(q, axis=0)).sum()) if len(q) > 1 else 0.0


def test_two_arms_on_one_domain_move_on_their_own(tmp_path: Path) -> None:
    env = quiet_domain_environment()
    env["PYTHONUNBUFFERED"] = "1"
    launchers: dict[str, subprocess.Popen[bytes]] = {}
    logs = {ns: tmp_path / f"{ns.strip('/')}.log" for ns in METHODS}
    try:
        for ns, method in METHODS.items():
            with open(logs[ns], "wb") as log:
                launchers[ns] = subprocess.Popen(
                    [str(BIN / "hydroarm-launch"), "sim.launch.xml", f"namespace:={ns}",
                     f"clock:={ns}/clock", f"method:={method}", "real_time_factor:=1.0"],
                    env=env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                    start_new_session=True)

        def text() -> str:
            return "\n".join(f"--- {ns} ---\n{p.read_text(errors='replace')[-4000:]}"
                             for ns, p in logs.items())

        with ros_session(int(env["ROS_DOMAIN_ID"])) as session:
            probe = session.probe()
            js = {ns: probe.subscribe(topics.JOINT_STATES, JointState, prefix=ns)
                  for ns in METHODS}
            fe = {ns: probe.subscribe(topics.FLOW_ESTIMATE, DiagnosticArray, prefix=ns)
                  for ns in METHODS}

            def samples(ns: str) -> list[JointSample]:
                return [JointSample.from_msg(m, NAMES) for m in probe.get(js[ns])]

            probe.wait_until(lambda: all(len(samples(ns)) > 300 for ns in METHODS), 180.0,
                             f"both arms stepping\n{text()}")
            node = probe.node
            for ns in METHODS:
                assert node.count_publishers(f"{ns}/clock") == 1, ns
                assert node.count_publishers(f"{ns}/valve_command") == 1, ns
                assert node.count_publishers(f"{ns}/joint_states") == 1, ns
            assert node.count_publishers("/clock") == 0
            assert node.count_publishers("/hydroarm/joint_states") == 0

            pause = node.create_client(SetBool, "/arm2/pause")
            assert pause.wait_for_service(timeout_sec=20.0)
            future = pause.call_async(SetBool.Request(data=True))
            probe.wait_until(future.done, 20.0, "the /arm2/pause service")
            assert future.result().success
            time.sleep(1.0)  # the hold settles
            n1, n2 = len(samples("/arm1")), len(samples("/arm2"))
            probe.wait_until(lambda: len(samples("/arm1")) > n1 + 150
                             and len(samples("/arm2")) > n2 + 150, 60.0,
                             f"both arms stepping after the pause\n{text()}")
            moving, held = samples("/arm1")[n1:], samples("/arm2")[n2:]
            estimates = {ns: [FlowEstimate.from_msg(m, NAMES) for m in probe.get(fe[ns])]
                         for ns in METHODS}
        for p in launchers.values():
            p.send_signal(signal.SIGINT)
        codes = {ns: p.wait(60.0) for ns, p in launchers.items()}
    finally:
        for p in launchers.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(20.0)
                except subprocess.TimeoutExpired:
                    p.kill()
    report = text()
    # each arm on its own grid, one state per step (re-sent steps repeat the same stamp)
    for ns, run in (("/arm1", moving), ("/arm2", held)):
        stamps = np.unique([s.stamp_ns for s in run])
        assert np.all(np.diff(stamps) == T_NS), (ns, np.diff(stamps)[:20])
    # flow_estimate says each arm's own method, never the other's
    for ns, method in METHODS.items():
        assert estimates[ns] and {e.method for e in estimates[ns]} == {method}, ns
    # arm 1 goes round its circle; arm 2, paused, holds
    assert _travel(moving) > 0.05, _travel(moving)
    assert _travel(held) < 0.1 * _travel(moving), (_travel(held), _travel(moving))
    assert codes == dict.fromkeys(METHODS, 0), f"{codes}\n{report}"
    assert not any(b in report for b in BAD), report
