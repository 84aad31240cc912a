"""The `optimal` method (issue 7): flow-optimal redundancy resolution with hard limits.

Each control step solves the convex QP of `flow_lp` (docs/optimal.md):

    minimise   -W s + sum_i (G+_i u+_i + G-_i u-_i) / Q_ref + (rho/2) ||q_dot - q_dot_prev||^2
    subject to J q_dot = s xdot, 0 <= s <= 1                              (eq 13, scaled)
               sum_i Q_i(q_i, q_dot_i) + Q_l <= Q_f                        (eqs 17-19)
               joint speed limits and joint position limits over the step (boxes)

with q_dot = u+ - u-, G+_i = f_i A_i1 and G-_i = f_i A_i2 (eqs 16, 19). W dominates, so s is
maximised first: under saturation the endpoint keeps the direction of xdot (as eq 24) and goes as
fast as the flow allows; without saturation s = 1 and the demand flow is minimised exactly, not by
a gradient step (eq 34). The smoothness term keeps valve commands from jumping between the
vertices a pure linear program would pick.

The QP is solved by DAQP (a dual active-set solver, chosen by benchmark on this problem, see
docs/optimal.md and bench/bench_optimal.py) through qpsolvers (`solve_qp`, the QP boundary),
warm-started from the previous step's q_dot. If the
solver fails, hits its iteration cap, returns a point that violates the constraints or takes longer
than the time budget, the step falls back to `anti_saturation_flow_optimization` and the result
says `fallback=True` (`Resolver.fallback_count` counts them).

`flow_lower_bound` solves the same problem without smoothing and without the flow cap, exactly
(HiGHS simplex through scipy), for the offline judgement of every method.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import qpsolvers
from scipy.optimize import linprog

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel, as_vector
from hydroarm_control.model.config import OPTIMAL_SOLVERS, OptimalConfig
from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.resolution.base import Resolution, ResolutionParams
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.flow_lp import FlowProblem, QPMatrices, build_flow_problem
from hydroarm_control.resolution.joint_limits import VelocityBounds, near_limit
from hydroarm_control.resolution.limit_handling import joint_limits, smallest_box_factor
from hydroarm_control.resolution.pinv import damped_pseudo_inverse
from hydroarm_control.resolution.registry import get_method, register
from hydroarm_control.resolution.sns import closest_in_box

FALLBACK_METHOD = "anti_saturation_flow_optimization"
ACCEPT_VIOLATION = 1e-7  # a solver answer violating a constraint by more is rejected [SI / 1]

# The QP boundary is qpsolvers' `solve_problem` (the interface pink and mink use). Against the
# direct `daqp.solve` call it costs ~5 us per solve (23 -> 27 us median, identical solutions;
# `python -m bench qp_boundary`, docs/optimal.md), under 4 % of a 133 us `optimal` step.
QPSolveFn = Callable[..., qpsolvers.Solution]


class SolverError(HydroarmError):
    """The QP backend did not return an optimal point (wrapped at the boundary, with its cause)."""


def solve_qp(m: QPMatrices, solver: str, *, primal_start: FloatArray | None,
             max_iterations: int, solve: QPSolveFn = qpsolvers.solve_problem) -> FloatArray:
    """min 1/2 x'Hx + g'x s.t. A x = b, C x <= c_max, lb <= x <= ub through qpsolvers.

    `solver` is one of `OPTIMAL_SOLVERS` (config), whose settings are passed on; `solve` is
    injectable so tests can force a failure. Every foreign error and a point that was not found
    become SolverError ("no abstraction leakage")."""
    choice = OPTIMAL_SOLVERS.get(solver)
    if choice is None:
        raise SolverError(f"unknown QP solver {solver!r} (optimal.solver); available: "
                          f"{', '.join(sorted(OPTIMAL_SOLVERS))}")
    problem = qpsolvers.Problem(m.hessian, m.gradient, m.c_ineq, m.c_max, m.a_eq, m.b_eq, m.lb,
                                m.ub)
    try:
        sol = solve(problem, solver=solver, initvals=primal_start,
                    **{choice.iteration_limit: max_iterations}, **choice.options)
    except Exception as err:  # foreign errors stop here
        raise SolverError(f"{solver} raised {type(err).__name__}: {err}") from err
    if not sol.found or sol.x is None:
        raise SolverError(f"{solver} found no optimal point (iteration cap "
                          f"{max_iterations}, infeasible or cycling)")
    return np.asarray(sol.x, dtype=np.float64)


def _settings(model: ArmModel, params: ResolutionParams) -> OptimalConfig:
    return params.optimal if params.optimal is not None else model.config.optimal


def flow_budget(model: ArmModel, params: ResolutionParams) -> float:
    """The cap on sum_i Q_i of the QP [m^3/s]: eq 23's Q_f, the budget eqs 20-23 give the
    paper's methods (total Q_f + Q_l); Q_f - Q_l with `cap_includes_leakage` (issue 7's form)."""
    cfg = _settings(model, params)
    return params.q_f - params.q_leak if cfg.cap_includes_leakage else params.q_f


TURN_SCALE_FLOOR = 0.01  # rho is never scaled below 1 % (turn_scaled_smoothness)


def turn_scaled_smoothness(rho: float, xdot: FloatArray, jacobian: FloatArray,
                           previous: FloatArray | None, dt: float, turn_rate: float) -> float:
    """rho, lowered on paths whose endpoint velocity turns faster than `turn_rate` [rad/s].

    The flow-optimal null-space motion turns with the endpoint velocity, so the per-step change
    the (rho/2)||q_dot - q_dot_prev||^2 term resists grows with the turning rate w, and its cost
    with w^2, while the flow saved does not. A rho chosen at one rate w_0 therefore makes the
    solution lag the optimum on faster paths (on a circle at w = 2.5 rad/s, twice the paper's,
    rho = 118 kept 32 % of the achievable cut against 96 % at rho = 0; docs/experiments.md).
    Scaling rho by (w_0 / w)^2 above w_0 keeps the balance of the two terms at every rate. w is
    the relative change per step of the endpoint velocity, |xdot - J q_dot_prev| / |xdot| (J
    q_dot_prev: the previous command's endpoint velocity at this pose) over dt: on a path of
    constant speed the turning angle per step; it also counts a change of speed. That matters
    after a start from rest: the acceleration limits (issue 11) make the arm take several steps
    to reach the commanded speed, J q_dot_prev stays parallel to xdot, and an angle alone saw no
    change, so rho was back at full while the null-space velocity was still the start's, far
    from the flow optimum (point-to-point held-out task: 21.9 % of the achievable cut; 37.0 %
    with the speed counted; docs/optimal.md). turn_rate 0 turns the scaling off. The scale stops
    at TURN_SCALE_FLOOR (a corner or a jump of the target would take rho to ~0 and leave the QP
    nearly singular, its solution then only as exact as the solver's tolerance).
    """
    if turn_rate <= 0.0 or previous is None or rho == 0.0:
        return rho
    nx = float(np.linalg.norm(xdot))
    if nx < 1e-9:
        return rho
    # the relative change |xdot - J q_dot_prev| / |xdot| per dt: the turning angle on a path of
    # constant speed (2 sin(w dt / 2) / dt = w to 1e-5 on the paper circle), and also the growth
    # of the endpoint speed, as after a start from rest (issue 13 item 6)
    rate = float(np.linalg.norm(xdot - jacobian @ previous)) / (nx * dt)
    return rho if rate <= turn_rate else rho * max((turn_rate / rate) ** 2, TURN_SCALE_FLOOR)


def step_problem(model: ArmModel, q: FloatArray, xdot: FloatArray, params: ResolutionParams,
                 previous: FloatArray | None = None, *, jacobian: FloatArray | None = None,
                 rates: FlowRates | None = None, limit_q: FloatArray | None = None
                 ) -> FlowProblem:
    """The QP the `optimal` method solves at (q, xdot, previous), for inspection and tests.

    With `params.limit_handling` (issue 11) the boxes also hold the limits every method holds
    (`limit_handling.joint_limits`: valve flow, braking-consistent position, acceleration against
    `previous`), at `limit_q` (default q), and the margin is at least `params.limit_margin`."""
    cfg = _settings(model, params)
    margin, decel, limits = cfg.joint_limit_margin, cfg.limit_deceleration, None
    if params.limit_handling:
        margin = max(margin, params.limit_margin)
        limits = joint_limits(model, params)
    jac = model.task_jacobian(q) if jacobian is None else jacobian
    rho = turn_scaled_smoothness(cfg.smoothness_weight, xdot, jac, previous, params.dt,
                                 cfg.smoothness_turn_rate)
    return build_flow_problem(
        model, q, xdot,
        jacobian=jac,
        rates=FlowRates.at(model.cylinders, q) if rates is None else rates,
        dt=params.dt, margin=margin, deceleration=decel,
        flow_budget=flow_budget(model, params), flow_reference=cfg.flow_reference,
        scale_weight=cfg.scale_weight, smoothness_weight=rho,
        previous=previous, limit_q=limit_q, limits=limits)


@dataclass(frozen=True)
class OptimalMethod:
    """The registered `optimal` method; `qp_solve` is injectable so tests can force a failure."""

    name: str = "optimal"
    fallback_method: str = FALLBACK_METHOD
    qp_solve: QPSolveFn = qpsolvers.solve_problem

    def solve(self, model: ArmModel, q: FloatArray, xdot: FloatArray, params: ResolutionParams,
              previous: FloatArray | None = None, limit_q: FloatArray | None = None
              ) -> Resolution:
        start = time.perf_counter()
        cfg = _settings(model, params)
        jac = model.task_jacobian(q)
        rates = FlowRates.at(model.cylinders, q)
        inv = damped_pseudo_inverse(jac, params.manipulability_threshold, params.max_damping)
        # demand_flow_before: the pseudo-inverse's (eq 14) demand Q_d, for reference.
        reference = float(rates.joint_flows(inv.matrix @ xdot).sum()) + params.q_leak
        x0, x1, x2 = xdot.tolist()
        task_error = 0.0
        if math.sqrt(x0 * x0 + x1 * x1 + x2 * x2) < params.idle_speed:
            qdot, scale = np.zeros(model.n), 1.0  # hold, as every method does
            at_bound = False
        else:
            try:
                problem = step_problem(model, q, xdot, params, previous, jacobian=jac,
                                       rates=rates, limit_q=limit_q)
                try:
                    qdot, scale = self._optimum(problem, cfg)
                except SolverError:
                    if not (params.limit_handling and previous is not None
                            and problem.violation(previous, 0.0) > ACCEPT_VIOLATION):
                        raise
                    # The acceleration box can leave no velocity along xdot (joints that cannot
                    # brake in time at the end of the reach): brake within the boxes, as
                    # every method does (`limit_handling`), closest to the direction of xdot.
                    qdot, scale, task_error = _brake(problem, params)
                # a joint on its box: the limits shape this step (the task may still be whole)
                at_bound = bool(np.any(qdot >= problem.upper - 1e-9)
                                or np.any(qdot <= problem.lower + 1e-9))
            except SolverError:
                return self._fallback(model, q, xdot, params, previous, start, limit_q)
        flows = rates.joint_flows(qdot)
        return Resolution(
            method=self.name,
            qdot=qdot,
            joint_flows=flows,
            demand_flow_before=reference,
            demand_flow_after=float(flows.sum()) + params.q_leak,
            flow_scale=scale,
            scale=scale,
            saturated=reference > params.q_max,
            manipulability=inv.manipulability,
            damped=False,
            near_limit=near_limit(q, model.lower, model.upper, params.near_limit_fraction),
            compute_time=time.perf_counter() - start,
            limit_active=at_bound or task_error > 0.0,
            task_scale=scale,
            limit_handling=params.limit_handling,
            task_error=task_error,
        )

    def _optimum(self, problem: FlowProblem, cfg: OptimalConfig) -> tuple[FloatArray, float]:
        """Solve, check and tidy one step's QP; SolverError when the answer cannot be used."""
        matrices = problem.matrices()
        warm = problem.split(problem.previous, 1.0)
        # CPU time of this thread: a solve that is slow counts, a thread the OS merely
        # preempted does not (its answer is ready; falling back would only add latency).
        # The cyclic garbage collector is held off for the solve: a collection landing inside
        # it would count against the budget (seen once: 80 ms) and force a fallback.
        gc_was_on = gc.isenabled()
        gc.disable()
        try:
            t0 = time.thread_time()
            x = solve_qp(matrices, cfg.solver, primal_start=warm,
                         max_iterations=cfg.max_iterations, solve=self.qp_solve)
            elapsed = time.thread_time() - t0
        finally:
            if gc_was_on:
                gc.enable()
        # time_budget 0 turns the budget off (iteration cap only): in lock-step simulation time
        # stands still while the chain computes, and a load-dependent fallback would make the
        # run depend on how busy the CPU is.
        if cfg.time_budget > 0.0 and elapsed > cfg.time_budget:
            raise SolverError(f"{cfg.solver} took {elapsed * 1e3:.3f} ms of CPU > time budget "
                              f"{cfg.time_budget * 1e3:.3f} ms")
        n = problem.n
        if x.shape != (problem.n_variables,) or not np.all(np.isfinite(x)):
            raise SolverError(f"{cfg.solver} returned a non-finite or misshapen point")
        qdot = x[:n] - x[n:2 * n]
        scale = float(min(1.0, max(0.0, x[2 * n])))
        if problem.violation(qdot, scale) > ACCEPT_VIOLATION:
            raise SolverError(f"{cfg.solver} answer violates the constraints by "
                              f"{problem.violation(qdot, scale):.3g}")
        # Round-off outside the boxes (<= ACCEPT_VIOLATION) is clipped so limits hold exactly.
        return np.minimum(np.maximum(qdot, problem.lower), problem.upper), scale

    def _fallback(self, model: ArmModel, q: FloatArray, xdot: FloatArray,
                  params: ResolutionParams, previous: FloatArray | None,
                  start: float, limit_q: FloatArray | None = None) -> Resolution:
        result = get_method(self.fallback_method).solve(model, q, xdot, params, previous,
                                                        limit_q)
        return replace(result, method=self.name, fallback=True,
                       compute_time=time.perf_counter() - start)


def _brake(problem: FlowProblem, params: ResolutionParams) -> tuple[FloatArray, float, float]:
    """`sns.closest_in_box` in the QP's boxes, then the flow budget (scaling towards zero no
    further than the boxes allow): (q_dot, s, |J q_dot - s xdot|)."""
    res = closest_in_box(problem.jacobian, problem.xdot, problem.lower, problem.upper)
    qdot, k = res.qdot, 1.0
    flow = problem.flow(qdot)
    if flow > problem.flow_budget > 0.0:
        box = VelocityBounds(lower=problem.lower, upper=problem.upper)
        k = max(problem.flow_budget / flow, smallest_box_factor(qdot, box))
        qdot = qdot * k
    return qdot, res.scale * k, res.task_error * k


OPTIMAL = register(OptimalMethod())


# --------------------------------------------------------------------------------------------
# The instantaneous lower bound (issue 7's judge)


@dataclass(frozen=True)
class FlowBound:
    """The least demand flow of any q_dot producing `scale` * xdot within the joint limits."""

    demand_flow: float  # Q_d = sum_i Q_i + Q_l at the minimiser (eqs 17-19) [m^3/s]
    qdot: FloatArray  # a minimiser [rad/s]
    scale: float  # 1.0, or the largest reachable s < 1 when xdot itself is out of reach


def flow_lower_bound_solution(model: ArmModel, q: object, xdot: object,
                              params: ResolutionParams | None = None) -> FlowBound:
    """Solve  min sum_i (G+_i u+_i + G-_i u-_i)  s.t.  J (u+ - u-) = xdot, boxes  exactly.

    The boxes are the physical ones: joint speed limits and the Table 1 position limits reached
    over one control period (no margin, no braking horizon, no flow cap, no smoothing), so no
    instantaneous method that respects the limits can use less. If xdot is out of reach within the
    boxes, the largest reachable scale s* is found first (a second LP) and the flow is minimised
    at s*. Linear programs solved by HiGHS' simplex (scipy.optimize.linprog), independent of the
    online solver.
    """
    qv, xv = as_vector(q, model.n, "q"), as_vector(xdot, 3, "xdot")
    p = params if params is not None else ResolutionParams.from_config(model.config)
    problem = build_flow_problem(
        model, qv, xv, jacobian=model.task_jacobian(qv), rates=FlowRates.at(model.cylinders, qv),
        dt=p.dt, margin=0.0, deceleration=math.inf, flow_budget=math.inf, flow_reference=1.0,
        scale_weight=0.0, smoothness_weight=0.0, previous=None)
    n = problem.n
    cost = np.concatenate([problem.g_plus, problem.g_minus])
    a_eq = np.hstack([problem.jacobian, -problem.jacobian])
    bounds = list(zip(np.zeros(2 * n), np.concatenate([problem.upper, -problem.lower]),
                      strict=True))
    scale = 1.0
    res = linprog(cost, A_eq=a_eq, b_eq=xv, bounds=bounds, method="highs")
    if res.status == 2:  # infeasible at s = 1: maximise s, then minimise the flow at s*
        scale = _largest_scale(problem)
        res = linprog(cost, A_eq=a_eq, b_eq=scale * xv, bounds=bounds, method="highs")
    if res.status != 0:
        raise SolverError(f"lower-bound LP failed: {res.message}")
    qdot = res.x[:n] - res.x[n:]
    return FlowBound(demand_flow=problem.flow(qdot) + p.q_leak, qdot=qdot, scale=scale)


def _largest_scale(problem: FlowProblem) -> float:
    """max s s.t. J q_dot = s xdot, boxes; shrunk by 1e-9 relative so the next LP is feasible."""
    n = problem.n
    cost = np.zeros(2 * n + 1)
    cost[-1] = -1.0
    a_eq = np.hstack([problem.jacobian, -problem.jacobian, -problem.xdot.reshape(3, 1)])
    bounds = list(zip(np.zeros(2 * n + 1),
                      np.concatenate([problem.upper, -problem.lower, [1.0]]), strict=True))
    res = linprog(cost, A_eq=a_eq, b_eq=np.zeros(3), bounds=bounds, method="highs")
    if res.status != 0:
        raise SolverError(f"largest-scale LP failed: {res.message}")
    return max(0.0, float(res.x[-1]) * (1.0 - 1e-9))


def flow_lower_bound(model: ArmModel, q: object, xdot: object,
                     params: ResolutionParams | None = None) -> float:
    """The instantaneous lower bound of issue 7: least demand flow Q_d [m^3/s] for xdot at q.

    See `flow_lower_bound_solution` (which also returns the minimising q_dot and the scale).
    """
    return flow_lower_bound_solution(model, q, xdot, params).demand_flow
