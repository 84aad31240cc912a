"""The `preview` QP's fixed structure and persistent solver (resolution/preview_qp.py), and the
move limits (docs/preview.md, "Roughness").

Independent checks: scipy's own COO -> CSC assembly, the block-banded stage structure the
multistage KKT solver relies on, a different QP algorithm (DAQP, dense dual active set) on the
very QPs the persistent PIQP solver was `update`d with, and the joint accelerations computed
from the commands and the plans' knots themselves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
from scipy.optimize import linprog

from hydroarm_control.kinematic_loop import run_circle
from hydroarm_control.model import ArmModel
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution import ResolutionParams, Resolver, get_method
from hydroarm_control.resolution.preview import PreviewSettings
from hydroarm_control.resolution.preview_qp import HorizonLayout, HorizonQP, HorizonSolver, Pattern
from test.resolution.preview_cases import path_ahead, with_preview


def _capture(arm: ArmModel, steps: int, every: int) -> list[tuple[HorizonQP, np.ndarray]]:
    """The horizon QPs of a circle run and the persistent solver's answers to them."""
    dt = arm.config.planner.control_period
    reach = PreviewSettings.from_config(arm.config.preview).horizon(dt)
    circle = CircleTarget.from_config(arm.config.planner)
    planner = PotentialFieldPlanner.from_config(arm.config.planner)
    resolver = Resolver(arm, "preview")
    captured: list[tuple[HorizonQP, np.ndarray]] = []
    solve = HorizonSolver.solve

    def spy(self: HorizonSolver, qp: HorizonQP) -> np.ndarray:
        x = solve(self, qp)
        captured.append((qp, x))
        return x

    q = np.array(arm.config.planner.start_joints)
    x = arm.tool_position(q)
    HorizonSolver.solve = spy  # type: ignore[method-assign]
    try:
        for k in range(steps):
            xdot = planner.velocity(circle.point(k * dt), x)
            res = resolver.step(q, xdot, preview=path_ahead(arm, k * dt, x, reach))
            q = q + res.qdot * dt
            x = arm.tool_position(q)
    finally:
        HorizonSolver.solve = solve  # type: ignore[method-assign]
    assert resolver.memory.fallbacks == 0
    return captured[::every]


def test_pattern_is_scipy_assembly() -> None:
    """Random triplets with duplicates: the fixed pattern's matrix is scipy's COO sum, and its
    upper form is the upper triangle of the symmetric sum."""
    rng = np.random.default_rng(3)
    rows = rng.integers(0, 30, 400)
    cols = rng.integers(0, 30, 400)
    pat = Pattern.of(rows, cols, (30, 30))
    sym_r, sym_c = np.concatenate([rows, cols]), np.concatenate([cols, rows])
    upper = Pattern.of(sym_r, sym_c, (30, 30), upper=True)
    for _ in range(3):
        v = rng.normal(size=400)
        want = sp.coo_matrix((v, (rows, cols)), shape=(30, 30)).toarray()
        assert np.allclose(pat.matrix(v).toarray(), want)
        full = want + want.T
        assert np.allclose(upper.matrix(np.concatenate([v, v])).toarray(), np.triu(full))
    # an explicit zero keeps its place: the pattern (what the solver's update needs) is fixed
    assert pat.matrix(np.zeros(400)).nnz == pat.nnz


@pytest.mark.parametrize("rates", [False, True])
def test_stage_structure_is_block_banded(rates: bool) -> None:
    """The variables lie by stage in index order (interval j's, then j+1's, the scale s last),
    and every row of A and G and every entry of P couples at most two consecutive stages and
    s: the block-tridiagonal-with-arrow shape that PIQP's multistage KKT solver factorises."""
    lay = HorizonLayout.build(7, 20, rate_rows=19 if rates else 0, step_rows=rates)
    assert lay.ineq.shape[0] == 20 + (19 * 7 + 2 * 7 if rates else 0)
    stage = np.full(lay.nv, -1)
    for j in range(lay.hh):
        stage[lay.up[j]] = stage[lay.um[j]] = stage[lay.dq[j]] = j
        if j >= 1:
            stage[lay.e[j - 1]] = j
    stage[lay.sig] = 0
    assert np.count_nonzero(stage < 0) == 1 and stage[lay.s] == -1  # s alone is outside
    # by stage in index order, s last: the blocks the multistage solver finds
    assert lay.s == lay.nv - 1 and np.all(np.diff(stage[:-1]) >= 0)
    for pat in (lay.eq, lay.ineq, lay.hess):
        m = pat.matrix(np.ones(pat.keep.shape[0])).tocsr()
        for r in range(m.shape[0]):
            st = stage[m.indices[m.indptr[r]:m.indptr[r + 1]]]
            st = st[st >= 0]
            if st.size:
                assert st.max() - st.min() <= 1, (r, st)


def test_persistent_solver_equals_an_independent_algorithm(arm: ArmModel) -> None:
    """The QPs the persistent PIQP solver was `update`d with along the circle (its pattern and
    factorisation reused), solved afresh by DAQP (a dense dual active-set method): the same
    optimum, so no stale value survives an update."""
    cfg = arm.config.preview
    assert cfg is not None
    lay = HorizonLayout.build(arm.n, cfg.knots,
                              cfg.knots - 1 if cfg.acceleration_limit > 0.0 else 0,
                              cfg.step_acceleration > 0.0)
    worst_obj, worst_qdot = 0.0, 0.0
    captured = _capture(arm, 120, 12)
    assert len(captured) == 10
    for qp, x in captured:
        g, h = qp.one_sided()
        ref = qpsolvers.solve_qp(qp.hessian().toarray(), qp.c, g.toarray(), h,
                                 qp.a_eq.toarray(), qp.b_eq, qp.lb, qp.ub, solver="daqp")
        assert ref is not None
        assert float(np.max(np.abs(qp.a_eq @ x - qp.b_eq))) < 1e-6
        assert float(np.max(g @ x - h)) < 1e-6
        ob, ob_ref = qp.objective(x), qp.objective(ref)
        worst_obj = max(worst_obj, abs(ob - ob_ref) / max(1.0, abs(ob_ref)))
        worst_qdot = max(worst_qdot, float(np.max(np.abs(
            (x[lay.up[0]] - x[lay.um[0]]) - (ref[lay.up[0]] - ref[lay.um[0]])))))
    assert worst_obj < 1e-6
    assert worst_qdot < 1e-4  # rad/s


def test_move_limits_keep_preview_no_rougher_than_optimal(arm: ArmModel) -> None:
    """Section 4.2 circle, one lap after 5 s: the largest step change of any joint's command
    (its peak acceleration times dt) is at most optimal's, and every plan's knots keep the
    plan's acceleration limit. Ablation: without the move limits the flow-saving plan
    accelerates a joint harder than optimal does (measured 1.39 against 0.90 deg/s)."""
    cfg = arm.config.preview
    assert cfg is not None and cfg.step_acceleration > 0.0 and cfg.acceleration_limit > 0.0
    dt = arm.config.planner.control_period
    lap = slice(500, 995)

    def roughness(method: str, model: ArmModel) -> float:
        run = run_circle(model, method, duration=10.0)
        return float(np.max(np.abs(np.diff(run.qdot[lap], axis=0))))

    opt = roughness("optimal", arm)
    assert roughness("preview", arm) <= opt + 1e-6
    assert roughness("preview", arm) <= cfg.step_acceleration * dt + 1e-6
    off = with_preview(arm, acceleration_limit=0.0, step_acceleration=0.0)
    assert roughness("preview", off) > 1.2 * opt


def test_plans_keep_their_acceleration_limit(arm: ArmModel) -> None:
    """The knots of every plan along the circle: velocities from the knot positions, their
    changes between intervals over the time between interval centres within the limit."""
    cfg = arm.config.preview
    assert cfg is not None
    dt = arm.config.planner.control_period
    reach = PreviewSettings.from_config(cfg).horizon(dt)
    circle = CircleTarget.from_config(arm.config.planner)
    planner = PotentialFieldPlanner.from_config(arm.config.planner)
    resolver = Resolver(arm, "preview")
    q = np.array(arm.config.planner.start_joints)
    x = arm.tool_position(q)
    worst = 0.0
    for k in range(200):
        xdot = planner.velocity(circle.point(k * dt), x)
        res = resolver.step(q, xdot, preview=path_ahead(arm, k * dt, x, reach))
        mem = resolver.memory
        assert mem.knot_q is not None and mem.knot_times is not None
        tau = mem.knot_times
        u = np.diff(mem.knot_q, axis=0) / np.diff(tau)[:, None]
        centre = np.diff(0.5 * (tau[1:] + tau[:-1]))
        worst = max(worst, float(np.max(np.abs(np.diff(u, axis=0)) / centre[:, None])))
        q = q + res.qdot * dt
        x = arm.tool_position(q)
    # the knots' q_1 is the applied step (exact), the rest the QP's answer (its tolerance)
    assert worst <= cfg.acceleration_limit * 1.001
    assert resolver.memory.fallbacks == 0


def test_step_limit_is_soft(arm: ArmModel) -> None:
    """A command jump the step-now limit cannot follow (the previous command 2.5 deg/s off on
    every joint, within optimal's acceleration box): the QP stays feasible (no fallback to
    optimal), the task is met at full speed (eq 13) and the step changes by more than the
    soft limit allows. That the limit could not be kept hard is checked on its own: no q_dot
    within it meets eq 13 at any speed (an LP)."""
    cfg = arm.config.preview
    assert cfg is not None
    dt = arm.config.planner.control_period
    params = ResolutionParams.from_config(arm.config)
    run = run_circle(arm, "optimal", duration=6.0)
    k = run.steps - 1
    q, xdot = run.q[k], run.xdot_command[k]
    previous = run.qdot[k - 1] + math.radians(2.5)
    ahead = path_ahead(arm, k * dt, run.position[k], PreviewSettings.from_config(cfg).horizon(dt))
    method = get_method("preview")
    res = method.solve_ahead(arm, q, xdot, params, previous, ahead,  # type: ignore[attr-defined]
                             method.new_memory())  # type: ignore[attr-defined]
    assert not res.fallback
    assert res.scale > 0.99
    assert float(np.max(np.abs(res.qdot - previous))) > 1.5 * cfg.step_acceleration * dt
    jac = arm.position_jacobian(q)
    assert float(np.max(np.abs(jac @ res.qdot - res.scale * xdot))) < 1e-7
    # J q_dot = s xdot, 0 <= s <= 1, |q_dot - previous| <= a dt: infeasible
    a_eq = np.hstack([jac, -xdot[:, None]])
    bounds = [(p - cfg.step_acceleration * dt, p + cfg.step_acceleration * dt)
              for p in previous] + [(0.0, 1.0)]
    lp = linprog(np.zeros(arm.n + 1), A_eq=a_eq, b_eq=np.zeros(3), bounds=bounds,
                 method="highs")
    assert lp.status == 2  # infeasible
