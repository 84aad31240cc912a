"""The `optimal` method (issue 7) and its lower bound, checked against independent solves.

Independent means: scipy's linprog (HiGHS) on the split LP written out here, a KKT certificate
found by a bounded least-squares fit (scipy.optimize.lsq_linear) for the smoothed QP, an epigraph
LP for the bound, and eqs 16/19 and the limit boxes computed by hand from the config.
"""

from __future__ import annotations

import dataclasses
import math

import daqp
import numpy as np
import pytest
import qpsolvers
from scipy.optimize import linprog, lsq_linear

from hydroarm_control.kinematic_loop import run_circle
from hydroarm_control.model import ConfigError, load_config
from hydroarm_control.model.config import parse_config, read_yaml
from hydroarm_control.resolution import ResolutionParams, Resolver, get_method, resolve
from hydroarm_control.resolution.flow_lp import braking_speed
from hydroarm_control.resolution.optimal import (
    OptimalMethod,
    SolverError,
    flow_lower_bound,
    flow_lower_bound_solution,
    solve_qp,
    step_problem,
)

LPM = 1e-3 / 60.0
N_STATES = 1000


@pytest.fixture(scope="module")
def params(arm) -> ResolutionParams:
    """The shipped settings with a time budget no CPU hiccup of a loaded CI machine reaches
    (a fallback would be correct behaviour, but not the behaviour these tests look at); the
    budget itself is tested in test_iteration_cap_and_time_budget_fall_back_and_are_counted.
    Without the issue 11 acceleration box (limit_handling False): these tests look at the QP of
    issue 7 against random previous velocities; test_joint_limits_sns.py tests it with the box."""
    shipped = ResolutionParams.from_config(arm.config)
    return dataclasses.replace(
        shipped, optimal=dataclasses.replace(shipped.optimal, time_budget=1.0),
        limit_handling=False)


def with_optimal(params: ResolutionParams, **changes) -> ResolutionParams:
    return dataclasses.replace(params, optimal=dataclasses.replace(params.optimal, **changes))


def random_states(arm, count: int, seed: int, speed=(0.02, 0.8), prev_scale=0.3):
    """(q, xdot, previous): q inside the limits, xdot in a random direction, random previous."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = arm.random_configuration(rng)
        d = rng.normal(size=3)
        prev = rng.normal(size=arm.n) * prev_scale
        yield q, d / np.linalg.norm(d) * rng.uniform(*speed), prev


def rates_by_hand(arm, q):
    """Eqs 11, 16, 19: G+_i = |f_i| A_i1, G-_i = |f_i| A_i2 (f_i > 0 inside the limits)."""
    f = arm.velocity_ratios(q)
    a1 = np.array([c.area_extend for c in arm.config.cylinders])
    a2 = np.array([c.area_retract for c in arm.config.cylinders])
    assert np.all(f > 0.0)
    return f * a1, f * a2


def flow_by_hand(arm, q, qdot) -> float:
    gp, gm = rates_by_hand(arm, q)
    return float(gp @ np.maximum(qdot, 0) + gm @ np.maximum(-qdot, 0))


def flow_budget_by_hand(params: ResolutionParams) -> float:
    """sum_i Q_i <= this: eq 23's Q_f (shipped), or issue 7's Q_f - Q_l (cap_includes_leakage)."""
    return params.q_f - params.q_leak if params.optimal.cap_includes_leakage else params.q_f


def split_lp(problem, *, cap: bool = True, fixed_scale: float | None = None):
    """linprog on the split LP: variables [u+, u-, s]; max s first (weight W), then flow."""
    n = problem.n
    jac = problem.jacobian
    cost = np.concatenate([problem.g_plus, problem.g_minus, [0.0]]) / problem.flow_reference
    a_eq = np.hstack([jac, -jac, -problem.xdot.reshape(3, 1)])
    bounds = [(0.0, u) for u in problem.upper] + [(0.0, -lo) for lo in problem.lower]
    bounds.append((fixed_scale, fixed_scale) if fixed_scale is not None else (0.0, 1.0))
    kwargs = {}
    if cap:
        kwargs = {"A_ub": np.concatenate([problem.g_plus, problem.g_minus, [0.0]]).reshape(1, -1),
                  "b_ub": [problem.flow_budget]}
    if fixed_scale is None:  # lexicographic: the largest s, then the least flow at that s
        c_s = np.zeros(2 * n + 1)
        c_s[-1] = -1.0
        s_max = linprog(c_s, A_eq=a_eq, b_eq=np.zeros(3), bounds=bounds, method="highs", **kwargs)
        assert s_max.status == 0
        s_star = 1.0 if s_max.x[-1] >= 1.0 - 1e-12 else max(0.0, s_max.x[-1] - 1e-10)
        return split_lp(problem, cap=cap, fixed_scale=s_star)
    res = linprog(cost, A_eq=a_eq, b_eq=np.zeros(3), bounds=bounds, method="highs", **kwargs)
    assert res.status == 0, res.message
    return res.x[:n] - res.x[n:2 * n], fixed_scale


# ---- the problem data ------------------------------------------------------------------------


def test_problem_uses_eq_19_directional_rates_and_the_flow_budget(arm, params) -> None:
    for q, xdot, prev in random_states(arm, 50, seed=1):
        p = step_problem(arm, q, xdot, params, prev)
        gp, gm = rates_by_hand(arm, q)
        np.testing.assert_allclose(p.g_plus, gp, rtol=1e-12)
        np.testing.assert_allclose(p.g_minus, gm, rtol=1e-12)
        np.testing.assert_allclose(p.jacobian, arm.position_jacobian(q), atol=1e-12)
        assert p.flow_budget == pytest.approx(flow_budget_by_hand(params), rel=1e-15)
        qd = np.random.default_rng(2).normal(size=arm.n)
        assert p.flow(qd) == pytest.approx(flow_by_hand(arm, q, qd), rel=1e-12)


def test_boxes_keep_every_joint_inside_its_limits_and_brake_before_them(arm, params) -> None:
    cfg = params.optimal
    dt, margin, a = params.dt, cfg.joint_limit_margin, cfg.limit_deceleration
    for q, xdot, prev in random_states(arm, 200, seed=3):
        p = step_problem(arm, q, xdot, params, prev)
        assert np.all(p.lower <= 0.0) and np.all(p.upper >= 0.0)
        assert np.all(p.upper <= arm.velocity_limits) and np.all(-p.lower <= arm.velocity_limits)
        inside = (q >= arm.lower + margin) & (q <= arm.upper - margin)
        # one step at the bound stays within the margin-shrunk limits
        assert np.all((q + p.upper * dt)[inside] <= arm.upper[inside] - margin + 1e-12)
        assert np.all((q + p.lower * dt)[inside] >= arm.lower[inside] + margin - 1e-12)
        # and a joint at its bound can still stop in time braking at `a` (simulated, not the
        # closed form): v, v - a dt, v - 2 a dt, ... covers no more than the distance left.
        for i in np.flatnonzero(inside):
            v, travelled = float(p.upper[i]), 0.0
            while v > 0.0:
                travelled += v * dt
                v -= a * dt
            assert travelled <= (arm.upper[i] - margin - q[i]) + 1e-9


def test_braking_speed_is_the_largest_speed_that_stops_in_time() -> None:
    a, dt = 1.5, 0.01

    def travel(v: float) -> float:  # v, v - a dt, ... summed step by step
        out = 0.0
        while v > 0.0:
            out += v * dt
            v -= a * dt
        return out

    for d in np.linspace(0.0, 0.5, 101):
        v = float(braking_speed(np.array([d]), a, dt)[0])
        assert travel(v) <= d + 1e-12
        assert d < a * dt * dt or travel(v + 2 * a * dt) > d  # and it is not far from the largest


# ---- optimality ------------------------------------------------------------------------------


def test_unsmoothed_optimum_matches_linprog_on_the_split_lp_at_1000_states(arm, params) -> None:
    """rho = 0: the method is exactly the LP; its s and flow equal linprog's (the cap binds at
    some states: Q_f 15 L/min and speeds up to 0.8 m/s)."""
    p = with_optimal(dataclasses.replace(params, q_f=15 * LPM, q_max=17 * LPM),
                     smoothness_weight=0.0, time_budget=1.0)
    capped = 0
    for q, xdot, _ in random_states(arm, N_STATES, seed=4):
        res = resolve(arm, q, xdot, "optimal", p)
        assert not res.fallback
        problem = step_problem(arm, q, xdot, p)
        qd_lp, s_lp = split_lp(problem)
        assert res.scale == pytest.approx(s_lp, abs=1e-7)
        lp_flow = problem.flow(qd_lp)
        got = res.demand_flow_after - p.q_leak
        assert got == pytest.approx(flow_by_hand(arm, q, res.qdot), rel=1e-9, abs=1e-15)
        assert got <= lp_flow * (1 + 1e-6) + 1e-12 and got >= lp_flow * (1 - 1e-6) - 1e-12
        capped += s_lp < 1.0
    assert 50 < capped < N_STATES - 50  # both regimes were exercised


def test_smoothed_optimum_has_a_kkt_certificate_at_1000_states(arm, params) -> None:
    """For the convex QP, KKT is sufficient: find multipliers (free for J q_dot = s xdot,
    >= 0 for active bounds and the flow cap) that make the gradient vanish."""
    p = with_optimal(dataclasses.replace(params, q_f=15 * LPM, q_max=17 * LPM), time_budget=1.0)
    for q, xdot, prev in random_states(arm, N_STATES, seed=5):
        res = resolve(arm, q, xdot, "optimal", p, previous=prev)
        problem = step_problem(arm, q, xdot, p, prev)
        n, s = problem.n, res.scale
        x = problem.split(res.qdot, s)
        m = problem.matrices()
        grad = m.hessian @ x + m.gradient
        cols, lower, upper = [m.a_eq.T], [-np.inf] * 3, [np.inf] * 3
        tol = 1e-7
        for i in range(2 * n + 1):  # active simple bounds: e_i (upper), -e_i (lower)
            at_upper, at_lower = x[i] >= m.ub[i] - tol, x[i] <= m.lb[i] + tol
            if not (at_upper or at_lower):
                continue
            e = np.zeros(2 * n + 1)
            e[i] = 1.0 if at_upper else -1.0
            cols.append(e.reshape(-1, 1))
            lower.append(-np.inf if at_upper and at_lower else 0.0)  # lb = ub: a fixed variable
            upper.append(np.inf)
        if float((m.c_ineq @ x)[0]) >= m.c_max[0] - tol:
            cols.append(m.c_ineq.T)
            lower.append(0.0)
            upper.append(np.inf)
        fit = lsq_linear(np.hstack(cols), -grad, bounds=(lower, upper), method="bvls", tol=1e-14)
        assert np.max(np.abs(np.hstack(cols) @ fit.x + grad)) < 1e-5 * max(1.0, np.abs(grad).max())


def test_smoothed_optimum_is_no_worse_than_the_lp_vertex_in_its_own_objective(arm, params) -> None:
    p = with_optimal(params, time_budget=1.0)
    for q, xdot, prev in random_states(arm, 300, seed=6):
        res = resolve(arm, q, xdot, "optimal", p, previous=prev)
        problem = step_problem(arm, q, xdot, p, prev)
        qd_lp, s_lp = split_lp(problem)
        # to the solver's accuracy on s: W s is ~1e4, and s is exact to ~1e-12 when rho is small
        # (the turn-rate scaling, optimal.turn_scaled_smoothness, lowers it on these random
        # previous commands), so 1e-9 relative
        lp = problem.objective(qd_lp, s_lp)
        assert problem.objective(res.qdot, res.scale) <= lp + 1e-9 * max(1.0, abs(lp))
        # and the LP is the least flow: smoothing can only cost flow
        if res.scale == pytest.approx(s_lp, abs=1e-9):
            assert problem.flow(res.qdot) >= problem.flow(qd_lp) * (1 - 1e-7) - 1e-13


# ---- constraints -----------------------------------------------------------------------------


@pytest.mark.parametrize("q_f_lpm", [25.0, 15.0])
def test_constraints_hold_task_cap_and_boxes(arm, params, q_f_lpm) -> None:
    p = dataclasses.replace(params, q_f=q_f_lpm * LPM, q_max=(q_f_lpm + 2) * LPM)
    full = 0
    for q, xdot, prev in random_states(arm, 500, seed=7, speed=(0.02, 1.0)):
        res = resolve(arm, q, xdot, "optimal", p, previous=prev)
        jac = arm.position_jacobian(q)
        assert 0.0 <= res.scale <= 1.0 and res.flow_scale == res.scale
        if res.scale == 1.0:
            full += 1
            assert np.max(np.abs(jac @ res.qdot - xdot)) <= 1e-8
        else:  # direction kept (eq 24 analogue)
            assert np.max(np.abs(jac @ res.qdot - res.scale * xdot)) <= 1e-8
        flow = flow_by_hand(arm, q, res.qdot)
        assert flow <= flow_budget_by_hand(p) * (1 + 1e-9)
        assert res.demand_flow_after == pytest.approx(flow + p.q_leak, rel=1e-12)
        problem = step_problem(arm, q, xdot, p, prev)
        assert np.all(res.qdot >= problem.lower) and np.all(res.qdot <= problem.upper)
        assert np.all(np.abs(res.qdot) <= arm.velocity_limits)
        assert arm.within_limits(q + res.qdot * p.dt) or not arm.within_limits(q)
    assert full > 100


def test_idle_command_holds_still(arm, params) -> None:
    res = resolve(arm, np.radians([0, -30, 0, 60, 0, 0, 0]), np.zeros(3), "optimal", params,
                  previous=np.full(7, 0.3))
    assert np.all(res.qdot == 0.0) and res.demand_flow_after == pytest.approx(params.q_leak)


def test_demand_before_is_the_pseudo_inverse_demand(arm, params) -> None:
    for q, xdot, prev in random_states(arm, 50, seed=8):
        opt = resolve(arm, q, xdot, "optimal", params, previous=prev)
        pinv = resolve(arm, q, xdot, "pseudo_inverse", params)
        assert opt.demand_flow_before == pytest.approx(pinv.demand_flow_before, rel=1e-12)


# ---- fallback and determinism ------------------------------------------------------------------


def broken_solver(problem: qpsolvers.Problem, **kwargs: object) -> qpsolvers.Solution:
    raise RuntimeError("forced failure")  # a foreign error: the boundary must wrap it


def nan_solver(problem: qpsolvers.Problem, **kwargs: object) -> qpsolvers.Solution:
    sol = qpsolvers.Solution(problem)
    sol.found, sol.x = True, np.full(problem.q.shape[0], np.nan)
    return sol


def not_found_solver(problem: qpsolvers.Problem, **kwargs: object) -> qpsolvers.Solution:
    return qpsolvers.Solution(problem)  # found = None: no point


@pytest.mark.parametrize("solver", [broken_solver, nan_solver, not_found_solver])
def test_solver_failure_falls_back_to_the_paper_method(arm, params, solver) -> None:
    method = OptimalMethod(qp_solve=solver)
    paper = get_method("anti_saturation_flow_optimization")
    for q, xdot, prev in random_states(arm, 20, seed=9):
        res = method.solve(arm, q, xdot, params, prev)
        ref = paper.solve(arm, q, xdot, params, prev)
        assert res.fallback and res.method == "optimal"
        np.testing.assert_array_equal(res.qdot, ref.qdot)
        assert np.all(np.isfinite(res.qdot))


def test_an_unknown_solver_name_is_a_solver_error_not_a_crash(arm, params) -> None:
    problem = step_problem(arm, np.radians([0, -30, 0, 60, 0, 0, 0]), np.array([0, 0.2, 0]),
                           params)
    with pytest.raises(SolverError, match="unknown QP solver 'osqp'.*available: daqp"):
        solve_qp(problem.matrices(), "osqp", primal_start=None, max_iterations=10)


def test_the_qp_boundary_passes_the_configured_settings_and_the_warm_start(arm, params) -> None:
    """qpsolvers gets the problem of `step_problem`, the config's solver and its settings."""
    seen: list[dict[str, object]] = []

    def spy(problem: qpsolvers.Problem, **kwargs: object) -> qpsolvers.Solution:
        seen.append({"problem": problem, **kwargs})
        return qpsolvers.solve_problem(problem, **kwargs)

    q, xdot, prev = next(iter(random_states(arm, 1, seed=4)))
    res = OptimalMethod(qp_solve=spy).solve(arm, q, xdot, params, prev)
    assert not res.fallback and len(seen) == 1
    call = seen[0]
    assert call["solver"] == "daqp" and call["iter_limit"] == params.optimal.max_iterations
    assert call["eps_prox"] == -1.0 and call["primal_tol"] == 1e-10
    problem = step_problem(arm, q, xdot, params, prev)
    m = problem.matrices()
    np.testing.assert_array_equal(call["problem"].A, m.a_eq)
    np.testing.assert_array_equal(call["problem"].G, m.c_ineq)
    np.testing.assert_array_equal(call["initvals"], problem.split(prev, 1.0))
    # the answer is the same as DAQP's own, called directly on the stacked problem
    nx, n_eq = m.gradient.shape[0], m.a_eq.shape[0]
    a = np.vstack([m.a_eq, m.c_ineq])
    upper = np.concatenate([m.ub, m.b_eq, m.c_max])
    lower = np.concatenate([m.lb, m.b_eq, np.full(m.c_max.shape[0], -1e30)])
    sense = np.zeros(upper.shape[0], dtype=np.int32)
    sense[nx:nx + n_eq] = 5
    x, _, flag, _ = daqp.solve(m.hessian, m.gradient, a, upper, lower, sense, eps_prox=-1.0,
                               primal_tol=1e-10, primal_start=problem.split(prev, 1.0))
    assert flag == 1
    np.testing.assert_allclose(res.qdot, np.clip(x[:7] - x[7:14], problem.lower, problem.upper),
                               rtol=0, atol=1e-12)


def test_iteration_cap_and_time_budget_fall_back_and_are_counted(arm, params) -> None:
    q = np.radians([0, -30, 0, 60, 0, 0, 0])
    xdot = np.array([0.0, 0.3, 0.2])
    capped = with_optimal(params, max_iterations=1)
    assert resolve(arm, q, xdot, "optimal", capped).fallback
    resolver = Resolver(arm, "optimal", with_optimal(params, time_budget=1e-12))
    for _ in range(5):
        assert resolver.step(q, xdot).fallback
    assert resolver.fallback_count == 5
    healthy = Resolver(arm, "optimal", with_optimal(params, time_budget=1.0))
    for _ in range(5):
        assert not healthy.step(q, xdot).fallback
    assert healthy.fallback_count == 0


def test_a_zero_time_budget_never_falls_back_on_time(arm, params, monkeypatch) -> None:
    """time_budget 0 (lock-step experiments): only the deterministic iteration cap applies."""
    q = np.radians([0, -30, 0, 60, 0, 0, 0])
    xdot = np.array([0.0, 0.3, 0.2])
    clock = iter(range(0, 10**6, 7))  # every thread_time() call: 7 s later than the last
    monkeypatch.setattr("hydroarm_control.resolution.optimal.time.thread_time",
                        lambda: float(next(clock)))
    assert resolve(arm, q, xdot, "optimal", with_optimal(params, time_budget=1e-3)).fallback
    assert not resolve(arm, q, xdot, "optimal", with_optimal(params, time_budget=0.0)).fallback


def test_same_inputs_give_identical_outputs(arm, params) -> None:
    p = with_optimal(params, time_budget=1.0)
    for q, xdot, prev in random_states(arm, 100, seed=10):
        a = resolve(arm, q, xdot, "optimal", p, previous=prev)
        b = resolve(arm, q, xdot, "optimal", p, previous=prev)
        np.testing.assert_array_equal(a.qdot, b.qdot)
        assert a.scale == b.scale
    runs = [run_circle(arm, "optimal", params=p, duration=2.0) for _ in range(2)]
    np.testing.assert_array_equal(runs[0].qdot, runs[1].qdot)


# ---- the lower bound ---------------------------------------------------------------------------


def epigraph_bound(arm, q, xdot, dt) -> float | None:
    """min sum t_i s.t. t_i >= G+_i q_dot_i, t_i >= -G-_i q_dot_i, J q_dot = xdot, one-step boxes
    written out here (interior point, not the simplex the library uses). None: infeasible."""
    n = arm.n
    gp, gm = rates_by_hand(arm, q)
    vmax = arm.velocity_limits
    lo = np.clip((arm.lower - q) / dt, -vmax, 0.0)
    hi = np.clip((arm.upper - q) / dt, 0.0, vmax)
    cost = np.concatenate([np.zeros(n), np.ones(n)])
    a_ub = np.vstack([np.hstack([np.diag(gp), -np.eye(n)]), np.hstack([-np.diag(gm), -np.eye(n)])])
    a_eq = np.hstack([arm.position_jacobian(q), np.zeros((3, n))])
    bounds = list(zip(lo, hi, strict=True)) + [(0.0, None)] * n
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(2 * n), A_eq=a_eq, b_eq=xdot, bounds=bounds,
                  method="highs-ipm")
    return None if res.status == 2 else float(res.fun)


def test_lower_bound_matches_an_independent_epigraph_lp(arm, params) -> None:
    checked = 0
    for q, xdot, _ in random_states(arm, 300, seed=11, speed=(0.02, 0.6)):
        ref = epigraph_bound(arm, q, xdot, params.dt)
        sol = flow_lower_bound_solution(arm, q, xdot, params)
        if ref is None:
            assert sol.scale < 1.0
            continue
        checked += 1
        assert sol.scale == 1.0
        assert sol.demand_flow == pytest.approx(ref + params.q_leak, rel=1e-6, abs=1e-12)
        assert flow_lower_bound(arm, q, xdot, params) == sol.demand_flow
        np.testing.assert_allclose(arm.position_jacobian(q) @ sol.qdot, xdot, atol=1e-9)
    assert checked > 250


def test_no_method_uses_less_flow_than_the_bound(arm, params) -> None:
    p = with_optimal(params, time_budget=1.0)
    for q, xdot, prev in random_states(arm, 200, seed=12, speed=(0.02, 0.4)):
        bound = flow_lower_bound_solution(arm, q, xdot, p)
        if bound.scale < 1.0:
            continue
        for name in ("optimal", "pseudo_inverse", "flow_optimization"):
            res = resolve(arm, q, xdot, name, p, previous=prev)
            step_ok = arm.within_limits(q + res.qdot * p.dt) and np.all(
                np.abs(res.qdot) <= arm.velocity_limits)
            if res.scale == 1.0 and step_ok:
                assert res.demand_flow_after >= bound.demand_flow * (1 - 1e-7)


# ---- the circle (Section 4.2 supply, kinematic) -------------------------------------------------


def test_circle_keeps_joint_limits_and_cuts_flow_20_percent_below_pinv(arm, params) -> None:
    opt = run_circle(arm, "optimal", params=params, duration=12.0)
    pinv = run_circle(arm, "pseudo_inverse", params=params, duration=12.0)
    margin = params.optimal.joint_limit_margin
    assert opt.worst_limit_margin >= margin - 1e-9
    assert opt.average_demand_flow <= 0.8 * pinv.average_demand_flow
    assert np.all(opt.demand_flow <= (flow_budget_by_hand(params) + params.q_leak) * (1 + 1e-9))


# ---- config ------------------------------------------------------------------------------------


def test_optimal_config_is_parsed_in_si_and_rejects_bad_values() -> None:
    cfg = load_config().optimal
    assert cfg.flow_reference == pytest.approx(25.0 * LPM)
    assert cfg.joint_limit_margin == pytest.approx(math.radians(1.0))
    assert cfg.limit_deceleration == pytest.approx(math.radians(90.0))
    assert cfg.time_budget == pytest.approx(5e-3)
    root = read_yaml(load_config().source)
    data = dict(root.data)
    for key, bad in [("solver", "proxsuite"), ("scale_weight", 0.0), ("max_iterations", 0),
                     ("limit_deceleration_deg_s2", -1.0)]:
        data["optimal"] = {**root.data["optimal"], key: bad}
        with pytest.raises(ConfigError, match=f"optimal.{key}"):
            parse_config(type(root)(data))
    data["optimal"] = {k: v for k, v in root.data["optimal"].items() if k != "solver"}
    with pytest.raises(ConfigError, match="optimal.solver"):
        parse_config(type(root)(data))
