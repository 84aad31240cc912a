"""After an unexpected callback exception (a bug) a node that commands valves puts them to null
at once and keeps them there, and /diagnostics says ERROR with the count (docs/nodes.md, "Bad
input and health"; hydroarm_control.nodes.common.callback_failed). Multi-process: the shipped
valve_controller and control_chain with one injected bug each (test/nodes/faulty.py), driven on
wall time by this test, which keeps sending inputs the PID answers with open valves."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState

from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    JointSample,
    JointSetpoint,
    health_values,
    stamp_to_ns,
)
from test.nodes.harness import quiet_domain_environment, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]

ROOT = Path(__file__).resolve().parents[2]
NAMES = tuple(f"joint{i}" for i in range(1, 8))
Q0 = np.radians([0.0, -30.0, 0.0, 60.0, 0.0, 0.0, 0.0])
FAIL_AT = 40  # the injected bug fires on this call of the callback


def _start(kind: str, log: Path, env: dict[str, str]) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", "test.nodes.faulty", kind, str(FAIL_AT), "--ros-args",
             "-p", "use_sim_time:=false"], cwd=ROOT, env=env, stdout=out,
            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)


@pytest.mark.parametrize("kind", ["valve_controller", "control_chain"])
def test_a_callback_exception_nulls_the_valves_for_good_and_reports_error(
        tmp_path: Path, kind: str) -> None:
    env = quiet_domain_environment()
    env["PYTHONPATH"] = str(ROOT)
    env["PYTHONUNBUFFERED"] = "1"
    log = tmp_path / f"{kind}.log"
    proc = _start(kind, log, env)
    try:
        with ros_session(int(env["ROS_DOMAIN_ID"])) as ros:
            probe = ros.probe()
            vc = probe.subscribe(topics.VALVE_COMMAND, JointState)
            diag = probe.subscribe(topics.DIAGNOSTICS, DiagnosticArray, prefix="")
            js = probe.publisher(topics.JOINT_STATES, JointState)
            sp = probe.publisher(topics.JOINT_SETPOINT, JointState)
            twist = probe.publisher(topics.CMD_TWIST, TwistStamped)
            probe.wait_for_subscribers(js.topic_name, 1, 30.0)
            clock = probe.node.get_clock()
            sent = 0
            end = time.monotonic() + 8.0 + FAIL_AT * 0.02
            while time.monotonic() < end:
                t = clock.now().nanoseconds
                if kind == "control_chain":  # teleop: the chain moves the arm itself
                    twist.publish(EndpointVelocity(t, np.array([0.05, 0.0, 0.0]),
                                                   "base_link").to_msg())
                js.publish(JointSample(t, NAMES, Q0, np.zeros(7)).to_msg())
                if kind == "valve_controller":  # a setpoint the PID answers with open valves
                    sp.publish(JointSetpoint(t, NAMES, Q0 + 0.1, np.zeros(7)).to_msg())
                sent += 1
                time.sleep(0.02)
            time.sleep(0.5)
            commands = sorted(probe.get(vc), key=lambda m: stamp_to_ns(m.header.stamp))
            statuses = [s for m in probe.get(diag) for s in m.status
                        if s.name == "hydroarm/valve_controller"]
            values = [health_values(m, "hydroarm/valve_controller") for m in probe.get(diag)]
    finally:
        proc.terminate()
        proc.wait(10.0)
    text = log.read_text(errors="replace")
    assert "injected bug" in text, text[-3000:]
    opened = [i for i, m in enumerate(commands) if np.any(np.array(m.effort))]
    assert opened, f"the PID never opened a valve\n{text[-3000:]}"
    last_open = opened[-1]
    after = commands[last_open + 1:]
    # Before the bug the PID commanded open valves; from it on, every command is null, and
    # commands keep coming (the inputs go on, the node keeps answering them with null).
    assert last_open < len(commands) - 20, (len(commands), last_open, text[-3000:])
    assert all(not np.any(np.array(m.effort)) for m in after)
    assert len(commands) > FAIL_AT  # answered before and after the bug
    # /diagnostics: ERROR with the count
    assert any(s.level == DiagnosticStatus.ERROR for s in statuses), statuses[-3:]
    counts = [int(v["callback_errors"]) for v in values if v and "callback_errors" in v]
    assert counts and counts[-1] == 1, values[-3:]

