"""Valve pace and teleop pump pace (chain/pace.py, issue 11): time scaling to a valve at full
opening, and to the pump's flow under teleop."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.chain.pace import (
    PaceSettings,
    TeleopSpan,
    ValvePace,
    paced_factor,
    pump_factor,
)
from hydroarm_control.model import ArmModel
from hydroarm_control.valve_control import JointPid
from test.model.test_cylinders import flow_by_hand
from test.nodes.reference import fd_jacobian


def test_the_paced_factor_keeps_every_joint_within_its_acceleration_box() -> None:
    rng = np.random.default_rng(11)
    for _ in range(500):
        previous = rng.normal(0.0, 0.5, 7)
        step = rng.uniform(0.01, 0.1, 7)
        qdot = previous + rng.uniform(-1.0, 1.0, 7) * step  # within the box (the resolution's)
        pace = float(rng.uniform(0.0, 1.0))
        k = paced_factor(qdot, previous, pace, step)
        assert pace <= k <= 1.0
        assert np.all(np.abs(k * qdot - previous) <= step + 1e-12)
        # the least such factor: a smaller one leaves the box (unless the pace itself binds)
        if k > pace + 1e-9:
            assert np.any(np.abs((k - 1e-6) * qdot - previous) > step)


def test_the_pace_follows_a_saturated_valve_and_recovers_without_one(arm: ArmModel) -> None:
    pid = JointPid.from_config(arm.config, arm)
    pace = ValvePace(pid, PaceSettings(recovery=0.05, pump_hold_steps=3))
    q = np.array(arm.config.planner.start_joints)
    qdot_set = np.zeros(7)
    qdot_set[3] = -1.0  # joint 4 at -57 deg/s
    behind = q + np.sign(qdot_set) * np.radians(3.0)  # its setpoint 3 deg ahead: full valve
    # the controller's law, written out: P on 3 deg alone is 0.66 of full opening, plus the
    # eq 19 feed-forward of -57 deg/s
    u4 = pid.params.kp[3] * np.radians(-3.0) + pid.feedforward(behind, qdot_set)[3]
    assert u4 <= -1.0
    pace.after_step(behind, qdot_set, q, qdot_set)
    measured = 0.8 * qdot_set  # the joint achieved 80 % of its command
    assert pace.update(measured, pump_short=False) == 0.8
    pace.after_step(behind, 0.8 * qdot_set, q, 0.8 * qdot_set)
    assert pace.update(0.8 * qdot_set, pump_short=False) == 0.8  # keeps the pace it gets
    pace.after_step(q, 0.8 * qdot_set, q, 0.8 * qdot_set)  # caught up: no valve saturated
    assert pace.update(0.8 * qdot_set, pump_short=False) == pytest.approx(0.85)
    # the pump short (the method's demand above Q_max): no pace for pump_hold_steps steps
    pace.reset()
    for _ in range(3):
        pace.after_step(behind, qdot_set, q, qdot_set)
        assert pace.update(measured, pump_short=_ == 0) == 1.0
    pace.after_step(behind, qdot_set, q, qdot_set)
    assert pace.update(measured, pump_short=False) == 0.8


def test_the_pump_factor_is_eq_20_and_keeps_the_demand_within_q_f(arm: ArmModel) -> None:
    """Eqs 19-24 written out (Table 2 by hand, test/model/test_cylinders.py): k = min(1, Q_f /
    Q_n); the scaled velocities ask for Q_f + Q_l exactly when k < 1 (eq 23), and the endpoint
    velocity keeps its direction (eq 24, J from finite differences of the DH product)."""
    h = arm.config.hydraulics
    rng = np.random.default_rng(20)
    scaled = 0
    for _ in range(200):
        q = arm.random_configuration(rng, margin=0.2)
        qdot = rng.normal(0.0, 0.6, 7)  # up to several times the pump
        q_n = sum(flow_by_hand(i, q[i], qdot[i]) for i in range(7))
        k = pump_factor(arm.joint_flows(q, qdot), h.q_f)
        assert k == pytest.approx(min(1.0, h.q_f / q_n), rel=1e-12)
        after = sum(flow_by_hand(i, q[i], k * qdot[i]) for i in range(7)) + h.q_leak
        assert after <= h.q_f + h.q_leak + 1e-15
        if k < 1.0:
            scaled += 1
            assert after == pytest.approx(h.q_f + h.q_leak, rel=1e-12)
            j = fd_jacobian(arm.config, q)
            np.testing.assert_allclose(j @ (k * qdot), k * (j @ qdot), rtol=1e-12, atol=1e-15)
    assert 50 < scaled < 200  # both cases met


def test_the_teleop_span_lasts_until_the_ramp_after_teleop_ends() -> None:
    span = TeleopSpan()
    steps = [("target", False, False), ("target", True, False),  # a resume ramp: no teleop
             ("teleop", True, True), ("teleop", True, True),
             ("idle", True, True), ("target", True, True),  # the ramp out / blend back
             ("target", False, False), ("target", True, False)]
    for source, ramping, want in steps:
        assert span.update(source, ramping) is want, (source, ramping)


def _teleop_segment(arm: ArmModel, direction, *, teleop: bool, pump_pace: bool = True):
    """300 steps of a 0.5 m/s teleop segment through the optimizer core (pseudo_inverse /
    flow_optimization), the arm following its setpoint exactly (a kinematic loop); yields each
    step's (joint position the step was solved at, setpoint velocity, resolution)."""
    import math

    from hydroarm_control.chain.optimizer_core import OptimizerCore, OptimizerSettings
    from hydroarm_control.chain.stamps import StampPolicy
    from hydroarm_control.resolution import ResolutionParams
    from hydroarm_msgs_py.convert import EndpointVelocity, JointSample

    ms, step = 1_000_000, 10_000_000
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    for method in ("pseudo_inverse", "flow_optimization"):
        core = OptimizerCore(arm, method, ResolutionParams.from_config(arm.config),
                             OptimizerSettings(
            period=0.01, resync_threshold=math.radians(10.0), limit_margin=math.radians(0.5),
            halt_manipulability=1e-4, joint_state_timeout_ns=50 * ms,
            command_timeout_ns=200 * ms, stamps=StampPolicy(500 * ms, 1000 * ms),
            pump_pace=pump_pace))
        core.set_teleop(teleop)
        q, qdot = np.array(arm.config.planner.start_joints), np.zeros(7)
        out_list = []
        for k in range(1, 300):
            t = k * step
            core.on_joint_state(JointSample(t, arm.joint_names, q, qdot), t)
            out = core.on_command(EndpointVelocity(t, 0.5 * d * min(1.0, k / 50)), t)
            out_list.append((q, np.array(out.setpoint.velocity), out.resolution))
            q, qdot = np.array(out.setpoint.position), np.array(out.setpoint.velocity)
        yield method, core, out_list


@pytest.mark.parametrize("direction", [(0.0, 0.0, 1.0), (0.0, 1.0, 0.0)])
def test_teleop_at_the_pump_pace_asks_no_more_than_q_f_and_keeps_the_direction(
        arm: ArmModel, direction) -> None:
    """+z and +y from the start pose to the end of the reach: pseudo_inverse and
    flow_optimization ask for up to 42-44 L/min at 0.5 m/s, above Q_max (26.5). In teleop with
    the pump pace every step's demand (eq 19 by hand, eq 17) stays within Q_f + Q_l and the
    endpoint velocity (J by finite differences) along the command. The ablation is the same
    core on the target stream (set_teleop(False)): there the demand exceeds Q_max, and the
    setpoints are bit-identical to a core without the pump pace (the Section 4 runs)."""
    h = arm.config.hydraulics
    d = np.asarray(direction) / np.linalg.norm(direction)

    def demand(q: np.ndarray, qdot: np.ndarray) -> float:
        return sum(flow_by_hand(i, q[i], qdot[i]) for i in range(7)) + h.q_leak

    paced = list(_teleop_segment(arm, direction, teleop=True))
    for method, core, steps in paced:
        assert core.counters["pump_paced_steps"] > 20, method
        exact = [(q, v) for q, v, r in steps if r is not None and r.task_error == 0.0]
        assert len(exact) > 250, method  # (the rest: braking at the end of the reach)
        for q, v in exact:
            # (within the core's PUMP_TOL: a factor within 1e-6 of 1 is 1)
            assert demand(q, v) <= h.q_f * (1 + 2e-6) + h.q_leak, method
            xd = fd_jacobian(arm.config, q) @ v
            if np.linalg.norm(xd) > 1e-3:
                assert xd @ d / np.linalg.norm(xd) > 1.0 - 1e-6, method
    for (method, core, steps), (_, _, unpaced) in zip(
            _teleop_segment(arm, direction, teleop=False),
            _teleop_segment(arm, direction, teleop=True, pump_pace=False), strict=True):
        assert core.counters["pump_paced_steps"] == 0
        assert max(demand(q, v) for q, v, _ in steps) > h.q_max, method
        for (_, v, _), (_, w, _) in zip(steps, unpaced, strict=True):
            assert np.array_equal(v, w), method
