"""The `optimal` method (issue 7): solve time, QP solver candidates and the kinematic goals.

1. Speed, on the states of the Section 4.2 / 4.3 circle (the optimal method's own run, each step
   with its real previous q_dot): the QP solve alone (DAQP), the whole optimal step
   (`OptimalMethod.solve`: Jacobian, problem, solve, checks, Resolution) and, timed in the same
   run on the same states, the gradient-projection step of the paper (flow_optimization, eq 34)
   and anti_saturation_flow_optimization. Goal: solve median <= 200 us, p99 <= 1 ms.
2. Candidates: the same QPs given to the other solvers that happen to be installed (piqp,
   clarabel, highspy, osqp, proxsuite; none is a dependency), cold-started, with failures and the
   worst objective gap to DAQP. This is the evidence behind `optimal.solver: daqp`.
3. Goals of issue 7, kinematically (`run_circle`): flow vs pseudo_inverse and the share of the
   possible reduction captured (bound: `flow_lower_bound`), the share of the lost speed won back
   under saturation, position error, joint limits and the largest step change of q_dot.

    python -m bench optimal
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from hydroarm_control.kinematic_loop import CircleRun, run_circle
from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.resolution import ResolutionParams, get_method
from hydroarm_control.resolution.flow_lp import FlowProblem, QPMatrices
from hydroarm_control.resolution.optimal import flow_lower_bound, solve_qp, step_problem

DURATION = 30.0  # s of circle, as Section 4.2 (10 s to 40 s)
GOAL_MEDIAN_US = 200.0
GOAL_P99_US = 1000.0
CANDIDATE_STATES = 1000


def _us(samples: list[float]) -> tuple[float, float]:
    a = np.array(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def _supply(model: ArmModel, q_max_lpm: float, q_f_lpm: float) -> tuple[object, ResolutionParams]:
    cfg = model.config.with_hydraulics(q_max=q_max_lpm * LPM, q_f=q_f_lpm * LPM)
    return cfg, ResolutionParams.from_config(cfg)


def _problems(model: ArmModel, run: CircleRun, params: ResolutionParams) -> list[FlowProblem]:
    prev = [None] + [run.qdot[k - 1] for k in range(1, run.steps)]
    return [step_problem(model, run.q[k], run.xdot_command[k], params, prev[k])
            for k in range(run.steps)]


def time_steps(model: ArmModel, run: CircleRun, params: ResolutionParams) -> dict[str, float]:
    """Median and p99 [us] of the solve and of whole steps, interleaved per state."""
    problems = _problems(model, run, params)
    cfg = params.optimal
    methods = {name: get_method(name) for name in
               ("optimal", "flow_optimization", "anti_saturation_flow_optimization")}
    t_solve: list[float] = []
    t_step: dict[str, list[float]] = {name: [] for name in methods}
    for k, problem in enumerate(problems):
        m = problem.matrices()
        warm = problem.split(problem.previous, 1.0)
        t0 = time.perf_counter()
        solve_qp(m, cfg.solver, primal_start=warm, max_iterations=cfg.max_iterations)
        t_solve.append(time.perf_counter() - t0)
        prev = run.qdot[k - 1] if k else None
        for name, method in methods.items():
            t0 = time.perf_counter()
            method.solve(model, run.q[k], run.xdot_command[k], params, prev)
            t_step[name].append(time.perf_counter() - t0)
    out = {}
    out["solve_median"], out["solve_p99"] = _us(t_solve)
    for name, samples in t_step.items():
        out[f"{name}_median"], out[f"{name}_p99"] = _us(samples)
    return out


# ---- candidate solvers (optional packages) ---------------------------------------------------


def _candidates() -> dict[str, Callable[[QPMatrices], np.ndarray]]:
    found: dict[str, Callable[[QPMatrices], np.ndarray]] = {}
    try:
        import piqp

        def run_piqp(m: QPMatrices) -> np.ndarray:
            s = piqp.DenseSolver()
            s.settings.eps_abs, s.settings.eps_rel = 1e-9, 0.0
            s.setup(m.hessian, m.gradient, m.a_eq, m.b_eq, m.c_ineq, np.array([-np.inf]),
                    m.c_max, m.lb, m.ub)
            if s.solve() != piqp.PIQP_SOLVED:
                raise RuntimeError("piqp")
            return np.array(s.result.x)
        found["piqp"] = run_piqp
    except ImportError:
        pass
    try:
        import clarabel
        from scipy import sparse

        def run_clarabel(m: QPMatrices) -> np.ndarray:
            n = m.gradient.shape[0]
            a = np.vstack([m.a_eq, m.c_ineq, np.eye(n), -np.eye(n)])
            b = np.concatenate([m.b_eq, m.c_max, m.ub, -m.lb])
            st = clarabel.DefaultSettings()
            st.verbose = False
            cones = [clarabel.ZeroConeT(m.a_eq.shape[0]), clarabel.NonnegativeConeT(1 + 2 * n)]
            r = clarabel.DefaultSolver(sparse.csc_matrix(np.triu(m.hessian)), m.gradient,
                                       sparse.csc_matrix(a), b, cones, st).solve()
            if str(r.status) != "Solved":
                raise RuntimeError("clarabel")
            return np.array(r.x)
        found["clarabel"] = run_clarabel
    except ImportError:
        pass
    try:
        import highspy
        from scipy import sparse

        def run_highs(m: QPMatrices) -> np.ndarray:
            n = m.gradient.shape[0]
            h = highspy.Highs()
            h.setOptionValue("output_flag", False)
            lp = highspy.HighsLp()
            lp.num_col_, lp.num_row_ = n, m.a_eq.shape[0] + 1
            lp.col_cost_, lp.col_lower_, lp.col_upper_ = m.gradient, m.lb, m.ub
            lp.row_lower_ = np.concatenate([m.b_eq, [-highspy.kHighsInf]])
            lp.row_upper_ = np.concatenate([m.b_eq, m.c_max])
            a = sparse.csc_matrix(np.vstack([m.a_eq, m.c_ineq]))
            lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
            lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = (
                a.indptr, a.indices, a.data)
            hs = sparse.csc_matrix(np.tril(m.hessian))
            hes = highspy.HighsHessian()
            hes.dim_, hes.format_ = n, highspy.HessianFormat.kTriangular
            hes.start_, hes.index_, hes.value_ = hs.indptr, hs.indices, hs.data
            model = highspy.HighsModel()
            model.lp_, model.hessian_ = lp, hes
            h.passModel(model)
            h.run()
            if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
                raise RuntimeError("highs")
            return np.array(h.getSolution().col_value)
        found["highspy"] = run_highs
    except ImportError:
        pass
    try:
        import osqp
        from scipy import sparse

        def run_osqp(m: QPMatrices) -> np.ndarray:
            n = m.gradient.shape[0]
            a = np.vstack([m.a_eq, m.c_ineq, np.eye(n)])
            lo = np.concatenate([m.b_eq, [-np.inf], m.lb])
            hi = np.concatenate([m.b_eq, m.c_max, m.ub])
            s = osqp.OSQP()
            s.setup(sparse.csc_matrix(np.triu(m.hessian)), m.gradient, sparse.csc_matrix(a), lo,
                    hi, verbose=False, eps_abs=1e-8, eps_rel=0.0, polishing=True, max_iter=20000)
            r = s.solve()
            if r.info.status != "solved":
                raise RuntimeError("osqp")
            return np.array(r.x)
        found["osqp"] = run_osqp
    except ImportError:
        pass
    try:
        import proxsuite

        def run_prox(m: QPMatrices) -> np.ndarray:
            n = m.gradient.shape[0]
            qp = proxsuite.proxqp.dense.QP(n, m.a_eq.shape[0], 1, True)
            qp.settings.eps_abs, qp.settings.eps_rel, qp.settings.verbose = 1e-9, 0.0, False
            qp.init(m.hessian, m.gradient, m.a_eq, m.b_eq, m.c_ineq, np.array([-1e20]), m.c_max,
                    m.lb, m.ub)
            qp.solve()
            if qp.results.info.status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
                raise RuntimeError("proxsuite")
            return np.array(qp.results.x)
        found["proxsuite"] = run_prox
    except ImportError:
        pass
    return found


def compare_candidates(model: ArmModel, run: CircleRun, params: ResolutionParams) -> list[str]:
    problems = _problems(model, run, params)
    stride = max(1, len(problems) // CANDIDATE_STATES)
    problems = problems[::stride][:CANDIDATE_STATES]
    reference = []
    t_daqp = []
    for p in problems:
        m = p.matrices()
        t0 = time.perf_counter()
        x = solve_qp(m, "daqp", primal_start=None, max_iterations=1000)
        t_daqp.append(time.perf_counter() - t0)
        reference.append(p.objective(x[:p.n] - x[p.n:2 * p.n], float(x[-1])))
    med, p99 = _us(t_daqp)
    lines = [f"  {'daqp (cold)':14s} median {med:8.1f} us  p99 {p99:8.1f} us  fails    0  "
             f"(reference)"]
    for name, solve in _candidates().items():
        times, fails, gap = [], 0, 0.0
        for p, ref in zip(problems, reference, strict=True):
            m = p.matrices()
            t0 = time.perf_counter()
            try:
                x = solve(m)
            except Exception:  # noqa: BLE001 - a candidate's failure is a data point
                fails += 1
                times.append(time.perf_counter() - t0)
                continue
            times.append(time.perf_counter() - t0)
            qd, s = x[:p.n] - x[p.n:2 * p.n], float(x[-1])
            if p.violation(qd, s) > 1e-6:
                fails += 1
                continue
            gap = max(gap, (p.objective(qd, s) - ref) / max(1.0, abs(ref)))
        med, p99 = _us(times)
        lines.append(f"  {name:14s} median {med:8.1f} us  p99 {p99:8.1f} us  fails {fails:4d}  "
                     f"worst objective vs daqp {gap:+.1e}")
    return lines


# ---- kinematic goals -------------------------------------------------------------------------


def _max_step_change(run: CircleRun) -> float:
    return float(np.max(np.abs(np.diff(run.qdot, axis=0))))


def goals(model: ArmModel) -> list[str]:
    lines = []
    cfg, params = _supply(model, 26.5, 25.0)
    pinv = run_circle(model, "pseudo_inverse", params=params, config=cfg, duration=DURATION)
    opt = run_circle(model, "optimal", params=params, config=cfg, duration=DURATION)
    bound_pinv = float(np.mean([flow_lower_bound(model, q, x, params)
                                for q, x in zip(pinv.q[:-1], pinv.xdot_command, strict=True)]))
    bound_opt = float(np.mean([flow_lower_bound(model, q, x, params)
                               for q, x in zip(opt.q[:-1], opt.xdot_command, strict=True)]))
    q_pi, q_op = pinv.average_demand_flow, opt.average_demand_flow
    red = 1.0 - q_op / q_pi
    cap_pinv = (q_pi - q_op) / (q_pi - bound_pinv)
    cap_own = (q_pi - q_op) / (q_pi - bound_opt)
    lines.append(f"  Q_max 26.5 / Q_f 25 L/min: avg demand pinv {q_pi / LPM:.3f}, optimal "
                 f"{q_op / LPM:.3f} L/min -> {red * 100:.1f} % lower "
                 f"[{'PASS' if red >= 0.2 else 'FAIL'} >= 20 %]")
    lines.append(f"    bound (flow_lower_bound) on pinv's states {bound_pinv / LPM:.3f}, on the "
                 f"optimal's {bound_opt / LPM:.3f} L/min -> captured {cap_pinv * 100:.1f} % / "
                 f"{cap_own * 100:.1f} % [{'PASS' if min(cap_pinv, cap_own) >= 0.8 else 'FAIL'}"
                 f" >= 80 %]")
    lines.append(_limits_and_jumps(opt, pinv, params))
    cfg, params = _supply(model, 17.0, 15.0)
    runs = {name: run_circle(model, name, params=params, config=cfg, duration=DURATION)
            for name in ("pseudo_inverse", "anti_saturation", "anti_saturation_flow_optimization",
                         "optimal")}
    cfg_u, params_u = _supply(model, 62.0, 60.0)
    v_u = run_circle(model, "pseudo_inverse", params=params_u, config=cfg_u,
                     duration=DURATION).average_endpoint_speed
    v_as = runs["anti_saturation"].average_endpoint_speed
    asfo, opt = runs["anti_saturation_flow_optimization"], runs["optimal"]
    won = (opt.average_endpoint_speed - v_as) / (v_u - v_as)
    won_asfo = (asfo.average_endpoint_speed - v_as) / (v_u - v_as)
    e_opt, e_asfo = float(np.mean(opt.tracking_error)), float(np.mean(asfo.tracking_error))
    lines.append(f"  Q_max 17 / Q_f 15 L/min: v_unsat {v_u * 1e3:.1f}, v_AS {v_as * 1e3:.1f}, "
                 f"v_ASFO {asfo.average_endpoint_speed * 1e3:.1f}, v_opt "
                 f"{opt.average_endpoint_speed * 1e3:.1f} mm/s -> won back {won * 100:.1f} % "
                 f"(ASFO {won_asfo * 100:.1f} %) [{'PASS' if won >= 0.75 else 'FAIL'} >= 75 %]")
    lines.append(f"    mean |x_t - x_c|: optimal {e_opt * 1e3:.2f} mm, ASFO {e_asfo * 1e3:.2f} mm "
                 f"[{'PASS' if e_opt < e_asfo else 'FAIL'} lower]")
    lines.append(_limits_and_jumps(opt, runs["pseudo_inverse"], params))
    return lines


def _limits_and_jumps(opt: CircleRun, pinv: CircleRun, params: ResolutionParams) -> str:
    jo, jp = _max_step_change(opt), _max_step_change(pinv)
    margin = math.degrees(opt.worst_limit_margin)
    return (f"    worst joint-limit margin {margin:.3f} deg [{'PASS' if margin >= 0 else 'FAIL'}"
            f" never violated]; largest |q_dot step| optimal {jo:.4f}, pinv {jp:.4f} rad/s "
            f"[{'PASS' if jo <= jp else 'FAIL'} <=]")


def main() -> int:
    model = ArmModel.from_config()
    print(f"optimal method, solver {model.config.optimal.solver}; circle task {DURATION:g} s "
          f"kinematic (run_circle), states = the optimal method's own run")
    for q_max, q_f in ((26.5, 25.0), (17.0, 15.0)):
        cfg, params = _supply(model, q_max, q_f)
        run = run_circle(model, "optimal", params=params, config=cfg, duration=DURATION)
        t = time_steps(model, run, params)
        ok = t["solve_median"] <= GOAL_MEDIAN_US and t["solve_p99"] <= GOAL_P99_US
        print(f"Q_max {q_max:g} / Q_f {q_f:g} L/min, {run.steps} steps:")
        print(f"  QP solve (daqp)                    median {t['solve_median']:7.1f} us  "
              f"p99 {t['solve_p99']:7.1f} us  [{'PASS' if ok else 'FAIL'} <= "
              f"{GOAL_MEDIAN_US:g} / {GOAL_P99_US:g} us]")
        for name in ("optimal", "flow_optimization", "anti_saturation_flow_optimization"):
            print(f"  step {name:30s}  median {t[name + '_median']:7.1f} us  "
                  f"p99 {t[name + '_p99']:7.1f} us")
        if q_max == 17.0:
            print("  candidates on the same QPs (cold start):")
            for line in compare_candidates(model, run, params):
                print(line)
    print("issue 7 goals, kinematic:")
    for line in goals(model):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

