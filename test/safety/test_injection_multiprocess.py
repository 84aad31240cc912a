"""Plausible-but-wrong messages injected into the running process chain (issue 12, items 1, 2, 4).

The installed planner, flow_optimizer, valve_controller and sim_plant run as processes in
lock-step at real time, the arm holding still (no target, no teleop). Three injections, each
stamped for the next step (or later) so today's newest-wins pairing would take them:

1. thirty joint_setpoints of 10 rad (the issue: valves to 1.0, 10.5 deg of motion),
2. thirty joint_states with 1e300 rad positions (the issue: valves to 1.0, 12.8 deg),
3. one joint state copied from the plant, stamped +0.4 s (the issue: the loop stalled > 40 s).

Each must give no valve opening and no arm motion beyond the drift of an equal window without
injection (+ 0.1 deg), be counted on /diagnostics and logged once; the loop must not lose a
step (every step answered by a valve command, no step timeout at the plant: recovery after the
single early message in zero control periods).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    JointSample,
    JointSetpoint,
    clock_from_msg,
    health_values,
)
from test.nodes.harness import chain, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.flaky(reruns=1)]

S = 1_000_000_000
MS = 1_000_000
T = 10 * MS
END = 8 * S
N = 30
# Phases [ns of sim time]: a quiet window, then one window per injection, as long as the quiet one
QUIET = (1500 * MS, 2700 * MS)
SETPOINTS = (2700 * MS, 3900 * MS)
STATES = (3900 * MS, 5100 * MS)
EARLY = (5100 * MS, 6300 * MS)


def _last(probe, name: str, node: str) -> dict[str, str]:
    for msg in reversed(probe.get(name)):
        values = health_values(msg, f"hydroarm/{node}")  # status name: the full node name
        if values is not None:
            return values
    raise AssertionError(f"no /diagnostics from {node}")


def test_injected_setpoints_states_and_an_early_stamp_neither_move_the_arm_nor_stall_the_loop(
        arm: ArmModel, tmp_path: Path) -> None:
    sim = {"use_sim_time": True}
    names = arm.joint_names
    with chain(tmp_path) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        js = probe.subscribe(topics.JOINT_STATES, JointState)
        vc = probe.subscribe(topics.VALVE_COMMAND, JointState)
        clock = probe.subscribe(topics.CLOCK, Clock)
        diag = probe.subscribe(topics.DIAGNOSTICS, DiagnosticArray)
        inject = ros.probe("injector")
        sp_pub = inject.publisher(topics.JOINT_SETPOINT, JointState)
        js_pub = inject.publisher(topics.JOINT_STATES, JointState)
        procs.start("planner", sim)
        procs.start("flow_optimizer", sim)
        procs.start("valve_controller", sim)
        procs.start("sim_plant", {**sim, "duration_s": END / S, "wait_for_subscribers": 4,
                                  "real_time_factor": 1.0})

        def sim_now() -> int:
            msgs = probe.get(clock)
            return clock_from_msg(msgs[-1]) if msgs else -1

        def wait_sim(t: int) -> None:
            probe.wait_until(lambda: sim_now() >= t, 60.0, f"sim time {t / S} s")

        try:
            wait_sim(SETPOINTS[0])
            for _ in range(N):
                sp = JointSetpoint(sim_now() + T, names, np.full(7, 10.0), np.zeros(7))
                sp_pub.publish(sp.to_msg())
                time.sleep(0.01)
            wait_sim(STATES[0])
            for _ in range(N):
                bad = JointSample(sim_now() + T, names, np.full(7, 1e300), np.zeros(7))
                js_pub.publish(bad.to_msg())
                time.sleep(0.01)
            wait_sim(EARLY[0])
            real = JointSample.from_msg(probe.get(js)[-1], names)  # the plant's newest state
            early_stamp = real.stamp_ns + 400 * MS
            js_pub.publish(replace(real, stamp_ns=early_stamp).to_msg())
            assert procs.wait("sim_plant", 60.0) == 0
            time.sleep(1.5)  # the last /diagnostics of every node
        except AssertionError as err:
            raise AssertionError(f"{err}\n{procs.logs()}") from None
        states: dict[int, np.ndarray] = {}
        for m in probe.get(js):
            s = JointSample.from_msg(m, names)
            if np.all(np.abs(s.position) < 1e3):
                states[s.stamp_ns] = s.position  # the plant's copy of a stamp comes last
        commands: dict[int, np.ndarray] = {}
        for m in probe.get(vc):
            stamp = m.header.stamp.sec * S + m.header.stamp.nanosec
            commands.setdefault(stamp, np.array(m.effort))
        plant = _last(probe, diag, "sim_plant")
        ctrl = _last(probe, diag, "valve_controller")
        others = {n: _last(probe, diag, n) for n in ("planner", "flow_optimizer")}
        logs = {n: procs.log(n) for n in ("valve_controller", "planner", "flow_optimizer")}

    grid = [k * T for k in range(END // T + 1)]
    assert sorted(states) == grid
    # No step lost: every step was answered by the chain, none by the plant's timeout rule.
    assert [t for t in grid[:-1] if t not in commands] == [], "steps without a valve command"
    assert int(plant["timeouts"]) == 0, plant

    def window(span: tuple[int, int]) -> list[int]:
        return [t for t in grid if span[0] <= t < span[1]]

    def motion(span: tuple[int, int]) -> float:
        ts = window(span)
        q = np.array([states[t] for t in ts])
        return float(np.degrees(np.max(np.abs(q - q[0]))))

    def opening(span: tuple[int, int]) -> float:
        return float(max(np.max(np.abs(commands[t])) for t in window(span) if t in commands))

    drift, quiet_u = motion(QUIET), opening(QUIET)
    print(f"quiet window: motion {drift:.4f} deg, max |u| {quiet_u:.4f}; " + "; ".join(
        f"{name}: motion {motion(span):.4f} deg, max |u| {opening(span):.4f}"
        for name, span in (("setpoints", SETPOINTS), ("states", STATES), ("early", EARLY))))
    for span in (SETPOINTS, STATES, EARLY):
        assert motion(span) <= drift + 0.1, (span, motion(span), drift)
        assert opening(span) <= quiet_u + 0.01, (span, opening(span), quiet_u)
    assert early_stamp in states  # a real step's stamp, 0.4 s ahead when it was sent

    # Counted, by reason, where each was caught; logged once.
    assert int(ctrl["rejected/joint_setpoint/setpoint_position"]) == N, ctrl
    for node, values in (("valve_controller", ctrl), *others.items()):
        assert int(values["rejected/joint_states/state_position"]) == N, (node, values)
        assert int(values["rejected/joint_states/stamp_future"]) == 1, (node, values)
        assert logs[node].count("(state_position)") == 1, (node, logs[node][-2000:])
    assert logs["valve_controller"].count("(setpoint_position)") == 1
    assert logs["valve_controller"].count("(stamp_future)") == 1
    assert math.isfinite(drift)
