"""The whole-task optimum: symbolic model against Pinocchio, closed-form tasks, eq 13 at the
solution, and bounds that must hold against the per-step methods."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from hydroarm_control.model import LPM
from hydroarm_control.optimum.paths import circle_lap
from hydroarm_control.optimum.problem import (
    OptimumError,
    OptimumSettings,
    TaskPath,
    fastest_under_cap,
    min_mean_flow,
    min_peak_flow,
)
from hydroarm_control.optimum.symbolic import FlowKinematics, tool_position, velocity_ratio
from hydroarm_control.resolution.optimal import flow_lower_bound


def test_symbolic_kinematics_and_ratios_match_pinocchio_and_the_cylinder_model(arm) -> None:
    fk, ratio = tool_position(arm), velocity_ratio(arm)
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = arm.random_configuration(rng)
        np.testing.assert_allclose(np.asarray(fk(q)).ravel(), arm.tool_position(q), atol=1e-12)
        f = np.asarray(ratio(q)).ravel()
        np.testing.assert_allclose(f, arm.velocity_ratios(q), rtol=1e-12, atol=1e-15)
        assert (f > 0.0).all()  # extension is q_dot > 0 inside the limits (eq 19's A_i1)


# ---- a task whose optimum is known in closed form -------------------------------------------
# Two "joints" moving the endpoint along x with constant Jacobian [1, 2] and constant f = 1:
# x = q1 + 2 q2. Moving x by v costs G1 |v| through joint 1 or G2 |v| / 2 through joint 2, and
# every split in between costs a convex combination, so the least flow is min(G1, G2 / 2) |v|.

def _toy(area_extend: tuple[float, float], area_retract: tuple[float, float]) -> FlowKinematics:
    q = ca.SX.sym("q", 2)
    x = ca.vertcat(q[0] + 2.0 * q[1], 0.0, 0.0)
    ext, ret = np.array(area_extend), np.array(area_retract)

    def flows(qv: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return np.where(qdot >= 0.0, ext, ret) * np.abs(qdot)

    return FlowKinematics(
        n=2, lower=np.array([-10.0, -10.0]), upper=np.array([10.0, 10.0]),
        velocity_limits=np.array([5.0, 5.0]), area_extend=ext, area_retract=ret,
        position=ca.Function("x", [q], [x]), ratio=ca.Function("f", [q], [ca.DM.ones(2)]),
        tool_position=lambda qv: np.array([qv[0] + 2.0 * qv[1], 0.0, 0.0]), joint_flows=flows)


def _line(v: float, steps: int = 40, dt: float = 0.01) -> TaskPath:
    t = np.arange(steps + 1) * dt
    positions = np.column_stack([v * t, np.zeros_like(t), np.zeros_like(t)])
    guess = np.column_stack([v * t / 3.0, v * t / 3.0])  # an even split, on the path
    return TaskPath(positions=positions, dt=dt, q_guess=guess)


@pytest.mark.parametrize(("ext", "ret", "v", "per_unit"), [
    ((1e-4, 3e-4), (1e-4, 3e-4), 0.5, 1e-4),   # joint 1 is cheaper: G1 < G2 / 2
    ((3e-4, 1e-4), (3e-4, 1e-4), 0.5, 0.5e-4),  # joint 2 is cheaper
    ((1e-4, 3e-4), (5e-4, 1e-4), 0.5, 1e-4),   # extending: the rodless areas decide
    ((3e-4, 1e-4), (1e-4, 6e-4), -0.5, 1e-4),  # retracting: the rod-side areas decide
])
def test_least_mean_and_peak_flow_of_a_linear_task_are_the_closed_form(ext, ret, v,
                                                                        per_unit) -> None:
    kin = _toy(ext, ret)
    path = _line(v)
    settings = OptimumSettings(q_leak=2e-6, closure_tolerance=0.0)
    expected = per_unit * abs(v) + 2e-6
    for solve in (min_mean_flow, min_peak_flow):
        opt = solve(kin, path, settings)
        assert opt.mean_flow == pytest.approx(expected, rel=1e-5)
        assert opt.peak_flow == pytest.approx(expected, rel=1e-5)
        assert opt.path_error < 1e-8


def test_fastest_traversal_of_a_linear_task_is_the_closed_form() -> None:
    kin = _toy((1e-4, 3e-4), (1e-4, 3e-4))
    path = _line(0.5)
    cap = 1e-4 + 2e-6  # joint 1 at 1 m/s uses exactly the cap: the whole 0.2 m takes 0.2 s
    opt = fastest_under_cap(kin, path, cap, OptimumSettings(q_leak=2e-6, closure_tolerance=0.0))
    assert opt.total_time == pytest.approx(path.length / 1.0, rel=1e-4)
    assert opt.peak_flow <= cap * (1 + 1e-6)


def test_a_standing_endpoint_costs_only_the_leakage(arm) -> None:
    q0 = np.radians([0, -30, 0, 60, 0, 0, 0])
    kin = FlowKinematics.of(arm)
    wobble = q0 + np.outer(np.sin(np.linspace(0, 3, 31)), np.radians([0, 0, 2, 0, 0, 2, 10]))
    positions = np.tile(arm.tool_position(q0), (31, 1))
    path = TaskPath(positions=positions, dt=0.01, q_guess=wobble)  # a guess that wastes flow
    opt = min_mean_flow(kin, path, OptimumSettings(q_leak=arm.config.hydraulics.q_leak))
    assert opt.mean_flow == pytest.approx(arm.config.hydraulics.q_leak, abs=1e-4 * LPM)


# ---- the arm on the paper's circle ----------------------------------------------------------

@pytest.fixture(scope="module")
def lap(arm):
    path, run = circle_lap(arm, "pseudo_inverse", settle=5.0, laps=0.25)
    return path, run


@pytest.fixture(scope="module")
def lap_optimum(arm, lap):
    settings = OptimumSettings(q_leak=arm.config.hydraulics.q_leak)
    return min_mean_flow(FlowKinematics.of(arm), lap[0], settings)


def test_the_optimum_follows_the_path_and_eq_13_holds_along_it(arm, lap, lap_optimum) -> None:
    path, _ = lap
    opt = lap_optimum
    assert opt.path_error < 1e-7
    assert arm.within_limits(opt.q.min(axis=0)) and arm.within_limits(opt.q.max(axis=0))
    for k in range(path.steps):
        # eq 13 to first order: J(q_k) q_dot_k dt = x_(k+1) - x_k + O(dt^2)
        step = arm.position_jacobian(opt.q[k]) @ opt.qdot[k] * path.dt
        err = np.linalg.norm(step - (path.positions[k + 1] - path.positions[k]))
        assert err < 5.0 * (np.linalg.norm(opt.qdot[k]) * path.dt) ** 2 + 1e-9


def test_the_optimum_uses_no_more_flow_than_the_pseudo_inverse_on_its_own_path(lap,
                                                                             lap_optimum) -> None:
    path, run = lap
    start = int(round(5.0 / path.dt))
    pinv_mean = float(np.mean(run.demand_flow[start:start + path.steps]))
    assert lap_optimum.mean_flow < pinv_mean  # the pseudo-inverse's joints are a feasible point
    assert lap_optimum.mean_flow < 0.8 * pinv_mean  # and far from the optimum (effect size)


def test_no_step_of_the_optimum_beats_the_per_step_bound_at_its_own_state(arm, lap_optimum,
                                                                         lap) -> None:
    opt = lap_optimum
    for k in range(0, lap[0].steps, 5):
        xdot = arm.position_jacobian(opt.q[k]) @ opt.qdot[k]
        bound = flow_lower_bound(arm, opt.q[k], xdot)
        assert opt.system_flow[k] >= bound - 1e-3 * LPM


def test_least_peak_is_at_most_the_peak_of_the_least_mean(arm, lap, lap_optimum) -> None:
    settings = OptimumSettings(q_leak=arm.config.hydraulics.q_leak)
    peak = min_peak_flow(FlowKinematics.of(arm), lap[0], settings)
    assert peak.peak_flow <= lap_optimum.peak_flow * (1 + 1e-6)
    assert peak.path_error < 1e-7


def test_the_fastest_traversal_keeps_the_cap_at_every_step(arm, lap) -> None:
    path, _ = lap
    cap = 15.0 * LPM
    opt = fastest_under_cap(FlowKinematics.of(arm), path, cap,
                            OptimumSettings(q_leak=arm.config.hydraulics.q_leak))
    assert (opt.system_flow <= cap * (1 + 1e-6)).all()
    assert (np.abs(opt.qdot) <= arm.velocity_limits * (1 + 1e-6)).all()
    assert opt.path_error < 1e-7
    assert opt.total_time > 0.0


def test_bad_paths_and_caps_are_refused_with_a_reason(arm, lap) -> None:
    with pytest.raises(OptimumError, match="positions"):
        TaskPath(positions=np.zeros((2, 3)), dt=0.01, q_guess=np.zeros((2, 7)))
    with pytest.raises(OptimumError, match="finite"):
        TaskPath(positions=np.full((4, 3), np.nan), dt=0.01, q_guess=np.zeros((4, 7)))
    with pytest.raises(OptimumError, match="cap"):
        fastest_under_cap(FlowKinematics.of(arm), lap[0], 0.1 * LPM,
                          OptimumSettings(q_leak=0.5 * LPM))
