"""Planner core (eq 37, teleop, target schedule) driven directly, without ROS."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.chain.planner_core import PlannerCore, PlannerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.model import ArmModel
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    JointSample,
    TargetPoint,
    TargetSchedule,
)
from test.nodes.reference import dh_tool_position, eq37, fd_jacobian

MS = 1_000_000
T = 10 * MS


@pytest.fixture
def core(arm: ArmModel) -> PlannerCore:
    return PlannerCore(arm, PlannerSettings(
        k_v=1.5, max_speed=0.8, teleop_timeout_ns=200 * MS, target_timeout_ns=30 * MS,
        stamps=StampPolicy(500 * MS, 1000 * MS)))


def _js(arm: ArmModel, stamp: int, q: np.ndarray | None = None) -> JointSample:
    q = np.array(arm.config.planner.start_joints) if q is None else q
    return JointSample(stamp, arm.joint_names, q, np.zeros(arm.n))


def test_eq37_velocity_from_the_measured_joints_over_many_random_states(
        arm: ArmModel, core: PlannerCore) -> None:
    rng = np.random.default_rng(37)
    for k in range(1, 60):
        q = arm.random_configuration(rng, margin=0.05)
        target = dh_tool_position(arm.config, q) + rng.normal(0.0, 0.4, 3)
        t = k * T
        assert core.on_target(TargetPoint(t, target), t) is None
        out = core.on_joint_state(_js(arm, t, q), t)
        assert out is not None and out.source == "target"
        expected = eq37(1.5, 0.8, target, dh_tool_position(arm.config, q))
        np.testing.assert_allclose(out.command.linear, expected, atol=1e-9)
        assert out.command.stamp_ns == t  # stamped with the joint state's stamp
        assert np.linalg.norm(out.command.linear) <= 0.8 + 1e-12


def test_without_a_target_the_planner_commands_zero_velocity(
        arm: ArmModel, core: PlannerCore) -> None:
    out = core.on_joint_state(_js(arm, T), T)
    assert out is not None and out.source == "idle"
    np.testing.assert_array_equal(out.command.linear, np.zeros(3))


def test_without_a_schedule_a_stale_target_is_not_used(arm: ArmModel, core: PlannerCore) -> None:
    core.on_target(TargetPoint(T, [0.0, 1.5, 1.5]), T)
    assert core.on_joint_state(_js(arm, 2 * T), 2 * T).source == "target"  # 10 ms old: fresh
    assert core.on_joint_state(_js(arm, 5 * T), 5 * T).source == "idle"  # 40 ms old: stale


def test_inside_the_schedule_a_step_waits_for_its_own_target(
        arm: ArmModel, core: PlannerCore) -> None:
    core.on_schedule(TargetSchedule(0, 3 * T, 5 * T))
    # Before the window: zero velocity, no waiting.
    assert core.on_joint_state(_js(arm, 2 * T), 2 * T).source == "idle"
    # In the window the joint state arrives first; the output follows the target.
    assert core.on_joint_state(_js(arm, 3 * T), 3 * T) is None and core.waiting
    target = [0.0, 1.6, 1.3]
    assert core.on_target(TargetPoint(2 * T, target), 3 * T) is None  # another stamp: no
    out = core.on_target(TargetPoint(3 * T, target), 3 * T)
    assert out is not None and out.command.stamp_ns == 3 * T and not core.waiting
    q0 = np.array(arm.config.planner.start_joints)
    np.testing.assert_allclose(out.command.linear,
                               eq37(1.5, 0.8, target, dh_tool_position(arm.config, q0)),
                               atol=1e-9)
    # A target that arrived first is used at once.
    core.on_target(TargetPoint(4 * T, target), 4 * T)
    assert core.on_joint_state(_js(arm, 4 * T), 4 * T).source == "target"
    # A lost target: the wait times out with zero velocity, counted and said once.
    assert core.on_joint_state(_js(arm, 5 * T), 5 * T) is None
    out = core.on_wait_timeout()
    assert out is not None and out.source == "wait_timeout"
    np.testing.assert_array_equal(out.command.linear, np.zeros(3))
    assert core.counters["target_wait_timeouts"] == 1 and len(core.events) == 1
    # After the window: zero velocity again without waiting.
    assert core.on_joint_state(_js(arm, 6 * T), 6 * T).source == "idle"


def test_a_repeated_joint_state_is_answered_from_the_cache(
        arm: ArmModel, core: PlannerCore) -> None:
    core.on_target(TargetPoint(T, [0.0, 1.5, 1.5]), T)
    first = core.on_joint_state(_js(arm, T), T)
    again = core.on_joint_state(_js(arm, T), T)
    assert again is first
    assert core.counters["steps"] == 1


def test_teleop_overrides_the_target_and_times_out_to_zero_saying_so_once(
        arm: ArmModel, core: PlannerCore) -> None:
    core.on_target(TargetPoint(T, [0.0, 1.5, 1.5]), T)
    core.on_teleop(EndpointVelocity(T, [0.0, 0.0, 0.1]), T, stamped=True)
    out = core.on_joint_state(_js(arm, T), T)
    assert out.source == "teleop"
    np.testing.assert_array_equal(out.command.linear, [0.0, 0.0, 0.1])
    # A twist faster than max_speed is clipped to it, direction kept.
    core.on_teleop(EndpointVelocity(2 * T, [3.0, 0.0, 4.0]), 2 * T, stamped=False)
    out = core.on_joint_state(_js(arm, 3 * T), 3 * T)
    np.testing.assert_allclose(out.command.linear, [0.48, 0.0, 0.64])
    core.events.clear()
    # 200 ms after the last twist it is still active, just after it is not.
    assert core.on_joint_state(_js(arm, 22 * T), 22 * T).source == "teleop"
    out = core.on_joint_state(_js(arm, 23 * T), 23 * T)
    assert out.source == "idle"
    np.testing.assert_array_equal(out.command.linear, np.zeros(3))
    assert len(core.events) == 1 and "timed out" in core.events[0]
    assert core.on_joint_state(_js(arm, 24 * T), 24 * T).source == "idle"
    assert len(core.events) == 1 and core.counters["teleop_timeouts"] == 1


def test_stamped_teleop_from_the_past_or_future_is_rejected(
        arm: ArmModel, core: PlannerCore) -> None:
    now = 10_000 * MS
    core.on_teleop(EndpointVelocity(now - 5000 * MS, [0.1, 0.0, 0.0]), now, stamped=True)
    core.on_teleop(EndpointVelocity(now + 5000 * MS, [0.1, 0.0, 0.0]), now, stamped=True)
    assert core.counters["rejected/cmd_twist/stamp_past"] == 1
    assert core.counters["rejected/cmd_twist/stamp_future"] == 1
    assert core.on_joint_state(_js(arm, now), now).source == "idle"


def test_joint_states_from_the_past_or_future_are_rejected_and_counted(
        arm: ArmModel, core: PlannerCore) -> None:
    now = 10_000 * MS
    assert core.on_joint_state(_js(arm, now), now) is not None
    assert core.on_joint_state(_js(arm, now - T), now) is None
    assert core.on_joint_state(_js(arm, now + 10_000 * MS), now) is None
    assert core.counters["rejected/joint_states/stamp_past"] == 1
    assert core.counters["rejected/joint_states/stamp_future"] == 1
    assert core.counters["steps"] == 1


def test_a_step_waits_for_an_expected_schedule_then_for_its_target(arm: ArmModel,
                                                                   core: PlannerCore) -> None:
    # Before the schedule of a known target publisher arrives, the step is held.
    assert core.on_joint_state(_js(arm, 3 * T), 3 * T, schedule_expected=True) is None
    assert core.waiting
    # The schedule says targets start at 3T: the step now waits for target(3T).
    assert core.on_schedule(TargetSchedule(0, 3 * T, None)) is None and core.waiting
    out = core.on_target(TargetPoint(3 * T, [0.0, 1.5, 1.5]), 3 * T)
    assert out is not None and out.source == "target" and out.command.stamp_ns == 3 * T


def test_a_step_waiting_for_a_schedule_outside_its_window_is_answered_with_zero(
        arm: ArmModel, core: PlannerCore) -> None:
    assert core.on_joint_state(_js(arm, T), T, schedule_expected=True) is None
    out = core.on_schedule(TargetSchedule(0, 10 * T, None))
    assert out is not None and out.source == "idle" and out.command.stamp_ns == T


def test_a_target_source_without_a_schedule_is_waited_for_once_then_used_as_a_stream(
        arm: ArmModel, core: PlannerCore) -> None:
    core.on_target(TargetPoint(T, [0.0, 1.5, 1.5]), T)
    assert core.on_joint_state(_js(arm, 2 * T), 2 * T, schedule_expected=True) is None
    out = core.on_wait_timeout()
    assert out is not None and out.source == "target"  # the fresh target, as a stream
    assert core.counters["schedule_wait_timeouts"] == 1 and core.events
    # From then on no more waiting for a schedule.
    assert core.on_joint_state(_js(arm, 3 * T), 3 * T, schedule_expected=True) is not None


# ---- issue 12 item 6: interruptions of the target stream are ramped ------------------------

A_MAX = 1.0  # [m/s^2]


def _ramping_core(arm: ArmModel) -> PlannerCore:
    return PlannerCore(arm, PlannerSettings(
        k_v=1.5, max_speed=0.8, teleop_timeout_ns=200 * MS, target_timeout_ns=30 * MS,
        stamps=StampPolicy(500 * MS, 1000 * MS), max_acceleration=A_MAX))


def _run(core: PlannerCore, arm: ArmModel, steps: range, target_at) -> dict[int, np.ndarray]:
    """One step per stamp k T; target_at(k) -> target position or None (no target point)."""
    out: dict[int, np.ndarray] = {}
    for k in steps:
        t = k * T
        x = target_at(k)
        if x is not None:
            core.on_target(TargetPoint(t, x), t)
        step = core.on_joint_state(_js(arm, t), t)
        if step is None:  # waits for its scheduled target: none comes
            step = core.on_wait_timeout()
        assert step is not None
        out[k] = np.array(step.command.linear)
    return out


def test_a_lost_and_resumed_target_stream_ramps_but_the_planned_start_does_not(
        arm: ArmModel) -> None:
    core = _ramping_core(arm)
    core.on_schedule(TargetSchedule(0, 10 * T, None))
    x_c = dh_tool_position(arm.config, np.array(arm.config.planner.start_joints))
    far = x_c + np.array([0.0, 0.5, 0.0])  # eq 37: 0.75 m/s, a jump from rest
    out = _run(core, arm, range(0, 120), lambda k: far if 10 <= k < 20 or k >= 100 else None)
    want = eq37(1.5, 0.8, far, x_c)
    # before the schedule: zero; its planned start: eq 37 at once (the Section 4 runs)
    np.testing.assert_array_equal(out[9], np.zeros(3))
    np.testing.assert_allclose(out[10], want, atol=1e-12)
    # stream lost inside the schedule (steps 20..99 have no target): a ramp to zero, a_max dt
    # per step, on the segment to zero (direction kept)
    speeds = [float(np.linalg.norm(out[k])) for k in range(19, 100)]
    for a, b in zip(speeds, speeds[1:], strict=False):
        assert b == pytest.approx(max(a - A_MAX * 0.01, 0.0), abs=1e-12)
    np.testing.assert_allclose(np.cross(out[40], want), np.zeros(3), atol=1e-12)
    assert speeds[-1] == 0.0
    # resumed at step 100: a blend from zero at a_max until eq 37 is reached, then eq 37
    for k in range(100, 120):
        step = float(np.linalg.norm(out[k] - out[k - 1]))
        assert step <= A_MAX * 0.01 + 1e-12
    assert float(np.linalg.norm(out[100])) == pytest.approx(A_MAX * 0.01)
    assert core.counters["resume_ramps"] == 2
    assert sum("target stream lost" in e for e in core.events) == 1
    assert sum("target stream resumed" in e for e in core.events) == 1


def test_a_planner_started_into_a_running_schedule_ramps_from_rest(arm: ArmModel) -> None:
    x_c = dh_tool_position(arm.config, np.array(arm.config.planner.start_joints))
    far = x_c + np.array([0.0, 0.0, -0.5])
    want = eq37(1.5, 0.8, far, x_c)
    restarted = _ramping_core(arm)  # a new planner, the schedule started long ago
    restarted.on_schedule(TargetSchedule(0, 10 * T, None))
    out = _run(restarted, arm, range(200, 300), lambda k: far)
    np.testing.assert_array_equal(out[200], np.zeros(3))
    for k in range(201, 300):
        assert float(np.linalg.norm(out[k] - out[k - 1])) <= A_MAX * 0.01 + 1e-12
    np.testing.assert_allclose(out[299], want, atol=1e-12)  # caught up: eq 37 unchanged
    assert any("planner started into a running target schedule" in e for e in restarted.events)
    # a planner that starts at the schedule's start follows eq 37 at once
    fresh = _ramping_core(arm)
    fresh.on_schedule(TargetSchedule(0, 200 * T, None))
    np.testing.assert_allclose(_run(fresh, arm, range(200, 201), lambda k: far)[200], want,
                               atol=1e-12)
    assert fresh.counters["resume_ramps"] == 0


def test_a_planner_restarted_while_the_arm_moves_ramps_from_its_measured_velocity(
        arm: ArmModel) -> None:
    """Issue 12 items 6/8: a planner restarted within a few lock-step steps finds the arm still
    moving (the plant waited for the step; the valves were not nulled). Its first command is
    the tool's measured velocity, J q_dot with J from finite differences of the DH product
    (eq 13), and from there it ramps at a_max to eq 37. Ablation (the ramp from rest, as
    before): the first command is zero, a step of 0.37 m/s in one period."""
    q = np.array(arm.config.planner.start_joints)
    qdot = np.zeros(arm.n)
    qdot[1], qdot[3], qdot[4] = 0.3, -0.2, 0.25  # [rad/s] the arm on its way
    moving = fd_jacobian(arm.config, q) @ qdot
    assert float(np.linalg.norm(moving)) > 0.2
    x_c = dh_tool_position(arm.config, q)
    far = x_c + np.array([0.0, 0.5, -0.3])
    want = eq37(1.5, 0.8, far, x_c)
    restarted = _ramping_core(arm)
    restarted.on_schedule(TargetSchedule(0, 10**10, None))  # started long ago
    out = []
    for k in range(200, 400):
        t = k * T
        restarted.on_target(TargetPoint(t, far), t)
        step = restarted.on_joint_state(JointSample(t, arm.joint_names, q, qdot), t)
        assert step is not None and step.source == "target"
        out.append(np.array(step.command.linear))
    np.testing.assert_allclose(out[0], moving, atol=1e-6)
    for a, b in zip(out, out[1:], strict=False):
        assert float(np.linalg.norm(b - a)) <= A_MAX * 0.01 + 1e-12
    np.testing.assert_allclose(out[-1], want, atol=1e-12)  # caught up: eq 37 unchanged


def test_a_restarted_target_generator_is_not_waited_for_once_its_stream_was_lost(
        arm: ArmModel) -> None:
    """docs/lockstep.md: a known target publisher's schedule is waited for (a start-up does
    not race discovery), but not after this planner followed a stream and lost it: the new
    generator sends its schedule only once it hears the plant, and holding the step that long
    stalled the lock-step loop (the plant nulled a step, test_restart_multiprocess)."""
    core = _ramping_core(arm)
    assert core.expects_schedule(target_publishers=1, expect_targets=False)
    assert not core.expects_schedule(target_publishers=0, expect_targets=False)
    assert core.expects_schedule(target_publishers=0, expect_targets=True)
    core.on_schedule(TargetSchedule(0, 100 * T, None))
    assert not core.expects_schedule(target_publishers=1, expect_targets=True)  # it is here
    x_c = dh_tool_position(arm.config, np.array(arm.config.planner.start_joints))
    _run(core, arm, range(0, 10), lambda k: x_c + np.array([0.0, 0.2, 0.0]))  # followed
    core.forget_schedule()  # the generator left
    assert not core.expects_schedule(target_publishers=1, expect_targets=False)
    assert core.expects_schedule(target_publishers=1, expect_targets=True)  # the user's choice
