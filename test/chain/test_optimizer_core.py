"""Flow optimizer core: setpoint integration, joint limits, pause, method switch, pairing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.chain.optimizer_core import OptimizerCore, OptimizerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.resolution import ResolutionParams, UnknownMethodError, methods
from hydroarm_msgs_py.convert import EndpointVelocity, JointSample
from hydroarm_msgs_py.status import Status
from test.nodes.reference import fd_jacobian

MS = 1_000_000
T = 10 * MS
PERIOD = 0.01


def _core(arm: ArmModel, method: str = "pseudo_inverse", **settings) -> OptimizerCore:
    base = dict(period=PERIOD, resync_threshold=math.radians(10.0),
                limit_margin=math.radians(0.5), halt_manipulability=1e-4,
                joint_state_timeout_ns=50 * MS, command_timeout_ns=200 * MS,
                stamps=StampPolicy(500 * MS, 1000 * MS))
    base.update(settings)
    return OptimizerCore(arm, method, ResolutionParams.from_config(arm.config),
                         OptimizerSettings(**base))


def _step(core: OptimizerCore, arm, t: int, q: np.ndarray, xdot, now: int | None = None):
    now = t if now is None else now
    assert core.on_joint_state(JointSample(t, arm.joint_names, q, np.zeros(arm.n)), now) is None
    return core.on_command(EndpointVelocity(t, xdot), now)


def test_setpoint_velocity_realises_the_commanded_endpoint_velocity(arm: ArmModel) -> None:
    # J(q) q_dot = xdot (eq 13), with J from finite differences of the DH product (eqs 1-3).
    rng = np.random.default_rng(13)
    checked = 0
    for k in range(1, 40):
        q = arm.random_configuration(rng, margin=0.3)
        xdot = rng.normal(0.0, 0.05, 3)
        core = _core(arm)  # starts at this q (a resume would ramp the command in)
        out = _step(core, arm, k * T, q, xdot)
        if out.status in (Status.JOINT_NEAR_LIMIT, Status.APPROACHING_SINGULARITY):
            continue
        np.testing.assert_allclose(fd_jacobian(arm.config, q) @ out.setpoint.velocity, xdot,
                                   atol=1e-6)
        checked += 1
    assert checked >= 10


def test_the_position_setpoint_is_integrated_from_the_previous_setpoint(arm: ArmModel) -> None:
    core = _core(arm, "flow_optimization")
    q = np.array(arm.config.planner.start_joints)
    measured = q.copy()
    q_set = q.copy()  # initialised from the measured position
    for k in range(1, 30):
        out = _step(core, arm, k * T, measured, [0.0, 0.05, 0.05])
        np.testing.assert_allclose(out.setpoint.position, q_set + out.setpoint.velocity * PERIOD,
                                   atol=1e-15)
        q_set = np.array(out.setpoint.position)
        # The arm lags its setpoint by less than the resync threshold: no re-synchronisation.
        measured = q_set - 0.5 * out.setpoint.velocity * PERIOD
    assert core.counters["resyncs"] == 0


def test_a_missed_joint_state_advances_the_setpoint_over_the_whole_gap(arm: ArmModel) -> None:
    """Real-time links lose states: the setpoint follows the stamps, not the message count."""
    core = _core(arm, "pseudo_inverse")
    q = np.array(arm.config.planner.start_joints)
    first = _step(core, arm, T, q, [0.0, 0.05, 0.05])
    q_set = np.array(first.setpoint.position)
    gap = _step(core, arm, 3 * T, q, [0.0, 0.05, 0.05])  # the state of 2T was lost
    np.testing.assert_allclose(gap.setpoint.position, q_set + gap.setpoint.velocity * 2 * PERIOD,
                               atol=1e-15)
    q_set = np.array(gap.setpoint.position)
    longer = _step(core, arm, 7 * T, q, [0.0, 0.05, 0.05])  # 3 periods lost: capped at 5
    np.testing.assert_allclose(longer.setpoint.position,
                               q_set + longer.setpoint.velocity * 4 * PERIOD, atol=1e-15)
    # 12 periods without a step: the valve controller has nulled the valves (its setpoint
    # timeout is 10 periods), so the setpoint restarts from the measured position (issue 12
    # item 6) and advances one period.
    long_gap = _step(core, arm, 20 * T, q, [0.0, 0.05, 0.05])
    np.testing.assert_allclose(long_gap.setpoint.position,
                               q + long_gap.setpoint.velocity * PERIOD, atol=1e-15)


def test_the_setpoint_resynchronises_to_the_measured_position_when_they_diverge(
        arm: ArmModel) -> None:
    core = _core(arm)
    q = np.array(arm.config.planner.start_joints)
    _step(core, arm, T, q, [0.0, 0.0, 0.0])
    moved = q + np.radians([0, 0, 0, 12.0, 0, 0, 0])  # pushed 12 deg away (> 10)
    out = _step(core, arm, 2 * T, moved, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(out.setpoint.position, moved)
    assert core.counters["resyncs"] == 1 and core.events


@pytest.mark.parametrize("method", sorted(methods()))
def test_no_setpoint_ever_passes_a_joint_limit_over_many_random_commands(
        arm: ArmModel, method: str) -> None:
    rng = np.random.default_rng(hash(method) % 2**32)
    core = _core(arm, method)
    margin = math.radians(0.5)
    lo, hi = arm.lower + margin, arm.upper - margin
    q = np.array(arm.config.planner.start_joints)
    for k in range(1, 150):
        xdot = rng.normal(0.0, 1.0, 3)  # fast, often saturating, pushing anywhere
        out = _step(core, arm, k * T, q, xdot)
        sp = out.setpoint
        assert np.all(np.isfinite(sp.position)) and np.all(np.isfinite(sp.velocity))
        assert np.all(sp.position >= lo - 1e-12) and np.all(sp.position <= hi + 1e-12)
        assert np.all(np.abs(sp.velocity) <= arm.velocity_limits + 1e-12)
        q = np.array(sp.position)  # the arm follows exactly: drive it into the limits


def test_flow_estimate_reports_the_flows_of_the_commanded_velocities(arm: ArmModel) -> None:
    core = _core(arm, "flow_optimization")
    q = np.array(arm.config.planner.start_joints)
    out = _step(core, arm, T, q, [0.0, 0.2, 0.1])
    e = out.estimate
    assert e.method == "flow_optimization" and e.stamp_ns == T
    np.testing.assert_allclose(e.joint_flows, arm.joint_flows(q, out.setpoint.velocity))
    assert e.demand_flow_after == pytest.approx(float(np.sum(e.joint_flows)) + e.q_leak)
    p = ResolutionParams.from_config(arm.config)
    assert (e.q_f, e.q_max, e.q_leak) == (p.q_f, p.q_max, p.q_leak)


def test_anti_saturation_caps_the_demand_at_q_f_plus_leakage_and_reports_saturation(
        arm: ArmModel) -> None:
    core = _core(arm, "anti_saturation")
    core.set_supply(q_f=5.0 * LPM, q_max=6.0 * LPM)
    q = np.array(arm.config.planner.start_joints)
    v = np.zeros(arm.n)
    # From rest the joint acceleration limit ramps q_dot (every start begins from the measured
    # velocity, issue 12): an arm that tracks its setpoint reaches the saturated demand.
    for k in range(1, 41):
        t = k * T
        assert core.on_joint_state(JointSample(t, arm.joint_names, q, v), t) is None
        out = core.on_command(EndpointVelocity(t, [0.0, 0.6, 0.6]), t)
        q, v = np.array(out.setpoint.position), np.array(out.setpoint.velocity)
    e = out.estimate
    assert e.saturated and e.k_n < 1.0
    assert e.demand_flow_after == pytest.approx(5.0 * LPM + e.q_leak, rel=1e-9)  # eq 23
    assert out.status >= Status.FLOW_SATURATED


def test_pause_holds_and_resume_restarts_from_the_measured_position(arm: ArmModel) -> None:
    core = _core(arm)
    q = np.array(arm.config.planner.start_joints)
    _step(core, arm, T, q, [0.0, 0.1, 0.0])
    assert core.pause(True) == "paused"
    out = _step(core, arm, 2 * T, q, [0.0, 0.1, 0.0])
    assert out.setpoint.hold and out.status is Status.PAUSED
    np.testing.assert_array_equal(out.setpoint.velocity, np.zeros(arm.n))
    assert out.estimate.demand_flow_after == pytest.approx(out.estimate.q_leak)
    assert core.idle_status(2 * T) is Status.PAUSED
    assert core.pause(False) == "resumed"
    moved = q + 0.01
    out = _step(core, arm, 3 * T, moved, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(out.setpoint.position, moved)


def test_after_a_resume_the_command_ramps_in_at_the_planners_acceleration_limit(
        arm: ArmModel) -> None:
    """Issue 12 item 6: eq 37 went on while the arm was held, so its command is large when the
    pause ends; the endpoint velocity the setpoint realises (J q_dot, J from finite differences
    of the DH product) grows by planner.max_acceleration_m_s2 per second from zero."""
    core = _core(arm, "pseudo_inverse")
    q = np.array(arm.config.planner.start_joints)
    xdot = np.array([0.0, 0.3, -0.2])
    _step(core, arm, T, q, xdot)
    core.pause(True)
    _step(core, arm, 2 * T, q, xdot)
    core.pause(False)
    a_max = arm.config.planner.max_acceleration
    for k in range(3, 50):  # 0.36 m/s reached after 36 steps
        out = _step(core, arm, k * T, q, xdot)
        achieved = fd_jacobian(arm.config, q) @ np.asarray(out.setpoint.velocity)
        want = min(1.0, a_max * PERIOD * (k - 2) / float(np.linalg.norm(xdot))) * xdot
        np.testing.assert_allclose(achieved, want, atol=1e-6)
        q = np.array(out.setpoint.position)
    assert core.counters["resume_ramped_steps"] > 0


def test_the_method_changes_at_run_time_and_unknown_names_list_the_available(
        arm: ArmModel) -> None:
    core = _core(arm, "pseudo_inverse")
    q = np.array(arm.config.planner.start_joints)
    xdot = [0.0, 0.2, 0.1]
    a = _step(core, arm, T, q, xdot).estimate
    core.set_method("flow_optimization")
    b = _step(core, arm, 2 * T, q, xdot).estimate
    assert (a.method, b.method) == ("pseudo_inverse", "flow_optimization")
    assert b.demand_flow_before < a.demand_flow_before  # eq 34 lowers the demand (Section 4.2)
    with pytest.raises(UnknownMethodError) as err:
        core.set_method("fastest")
    assert "pseudo_inverse" in str(err.value)
    assert core.method == "flow_optimization"


def test_commands_pair_with_the_joint_state_of_their_stamp_in_either_order(arm: ArmModel) -> None:
    core = _core(arm)
    q = np.array(arm.config.planner.start_joints)
    names = arm.joint_names
    assert core.on_command(EndpointVelocity(T, [0.0, 0.1, 0.0]), T) is None  # state not yet in
    out = core.on_joint_state(JointSample(T, names, q, np.zeros(7)), T)
    assert out is not None and out.setpoint.stamp_ns == T
    # A command whose state never came is dropped when a newer state arrives.
    assert core.on_command(EndpointVelocity(3 * T, [0.0, 0.1, 0.0]), 3 * T) is None
    assert core.on_joint_state(JointSample(4 * T, names, q, np.zeros(7)), 4 * T) is None
    assert core.counters["unpaired_commands"] == 1
    # A re-sent command is answered from the cache.
    again = core.on_command(EndpointVelocity(T, [0.0, 0.1, 0.0]), 4 * T)
    assert again is None or again.setpoint.stamp_ns == T


def test_a_stale_joint_state_gives_zero_velocity_and_says_why(arm: ArmModel) -> None:
    core = _core(arm)
    q = np.array(arm.config.planner.start_joints)
    out = _step(core, arm, T, q, [0.0, 0.3, 0.0], now=T + 80 * MS)
    assert out.status is Status.STALE_JOINT_STATE
    np.testing.assert_array_equal(out.setpoint.velocity, np.zeros(arm.n))
    assert core.counters["stale_joint_states"] == 1


def test_stale_commands_show_in_the_idle_status(arm: ArmModel) -> None:
    core = _core(arm)
    q = np.array(arm.config.planner.start_joints)
    _step(core, arm, T, q, [0.0, 0.0, 0.0])
    assert core.idle_status(T + 100 * MS) is None
    assert core.idle_status(T + 300 * MS) is Status.STALE_COMMAND


def test_a_rejected_input_shows_in_the_next_status(arm: ArmModel) -> None:
    from hydroarm_msgs_py.convert import ConversionError

    core = _core(arm)
    q = np.array(arm.config.planner.start_joints)
    core.reject("ee_velocity_cmd", ConversionError("non_finite", "nan"))
    assert _step(core, arm, T, q, [0.0, 0.0, 0.0]).status is Status.INPUT_REJECTED
    assert _step(core, arm, 2 * T, q, [0.0, 0.0, 0.0]).status is Status.OK


def test_halted_at_a_singularity_commands_zero_velocity(arm: ArmModel) -> None:
    core = _core(arm, halt_manipulability=1e9)  # everything counts as singular
    q = np.array(arm.config.planner.start_joints)
    out = _step(core, arm, T, q, [0.0, 0.2, 0.0])
    assert out.status is Status.HALTED_AT_SINGULARITY
    np.testing.assert_array_equal(out.setpoint.velocity, np.zeros(arm.n))


def test_several_commands_waiting_for_their_states_are_all_answered_in_order(
        arm: ArmModel) -> None:
    # Under load the command queue can run ahead of the joint-state queue.
    core = _core(arm)
    q = np.array(arm.config.planner.start_joints)
    names = arm.joint_names
    for k in (1, 2, 3):
        assert core.on_command(EndpointVelocity(k * T, [0.0, 0.1, 0.0]), k * T) is None
    outs = [core.on_joint_state(JointSample(k * T, names, q, np.zeros(7)), 3 * T)
            for k in (1, 2, 3)]
    assert [o.setpoint.stamp_ns for o in outs] == [T, 2 * T, 3 * T]
    assert core.counters["unpaired_commands"] == 0


def test_after_a_gap_in_the_commands_they_ramp_in_from_the_measured_tool_velocity(
        arm: ArmModel) -> None:
    """Issue 12 item 6/8: a restarted planner's first commands can be lost to discovery while
    its own ramp goes on and the plant nulls the valves, so the first command after more than
    GAP_RESYNC_STEPS missed steps may be far from what the arm does. The endpoint velocity the
    setpoint realises (J q_dot, J from finite differences of the DH product) starts within
    planner.max_acceleration_m_s2 x T of the measured tool velocity and grows by that per step.
    Ablation (the ramp-in after a gap removed): the first step realises the full command."""
    core = _core(arm, "pseudo_inverse")
    q = np.array(arm.config.planner.start_joints)
    for k in range(1, 5):
        _step(core, arm, k * T, q, [0.0, 0.1, 0.0])
    # ten steps missed (the planner down); the arm was stopped and drifts slowly
    qdot = np.zeros(arm.n)
    qdot[1], qdot[3] = 0.02, -0.01
    measured = fd_jacobian(arm.config, q) @ qdot
    xdot = np.array([0.0, 0.3, -0.2])  # the new planner's command: far ahead of the arm
    a_max = arm.config.planner.max_acceleration
    realised = [measured]
    for k in range(15, 60):
        assert core.on_joint_state(JointSample(k * T, arm.joint_names, q, qdot), k * T) is None
        out = core.on_command(EndpointVelocity(k * T, xdot), k * T)
        realised.append(fd_jacobian(arm.config, q) @ np.asarray(out.setpoint.velocity))
        q = np.array(out.setpoint.position)
    steps = [float(np.linalg.norm(b - a)) for a, b in zip(realised, realised[1:], strict=False)]
    assert max(steps) <= a_max * PERIOD + 1e-6
    np.testing.assert_allclose(realised[-1], xdot, atol=1e-6)  # caught up: the command itself
    assert core.counters["resume_ramped_steps"] > 0
    # four missed steps or fewer (a lossy real-time link) keep the command as it is
    short = _core(arm, "pseudo_inverse")
    q = np.array(arm.config.planner.start_joints)
    for k in range(1, 60):  # caught up with xdot (the resolution's own limits from rest)
        q = np.array(_step(short, arm, k * T, q, xdot).setpoint.position)
    out = _step(short, arm, 64 * T, q, xdot)  # 4 missed; the measurement says 0: no ramp-in
    np.testing.assert_allclose(fd_jacobian(arm.config, q) @ np.asarray(out.setpoint.velocity),
                               xdot, atol=1e-6)
