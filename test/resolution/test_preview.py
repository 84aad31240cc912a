"""The `preview` method (issue 17 item 2): receding-horizon flow optimisation along the path ahead.

Independent checks: `optimal` itself (no preview, one knot), eq 13 and optimal's boxes at every
step, the exact horizon optimum (IPOPT on the whole-task problem, `hydroarm_control.optimum`)
against the converged QP plan, and the foresight gain on the Section 4.2 circle, which vanishes
when the preview is taken away.
"""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.kinematic_loop import run_circle
from hydroarm_control.model import ArmModel
from hydroarm_control.model.config import PreviewConfig
from hydroarm_control.optimum.problem import OptimumSettings, TaskPath, min_mean_flow
from hydroarm_control.optimum.symbolic import FlowKinematics
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution import ResolutionParams, Resolver, get_method, resolve
from hydroarm_control.resolution.optimal import step_problem
from hydroarm_control.resolution.paper import task_jacobian
from hydroarm_control.resolution.preview import PreviewSettings
from test.resolution.preview_cases import path_ahead, with_preview


def test_config_section_is_read(arm: ArmModel) -> None:
    cfg = arm.config.preview
    assert isinstance(cfg, PreviewConfig)
    s = PreviewSettings.from_config(cfg)
    assert s.knots == cfg.knots and s.knot_spacing == cfg.knot_spacing
    assert s.horizon(0.01) == pytest.approx(0.01 + (cfg.knots - 1) * cfg.knot_spacing)


def test_without_a_preview_it_is_optimal(arm: ArmModel) -> None:
    """Teleop (no future known): every step is exactly optimal's."""
    rng = np.random.default_rng(17)
    lo, hi = np.array(arm.lower), np.array(arm.upper)
    pv, opt = Resolver(arm, "preview"), Resolver(arm, "optimal")
    for _ in range(40):
        q = lo + (hi - lo) * rng.uniform(0.15, 0.85, arm.n)
        xdot = rng.normal(0.0, 0.15, 3)
        a, b = pv.step(q, xdot), opt.step(q, xdot)
        assert np.array_equal(a.qdot, b.qdot)
        assert a.method == "preview" and a.demand_flow_after == b.demand_flow_after
    one = resolve(arm, lo + 0.5 * (hi - lo), [0.1, 0.0, 0.1], "preview")
    assert one.qdot == pytest.approx(resolve(arm, lo + 0.5 * (hi - lo), [0.1, 0.0, 0.1],
                                             "optimal").qdot, abs=0.0)


def test_one_knot_is_optimal(arm: ArmModel) -> None:
    """Horizon 1 (one interval, the step now): the QP is optimal's, so is the answer (without
    the move limits, which optimal does not have)."""
    model = with_preview(arm, knots=1, acceleration_limit=0.0, step_acceleration=0.0)
    run = run_circle(arm, "optimal", duration=6.0)
    params = ResolutionParams.from_config(arm.config)
    method, opt = get_method("preview"), get_method("optimal")
    worst = 0.0
    for k in range(1, run.steps, 13):
        ahead = path_ahead(arm, k * 0.01, run.position[k], 0.5)
        a = method.solve_ahead(model, run.q[k], run.xdot_command[k],  # type: ignore[attr-defined]
                               params, run.qdot[k - 1], ahead, method.new_memory())  # type: ignore[attr-defined]
        b = opt.solve(arm, run.q[k], run.xdot_command[k], params, run.qdot[k - 1])
        assert not a.fallback
        worst = max(worst, float(np.max(np.abs(a.qdot - b.qdot))))
    assert worst < 1e-3  # rad/s; the rest is the interior-point tolerance


def test_every_step_meets_eq13_within_optimal_boxes(arm: ArmModel) -> None:
    """Along the circle: J q_dot = s xdot (eq 13 scaled, the direction kept) and the step now
    inside the boxes optimal holds (speed, position, valve flow, acceleration)."""
    dt = arm.config.planner.control_period
    resolver = Resolver(arm, "preview")
    circle = CircleTarget.from_config(arm.config.planner)
    planner = PotentialFieldPlanner.from_config(arm.config.planner)
    reach = PreviewSettings.from_config(arm.config.preview).horizon(dt)
    q = np.array(arm.config.planner.start_joints)
    x = arm.tool_position(q)
    solved = 0
    for k in range(150):
        xdot = planner.velocity(circle.point(k * dt), x)
        previous = resolver.previous
        box = step_problem(arm, q, xdot, resolver.params, previous)
        res = resolver.step(q, xdot, preview=path_ahead(arm, k * dt, x, reach))
        residual = task_jacobian(arm, q) @ res.qdot - res.scale * xdot
        assert float(np.max(np.abs(residual))) < 1e-7
        assert np.all(res.qdot >= box.lower - 1e-7) and np.all(res.qdot <= box.upper + 1e-7)
        solved += not res.fallback
        q = q + res.qdot * dt
        x = arm.tool_position(q)
    assert solved >= 145
    assert resolver.memory.solves == solved


def test_converged_plan_is_the_exact_horizon_optimum(arm: ArmModel) -> None:
    """Open loop, 1 s at 10 ms knots: the QP iterated to convergence reaches the horizon NLP
    (IPOPT on the whole-task problem from the same state along the same path), both judged
    by the eq 19 flow of the joint path (ArmModel.joint_flows) and the path at the knots."""
    dt = arm.config.planner.control_period
    model = with_preview(arm, knots=100, knot_spacing=dt, sqp_iterations=12,
                          smoothness_weight=0.0, terminal_weight=0.0, acceleration_limit=0.0,
                          step_acceleration=0.0)
    base = run_circle(arm, "optimal", duration=6.0)
    k = base.steps
    q0, x0 = base.q[k], base.position[k]
    ahead = path_ahead(arm, k * dt, x0, 1.0)
    xdot = PotentialFieldPlanner.from_config(arm.config.planner).velocity(
        CircleTarget.from_config(arm.config.planner).point(k * dt), x0)
    method = get_method("preview")
    memory = method.new_memory()  # type: ignore[attr-defined]
    res = method.solve_ahead(model, q0, xdot, ResolutionParams.from_config(arm.config),  # type: ignore[attr-defined]
                             base.qdot[k - 1], ahead, memory)
    assert not res.fallback
    plan = memory.knot_q
    assert plan.shape == (101, arm.n) and np.allclose(memory.knot_times[1:], ahead.times)
    leak = arm.config.hydraulics.q_leak
    qd = np.diff(plan, axis=0) / dt
    plan_flow = float(np.mean([arm.joint_flows(plan[j], qd[j]).sum()
                               for j in range(100)])) + leak
    path_error = max(float(np.linalg.norm(arm.tool_position(plan[j + 1]) - ahead.positions[j]))
                     for j in range(100))
    assert path_error < 5e-4
    task = TaskPath(positions=np.vstack([x0, ahead.positions]), dt=dt, q_guess=plan)
    exact = min_mean_flow(FlowKinematics.of(arm), task,
                          OptimumSettings(q_leak=leak, fixed_start=True,
                                          limit_margin=arm.config.optimal.joint_limit_margin))
    assert exact.path_error < 1e-6
    # the NLP is the lower bound of its problem; the converged QP plan lies within 0.5 % of it
    assert plan_flow == pytest.approx(exact.mean_flow, rel=5e-3)
    # and both are far below what the step-by-step optimal method spends from this state
    greedy = float(np.mean(base.demand_flow[k - 100:k]))
    assert exact.mean_flow < 0.85 * greedy


def test_foresight_gain_on_the_circle_and_its_ablation(arm: ArmModel) -> None:
    """Section 4.2 circle, kinematic: with the path ahead, less flow than optimal on the same
    path at the same speed; with the preview taken away (horizon 0) exactly optimal."""
    window = slice(500, 995)  # one lap after 5 s, as hydroarm-optimum circle
    opt = run_circle(arm, "optimal", duration=10.0)
    pv = run_circle(arm, "preview", duration=10.0)
    ablated = run_circle(arm, "preview", duration=10.0, preview_horizon=0.0)
    q_opt = float(np.mean(opt.demand_flow[window]))
    q_pv = float(np.mean(pv.demand_flow[window]))
    assert q_pv < 0.92 * q_opt  # measured: 12.1 % less (docs/preview.md)
    # not by leaving the path or slowing down: the pseudo-inverse's path and speed
    pi = run_circle(arm, "pseudo_inverse", duration=10.0)
    dev = np.linalg.norm(pv.position[500:996] - pi.position[500:996], axis=1)
    assert float(np.max(dev)) < 5e-3
    assert pv.average_endpoint_speed == pytest.approx(pi.average_endpoint_speed, rel=0.01)
    assert pv.within_limits
    assert np.array_equal(ablated.qdot, opt.qdot)
