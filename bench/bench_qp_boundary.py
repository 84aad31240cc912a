"""The QP boundary of the `optimal` method: qpsolvers' DAQP interface against the direct call.

Issue 16 item 6: is qpsolvers (the common QP interface of pink and mink) cheap enough to be the
boundary, against a DAQP solve of ~23 us? On the QPs of the Section 4.2 and 4.3 circles (the
optimal method's own run, each step with its real previous q_dot, as `bench optimal`), each QP is
solved, interleaved and warm-started the same way, by

- `direct daqp.solve`: the hand-written call the method used before (the matrices stacked
  here, bounds first, then the equality rows, then the flow row; the same settings);
- `optimal.solve_qp`: the method's boundary, `qpsolvers.solve_problem(Problem(...),
  solver="daqp", ...)` with the settings of `OPTIMAL_SOLVERS`;
- `qpsolvers.solve_qp`: qpsolvers' one-call form;

and the medians and p99 of the wall time and the largest difference of the solutions are printed,
with the whole `optimal` step on the same states for scale.

    python -m bench qp_boundary
"""

from __future__ import annotations

import time

import daqp
import numpy as np
import qpsolvers

from hydroarm_control.kinematic_loop import run_circle
from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.model.config import OPTIMAL_SOLVERS
from hydroarm_control.resolution import ResolutionParams, get_method
from hydroarm_control.resolution.flow_lp import QPMatrices
from hydroarm_control.resolution.optimal import solve_qp, step_problem

DURATION = 10.0  # s of circle per supply
REPS = 3  # every QP is solved this many times by each path (interleaved); the median counts


SETTINGS = dict(OPTIMAL_SOLVERS["daqp"].options)


def direct(m: QPMatrices, warm: np.ndarray | None, iters: int) -> np.ndarray:
    """One daqp.solve call on the stacked problem (the wrapper qpsolvers replaced)."""
    nx, n_eq = m.gradient.shape[0], m.a_eq.shape[0]
    a = np.vstack([m.a_eq, m.c_ineq])
    upper = np.concatenate([m.ub, m.b_eq, m.c_max])
    lower = np.concatenate([m.lb, m.b_eq, np.full(m.c_max.shape[0], -1e30)])
    sense = np.zeros(upper.shape[0], dtype=np.int32)
    sense[nx:nx + n_eq] = 5  # equality rows
    kwargs: dict[str, object] = {"iter_limit": iters, **SETTINGS}
    if warm is not None:
        kwargs["primal_start"] = warm
    x, _, flag, _ = daqp.solve(m.hessian, m.gradient, a, upper, lower, sense, **kwargs)
    if flag != 1:
        raise RuntimeError(f"daqp exit flag {flag}")
    return np.asarray(x, dtype=np.float64)


def boundary(m: QPMatrices, warm: np.ndarray | None, iters: int) -> np.ndarray:
    return solve_qp(m, "daqp", primal_start=warm, max_iterations=iters)


def one_call(m: QPMatrices, warm: np.ndarray | None, iters: int) -> np.ndarray:
    x = qpsolvers.solve_qp(m.hessian, m.gradient, m.c_ineq, m.c_max, m.a_eq, m.b_eq, m.lb, m.ub,
                           solver="daqp", initvals=warm, iter_limit=iters, **SETTINGS)
    if x is None:
        raise RuntimeError("qpsolvers/daqp: no solution")
    return np.asarray(x)


PATHS = {"direct daqp.solve": direct, "optimal.solve_qp": boundary,
         "qpsolvers.solve_qp": one_call}


def measure(model: ArmModel, q_max_lpm: float, q_f_lpm: float) -> None:
    cfg = model.config.with_hydraulics(q_max=q_max_lpm * LPM, q_f=q_f_lpm * LPM)
    params = ResolutionParams.from_config(cfg)
    run = run_circle(model, "optimal", params=params, duration=DURATION, config=cfg)
    iters = params.optimal.max_iterations
    paths = PATHS
    method = get_method("optimal")
    step_times: list[float] = []
    times: dict[str, list[float]] = {name: [] for name in paths}
    worst = {name: 0.0 for name in paths}
    failures = {name: 0 for name in paths}
    for k in range(run.steps):
        prev = run.qdot[k - 1] if k else None
        problem = step_problem(model, run.q[k], run.xdot_command[k], params, prev)
        m = problem.matrices()
        warm = problem.split(problem.previous, 1.0)
        x_ref = None
        t0 = time.perf_counter()
        method.solve(model, run.q[k], run.xdot_command[k], params, prev)
        step_times.append(time.perf_counter() - t0)
        for _ in range(REPS):
            for name, solve in paths.items():
                t0 = time.perf_counter()
                try:
                    x = solve(m, warm, iters)
                except Exception:  # noqa: BLE001 - counted, the benchmark goes on
                    failures[name] += 1
                    continue
                times[name].append(time.perf_counter() - t0)
                if x_ref is None:
                    x_ref = x
                worst[name] = max(worst[name], float(np.max(np.abs(x - x_ref))))
    base = float(np.median(times["direct daqp.solve"])) * 1e6
    print(f"  Q_max {q_max_lpm:g} / Q_f {q_f_lpm:g} L/min, {run.steps} QPs x {REPS}:")
    for name, samples in times.items():
        us = np.array(samples) * 1e6
        med = float(np.median(us))
        print(f"    {name:26s} median {med:6.1f} us  p99 {np.percentile(us, 99):6.1f} us"
              f"  overhead {med - base:+6.1f} us ({med / base:4.2f}x)  max |x - x_direct| "
              f"{worst[name]:.2e}  failures {failures[name]}")
    print(f"    {'whole optimal step':26s} median {np.median(step_times) * 1e6:6.1f} us "
          "(Jacobian, problem, solve through optimal.solve_qp, checks)")


def main() -> int:
    model = ArmModel.from_config()
    for q_max, q_f in ((26.5, 25.0), (17.0, 15.0)):
        measure(model, q_max, q_f)
    return 0
