"""The installed executables as processes (the chain composed: control_chain), closed through
sim_plant on sim time.

One run on a fresh loopback domain: teleop first (a TwistStamped stream moves the endpoint in
the commanded direction; when it stops the arm stops within the timeout), then the eq 36 circle
from t = 3 s tracked by eq 37 within a stated bound, and at t = 6.5 s `method` is switched at
run time through the parameter service, which changes the flow estimate.

Tracking bound: after 2 s of settling the endpoint stays within 60 mm of the ideal eq 37 path
(the first-order response x' = k_v (x_t - x) integrated here from the measured start) and within
12 mm on average: what the hydraulic chain (PID, valves, cylinders, dynamics) adds to what the
kinematic planner asks for. Measured: mean 6 mm, max 40 mm at t = 8.7 s, where joint 5 nears its
-40 deg limit under flow_optimization and joint 4 suddenly takes over (the local error the paper
describes at the end of Section 4.2).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, TwistStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel, load_config
from hydroarm_control.resolution import resolve
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    FlowEstimate,
    JointSample,
    TargetPoint,
    clock_from_msg,
)
from test.nodes.harness import chain, ros_session
from test.nodes.reference import dh_tool_position

# Five processes paced at real time (teleop is stamped from this test's view of sim time): one
# rerun absorbs a scheduling stall, a genuine failure fails twice (pytest-rerunfailures).
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.flaky(reruns=1)]

S = 1_000_000_000
MS = 1_000_000
T = 10 * MS
TELEOP = np.array([0.0, 0.08, 0.05])  # [m/s] base frame
TELEOP_FROM, TELEOP_TO = 300 * MS, 1300 * MS
CIRCLE_START = 3 * S
SWITCH_AT = 6500 * MS
END = 9800 * MS
TRACKING_BOUND = 0.060  # [m] largest deviation
TRACKING_MEAN = 0.012  # [m] mean deviation
# This test's twists are a 100 Hz stream: the planner's hold is set to 200 ms for the first twist
# too (its default of 0.75 s is for a keyboard), so a scheduling gap cannot stretch the stop.
TELEOP_TIMEOUT = 200 * MS
# then the ramp to zero at planner.max_acceleration_m_s2
TELEOP_RAMP = int(np.linalg.norm(TELEOP) / load_config().planner.max_acceleration * S)


def test_the_process_chain_follows_teleop_tracks_the_circle_and_switches_method(
        arm: ArmModel, tmp_path: Path) -> None:
    sim = {"use_sim_time": True}
    with chain(tmp_path) as procs, ros_session(procs.domain) as ros:
        probe = ros.probe()
        js = probe.subscribe(topics.JOINT_STATES, JointState)
        ee = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
        fe = probe.subscribe(topics.FLOW_ESTIMATE, DiagnosticArray)
        tp = probe.subscribe(topics.TARGET_POINT, PointStamped)
        clock = probe.subscribe(topics.CLOCK, Clock)
        twist = probe.publisher(topics.CMD_TWIST, TwistStamped)
        procs.start("target_generator", {**sim, "start_time_s": CIRCLE_START / S})
        # The composed chain: planner, flow_optimizer and valve_controller in one process.
        procs.start("control_chain", {**sim, "flow_optimizer:method": "pseudo_inverse",
                                      "planner:teleop_timeout_s": TELEOP_TIMEOUT / S})
        # The chain and this probe: the plant holds step 0 until both listen.
        # Paced at real time so this probe's view of sim time (its twist stamps) keeps up.
        procs.start("sim_plant", {**sim, "duration_s": END / S, "wait_for_subscribers": 2,
                                  "real_time_factor": 1.0})

        def sim_now() -> int:
            msgs = probe.get(clock)
            return clock_from_msg(msgs[-1]) if msgs else -1

        try:
            probe.wait_until(lambda: twist.get_subscription_count() >= 1, 30.0, "the planner")
            probe.wait_until(lambda: sim_now() >= TELEOP_FROM, 60.0, "sim time to start")
            last_twist = 0
            while (now := sim_now()) < TELEOP_TO:
                cmd = EndpointVelocity(now, TELEOP)
                twist.publish(cmd.to_msg())
                last_twist = now
                time.sleep(0.01)
            params = AsyncParameterClient(probe.node, "/hydroarm/flow_optimizer")
            assert params.wait_for_services(timeout_sec=10.0)
            probe.wait_until(lambda: sim_now() >= SWITCH_AT, 60.0, "sim time of the switch")
            future = params.set_parameters([Parameter("method", value="flow_optimization")])
            probe.wait_until(future.done, 10.0, "the parameter service")
            assert future.result().results[0].successful
            switched_at = sim_now()
            assert procs.wait("sim_plant", 90.0) == 0
            time.sleep(0.3)
        except AssertionError as err:
            raise AssertionError(f"{err}\n{procs.logs()}") from None
        for name in ("target_generator", "control_chain"):
            assert procs.alive(name), procs.logs()
        names = arm.joint_names
        states = {s.stamp_ns: s for s in (JointSample.from_msg(m, names) for m in probe.get(js))}
        commands = {c.stamp_ns: c for c in (EndpointVelocity.from_msg(m) for m in probe.get(ee))}
        targets = {p.stamp_ns: p for p in (TargetPoint.from_msg(m) for m in probe.get(tp))}
        estimates = {e.stamp_ns: e for e in (FlowEstimate.from_msg(m, names)
                                             for m in probe.get(fe))}
    cfg = arm.config

    def endpoint(t: int) -> np.ndarray:
        return dh_tool_position(cfg, states[t].position)

    # Every step of the run is there, once, on the 10 ms grid.
    assert sorted(states) == [k * T for k in range(END // T + 1)]

    # ---- teleop: moves in the commanded direction, then stops within the timeout ------------
    moved = endpoint(TELEOP_TO) - endpoint(TELEOP_FROM + 100 * MS)
    cosine = moved @ TELEOP / (np.linalg.norm(moved) * np.linalg.norm(TELEOP))
    teleop_steps = sum(1 for t in commands
                       if TELEOP_FROM <= t < TELEOP_TO and np.any(commands[t].linear))
    assert cosine > 0.95, (f"moved {moved} for a command {TELEOP}; planner steps with a "
                           f"teleop velocity in the window: {teleop_steps}")
    expected = np.linalg.norm(TELEOP) * (TELEOP_TO - TELEOP_FROM - 100 * MS) / S
    assert 0.6 * expected < np.linalg.norm(moved) < 1.3 * expected
    moving = [t for t in commands if t < CIRCLE_START and np.any(commands[t].linear)]
    after = [t for t in commands
             if t > last_twist + TELEOP_TIMEOUT + TELEOP_RAMP + 5 * T and t < CIRCLE_START]
    assert after and all(not np.any(commands[t].linear) for t in after), \
        f"last twist stamped {last_twist}, last non-zero command {max(moving)}"
    # Stopped: from half a second after the timeout the endpoint stays within 30 mm of where it
    # stopped, against 94 mm/s (110 mm over that time) had it kept going. Not tighter: at rest
    # the valve PID limit-cycles joint 2 by about +-0.3 deg (+-9 mm at the endpoint, period
    # about 1.3 s) through its integrator and the cylinders' Coulomb friction; the same happens
    # with the PID and the plant alone, without ROS.
    settle = last_twist + TELEOP_TIMEOUT + 500 * MS
    rest = endpoint(settle)
    wander = max(float(np.linalg.norm(endpoint(t) - rest))
                 for t in range(settle, CIRCLE_START, T))
    assert wander < 0.030, f"the arm moved {wander:.4f} m after teleop stopped"

    # ---- the circle: within the bound of the ideal eq 37 path after settling ----------------
    k_v, vmax = cfg.planner.k_v, cfg.planner.max_speed
    x = endpoint(CIRCLE_START)
    errors = []
    for t in range(CIRCLE_START, END, T):
        v = k_v * (targets[t].position - x)
        speed = float(np.linalg.norm(v))
        x = x + (v if speed <= vmax else v * vmax / speed) * (T / S)
        if t + T >= CIRCLE_START + 2 * S:
            errors.append(float(np.linalg.norm(endpoint(t + T) - x)))
    stats = f"max {max(errors):.4f} m, mean {np.mean(errors):.4f} m"
    assert max(errors) < TRACKING_BOUND and np.mean(errors) < TRACKING_MEAN, stats
    # (and the target really is the eq 36 circle, published for every step from the start)
    assert min(targets) == CIRCLE_START and len(targets) == (END - CIRCLE_START) // T + 1

    # ---- the method switch changes the flow estimate ----------------------------------------
    before = [t for t in estimates if CIRCLE_START + S < t < SWITCH_AT - 100 * MS]
    later = [t for t in estimates if t > switched_at + 200 * MS]
    assert before and later
    assert {estimates[t].method for t in before} == {"pseudo_inverse"}
    assert {estimates[t].method for t in later} == {"flow_optimization"}
    # Each reported demand is the new method's at that step's state and command (and the old
    # method's before the switch), and those are different numbers from what the old method
    # would have reported on the same states (eq 34 versus eq 14). Per state eq 34 is not always
    # lower (its joint-limit term can add flow); the run-level saving is issue 6's business.
    for t in before[::25]:
        pi = resolve(arm, states[t].position, commands[t].linear, "pseudo_inverse")
        assert estimates[t].demand_flow_before == pytest.approx(pi.demand_flow_before, rel=1e-9)
    saved = []
    for t in later[::10]:
        q, xdot = states[t].position, commands[t].linear
        fo = resolve(arm, q, xdot, "flow_optimization")
        pi = resolve(arm, q, xdot, "pseudo_inverse")
        assert estimates[t].demand_flow_before == pytest.approx(fo.demand_flow_before, rel=1e-9)
        saved.append(abs(1.0 - fo.demand_flow_before / pi.demand_flow_before))
    assert np.mean(saved) > 0.01, f"the methods differ by only {np.mean(saved):.2%} on average"
