"""ComposedChain: the three cores in one call give what the node graph's wiring gives.

Checked against values computed independently (eq 37 on the DH product, eq 13 with a
finite-difference Jacobian, one-step setpoint integration, a fresh PID), against the three cores
driven one by one in the other arrival orders the topics allow, and for the lock-step rules
(waiting for a scheduled target, re-sent stamps answered from the caches).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.chain.composed import (
    ChainParameters,
    ComposedChain,
    controller_core,
    optimizer_core,
    planner_core,
)
from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.planning.planner import CircleTarget
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py.convert import JointSample, TargetPoint, TargetSchedule
from test.nodes.reference import dh_tool_position, eq36, eq37, fd_jacobian

MS = 1_000_000
T = 10 * MS


def _sample(arm: ArmModel, t: int, q: np.ndarray, qdot: np.ndarray | None = None
            ) -> JointSample:
    return JointSample(t, arm.joint_names, q, np.zeros(arm.n) if qdot is None else qdot)


def _params(**kw: object) -> ChainParameters:
    return ChainParameters(method="pseudo_inverse", **kw)  # type: ignore[arg-type]


def test_first_step_is_eq37_then_eq13_then_one_step_setpoint_then_the_pid(arm: ArmModel
                                                                          ) -> None:
    cfg = arm.config
    chain = ComposedChain.build(_params(), arm)
    q = np.array(cfg.planner.start_joints) + 0.05
    target = np.array(cfg.planner.circle.center) + np.array([0.0, 0.02, -0.01])
    step = chain.on_joint_state(_sample(arm, 0, q), 0,
                                target=TargetPoint(0, target, cfg.base_frame))
    assert step is not None and step.valve_command is not None
    xdot = eq37(cfg.planner.k_v, cfg.planner.max_speed, target, dh_tool_position(cfg, q))
    np.testing.assert_allclose(step.ee_velocity_cmd.linear, xdot, atol=1e-9)
    qdot = step.joint_setpoint.velocity
    # eq 13 scaled by the joint acceleration limit: the arm is at rest (measured velocity 0)
    # and every start ramps from the measured velocity (issue 12), so J q_dot = s xdot with
    # the largest s <= 1 that keeps |q_dot_i| <= a_i T (SNS scales the task, keeps its direction)
    achieved = fd_jacobian(cfg, q) @ qdot
    s = float(achieved @ xdot / (xdot @ xdot))
    np.testing.assert_allclose(achieved, s * xdot, atol=1e-7)
    ratio = np.abs(qdot) / (arm.acceleration_limits * 0.01)
    assert 0.0 < s <= 1.0 and np.max(ratio) <= 1.0 + 1e-9
    assert s == pytest.approx(1.0) or np.max(ratio) == pytest.approx(1.0)
    np.testing.assert_allclose(step.joint_setpoint.position, q + qdot * 0.01, atol=1e-12)
    pid = JointPid.from_config(cfg, arm)
    u = pid.update(q + qdot * 0.01, qdot, q, np.zeros(arm.n), 0.01)
    np.testing.assert_array_equal(step.valve_command.opening, np.clip(u, -1.0, 1.0))
    assert {step.stamp_ns, step.joint_setpoint.stamp_ns, step.flow_estimate.stamp_ns,
            step.valve_command.stamp_ns} == {0}
    # eq 19 flows of the setpoint velocity, summed with the leakage (eq 17)
    np.testing.assert_allclose(step.flow_estimate.joint_flows, arm.joint_flows(q, qdot),
                               rtol=1e-12)


def _separate(arm: ArmModel, p: ChainParameters):
    p = p.resolved(arm.config)
    return planner_core(arm, p), optimizer_core(arm, p), controller_core(arm, p)


@pytest.mark.parametrize("order", ["state_first", "command_first"])
def test_a_run_equals_the_three_cores_fed_in_either_topic_order(arm: ArmModel, order: str
                                                                 ) -> None:
    """The node graph delivers joint_states and the upstream output in either order; the
    composed chain must give what both orders give, step after step (here 60 steps of a
    circle, the measured state following the setpoints)."""
    params = ChainParameters(method="anti_saturation_flow_optimization", q_max_lpm=17.0,
                             q_f_lpm=15.0)
    chain = ComposedChain.build(params, arm)
    planner, optimizer, controller = _separate(arm, params)
    circle = CircleTarget.from_config(arm.config.planner)
    q = np.array(arm.config.planner.start_joints)
    qdot = np.zeros(arm.n)
    rng = np.random.default_rng(3)
    for k in range(60):
        t = k * T
        s = _sample(arm, t, q, qdot)
        tp = TargetPoint(t, circle.point(k * 0.01), arm.config.base_frame)
        step = chain.on_joint_state(s, t, target=tp)
        planner.on_target(tp, t)
        if order == "state_first":
            assert optimizer.on_joint_state(s, t) is None
            assert controller.on_joint_state(s, t) is None
            cmd = planner.on_joint_state(s, t)
            opt = optimizer.on_command(cmd.command, t)
            ctl = controller.on_setpoint(opt.setpoint, t)
        else:
            cmd = planner.on_joint_state(s, t)
            assert optimizer.on_command(cmd.command, t) is None  # waits for its state
            opt = optimizer.on_joint_state(s, t)
            assert controller.on_setpoint(opt.setpoint, t) is None
            ctl = controller.on_joint_state(s, t)
        assert step is not None
        np.testing.assert_array_equal(step.ee_velocity_cmd.linear, cmd.command.linear)
        np.testing.assert_array_equal(step.joint_setpoint.position, opt.setpoint.position)
        np.testing.assert_array_equal(step.joint_setpoint.velocity, opt.setpoint.velocity)
        np.testing.assert_array_equal(step.flow_estimate.joint_flows, opt.estimate.joint_flows)
        assert step.status == opt.status
        np.testing.assert_array_equal(step.valve_command.opening, ctl.command.opening)
        # the arm follows the setpoint with some error, so the PID has work to do
        q_next = opt.setpoint.position + rng.normal(0.0, 2e-4, arm.n)
        qdot = (q_next - q) / 0.01
        q = q_next
    assert chain.controller.counters["steps"] == 60
    assert chain.optimizer.counters["unpaired_commands"] == 0


def test_a_scheduled_step_waits_for_its_target_and_the_target_completes_it(arm: ArmModel
                                                                           ) -> None:
    cfg = arm.config
    chain = ComposedChain.build(_params(), arm)
    chain.on_schedule(TargetSchedule(0, 0, None))
    q = np.array(cfg.planner.start_joints)
    assert chain.on_joint_state(_sample(arm, 0, q), 0) is None
    assert chain.waiting
    target = eq36(cfg.planner.circle.center, cfg.planner.circle.radius,
                  cfg.planner.circle.omega, 0.0)
    step = chain.on_target(TargetPoint(0, target, cfg.base_frame), 0)
    assert step is not None and step.valve_command is not None and not chain.waiting
    np.testing.assert_allclose(
        step.ee_velocity_cmd.linear,
        eq37(cfg.planner.k_v, cfg.planner.max_speed, target, dh_tool_position(cfg, q)),
        atol=1e-9)
    # a wait that times out commands zero velocity, reached at the planner's acceleration
    # limit (the target stream is lost inside its schedule: a ramp, issue 12 item 6)
    assert chain.on_joint_state(_sample(arm, T, q), T) is None
    late = chain.on_wait_timeout(T)
    assert late is not None and late.stamp_ns == T
    before = np.array(step.ee_velocity_cmd.linear)
    step_size = cfg.planner.max_acceleration * 0.01
    np.testing.assert_allclose(late.ee_velocity_cmd.linear,
                               before * (1.0 - step_size / np.linalg.norm(before)), atol=1e-12)
    assert chain.planner.counters["target_wait_timeouts"] == 1
    assert chain.planner.counters["resume_ramps"] == 1


def test_a_resent_stamp_is_answered_from_the_caches_without_stepping_again(arm: ArmModel
                                                                           ) -> None:
    cfg = arm.config
    chain = ComposedChain.build(_params(), arm)
    q = np.array(cfg.planner.start_joints)
    target = TargetPoint(0, np.array(cfg.planner.circle.center), cfg.base_frame)
    first = chain.on_joint_state(_sample(arm, 0, q), 0, target=target)
    again = chain.on_joint_state(_sample(arm, 0, q), 0, target=target)
    assert first is not None and again is not None
    np.testing.assert_array_equal(first.valve_command.opening, again.valve_command.opening)
    assert again.optimizer is first.optimizer and again.controller is first.controller
    assert chain.optimizer.counters["steps"] == 1 and chain.controller.counters["steps"] == 1


def test_supply_and_method_parameters_reach_the_optimizer(arm: ArmModel) -> None:
    chain = ComposedChain.build(ChainParameters(method="anti_saturation", q_max_lpm=17.0,
                                                q_f_lpm=15.0, k_v=2.0), arm)
    assert chain.optimizer.method == "anti_saturation"
    assert chain.optimizer.params.q_max == pytest.approx(17.0 * LPM)
    assert chain.optimizer.params.q_f == pytest.approx(15.0 * LPM)
    assert chain.planner.settings.k_v == 2.0
    with pytest.raises(Exception, match="q_f_lpm"):
        ComposedChain.build(ChainParameters(q_max_lpm=10.0, q_f_lpm=15.0), arm)


@pytest.mark.ros
def test_defaults_are_the_nodes_parameter_defaults() -> None:
    """One source of truth: every ChainParameters field that a chain node declares has the
    node's default (which itself comes from config/hydroarm.yaml)."""
    from hydroarm_control.model import load_config
    from hydroarm_control.nodes import flow_optimizer, planner, valve_controller

    resolved = ChainParameters().resolved(load_config())
    seen = set()
    for module in (planner, flow_optimizer, valve_controller):
        for spec in module.parameter_specs():
            if spec.name in ChainParameters.names():
                seen.add(spec.name)
                value = getattr(resolved, spec.name)
                if isinstance(spec.default, float):
                    assert value == pytest.approx(spec.default, rel=1e-12), spec.name
                else:
                    assert value == spec.default, spec.name
    assert seen == set(ChainParameters.names())
    assert math.isclose(resolved.control_period_s, 0.01)
