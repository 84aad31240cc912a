"""The `preview` method (issue 17): receding-horizon flow optimisation along the known future path.

Every per-step method is greedy. With the target's future known (the target generator's circle,
a planned path), `preview` optimises the joint motion over a horizon of the predicted endpoint
path and applies only its first step, re-solving at every control step (model predictive control
in the real-time-iteration form: one convex QP per step, linearised about the previous answer).

Knots at times tau_0 = 0, tau_1 = dt, tau_j = dt + (j - 1) h (j = 1..H), intervals Delta_j. With
q_j = qbar_j + dq_j (qbar: the previous answer shifted by one step, or a pseudo-inverse rollout
along the path at start) and q_dot_j = u+_j - u-_j on interval j:

    minimise   -W s + sum_j w_j sum_i (G+_ij u+_ij + G-_ij u-_ij) / Q_ref      (eqs 16, 19)
               + (rho/2) ||q_dot_0 - q_dot_prev||^2 + mu sum_j ||e_j||^2 + eps ||dq||^2
    subject to J(q_0) q_dot_0 = s xdot, 0 <= s <= 1            the step applied now (eq 13)
               q_(j+1) - q_j = q_dot_j Delta_j                 motion between knots
               f(qbar_j) + J(qbar_j) dq_j = x_ref_j + e_j      the path ahead, j >= 2 (eq 12
                                                                linearised; e_j a soft slack)
               sum_i G+_ij u+_ij + G-_ij u-_ij <= Q_f        the supply, every interval (eq 23)
               0 <= u+-_ij <= v_max,i;  q_j within Table 1 less a margin;  |dq_j| <= r

with G+-_ij = f_i(qbar_j) A_i1/2 and w_j = Delta_j / T (a time average over the horizon), the last
interval weighted (1 + terminal_weight): the terminal term stands for the motion after the
horizon, so the answer does not spend the end of the horizon in a pose that is dear to leave.
The coupling through the knots is the point: a null-space motion now that makes the path ahead
cheaper is worth its flow. W dominates as in `optimal`, so the step now keeps xdot's direction
and only scales it when the supply cannot follow (eq 24).

Without a preview (teleop, a target stream without schedule) the step is exactly `optimal`'s.
The QP is sparse; its solver is chosen by benchmark (`python -m bench preview`) through
qpsolvers. A failed solve falls back to `optimal` for that step (`fallback=True`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import PreviewConfig
from hydroarm_control.resolution.base import FloatArray, Resolution, ResolutionParams
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import near_limit
from hydroarm_control.resolution.optimal import (
    flow_budget,
    step_problem,
    turn_scaled_smoothness,
)
from hydroarm_control.resolution.paper import task_jacobian
from hydroarm_control.resolution.preview_qp import (
    PAIR_OUTER,
    RATE_VALUES,
    STEP_VALUES,
    HorizonLayout,
    HorizonQP,
    HorizonSolver,
    QPFailure,
)
from hydroarm_control.resolution.registry import get_method, register


@dataclass(frozen=True)
class Preview:
    """The predicted endpoint path ahead: `times` (K,) [s] after now, strictly increasing and
    > 0, and `positions` (K, 3) [m] in the base frame."""

    times: FloatArray
    positions: FloatArray

    def at(self, tau: FloatArray) -> FloatArray:
        """Positions at `tau` [s] (linear between samples; tau must lie within `times`)."""
        return np.column_stack([np.interp(tau, self.times, self.positions[:, c])
                                for c in range(3)])

    @property
    def horizon(self) -> float:
        return float(self.times[-1]) if self.times.shape[0] else 0.0


class PointPath(Protocol):
    """A target path: `point(t)` [m] at algorithm time t [s] (`experiments.tasks.TargetPath`)."""

    def point(self, t: float) -> FloatArray: ...


def path_points(path: PointPath, times: FloatArray) -> FloatArray:
    """(K, 3) target points of `path` at `times` [s]: its vectorised `points(t)` where it has
    one (the eq 36 circle), else `point(t)` at each time (any `experiments.tasks` path)."""
    ts = np.asarray(times, dtype=float)
    many = getattr(path, "points", None)
    if callable(many):
        return np.asarray(many(ts), dtype=float).reshape(ts.shape[0], 3)
    return np.array([path.point(float(t)) for t in ts], dtype=float).reshape(ts.shape[0], 3)


@dataclass(frozen=True)
class PreviewSettings:
    """The preview QP's knobs (config/hydroarm.yaml `preview:`, docs/preview.md), SI."""

    knots: int = 15  # H intervals after the first step
    knot_spacing: float = 0.2  # h [s] between knots after the first step
    smoothness_weight: float = 118.0  # rho [s^2/rad^2] on q_dot_0 - q_dot_prev, optimal's
    terminal_weight: float = 0.0  # extra weight of the last interval's flow
    path_weight: float = 1.0e6  # mu [1/m^2] on the path slack
    trust_region: float = math.radians(10.0)  # r [rad] on dq per knot
    step_weight: float = 10.0  # [1/rad^2] on dq: the SQP step's proximal term
    sqp_iterations: int = 1  # QPs per control step (1: real-time iteration, re-linearised
    # about the last answer shifted by one step)
    acceleration_limit: float = math.radians(90.0)  # [rad/s^2] on the plan's
    # |u_j - u_(j-1)| / c_j (0: off)
    step_acceleration: float = math.radians(90.0)  # [rad/s^2] soft limit on the step now's
    # |q_dot_0 - q_dot_prev| / dt (0: off)
    acceleration_penalty: float = 100.0  # [s/rad] exact (L1) penalty on the excess over it
    solver: str = "piqp"  # qpsolvers backend
    solver_tolerance: float = 1.0e-6  # its eps_abs = eps_rel
    regularisation: float = 1.0e-8  # eps on every variable (strict convexity)

    @classmethod
    def from_config(cls, cfg: PreviewConfig | None) -> PreviewSettings:
        if cfg is None:
            return cls()
        return cls(knots=cfg.knots, knot_spacing=cfg.knot_spacing,
                   smoothness_weight=cfg.smoothness_weight, terminal_weight=cfg.terminal_weight,
                   path_weight=cfg.path_weight, trust_region=cfg.trust_region,
                   step_weight=cfg.step_weight, sqp_iterations=cfg.sqp_iterations,
                   acceleration_limit=cfg.acceleration_limit,
                   step_acceleration=cfg.step_acceleration,
                   acceleration_penalty=cfg.acceleration_penalty,
                   solver=cfg.solver, solver_tolerance=cfg.solver_tolerance)

    def horizon(self, dt: float) -> float:
        """How far ahead [s] the preview must reach for the whole horizon: the knots are at
        dt, dt + h, .., dt + (H - 1) h."""
        return dt + (self.knots - 1) * self.knot_spacing


@dataclass
class PreviewMemory:
    """What `preview` carries from one step to the next (owned by a `Resolver`)."""

    knot_times: FloatArray | None = None  # tau_j of the last answer [s]
    knot_q: FloatArray | None = None  # q_j of the last answer (H+1, n) [rad]
    solves: int = 0
    fallbacks: int = 0
    rollouts: int = 0  # plans started afresh (no plan yet, or the arm left the last one)
    failures: list[str] = field(default_factory=list)  # the last few QP failures, for logs
    solver: HorizonSolver | None = None  # the QP's structure and solver, kept across plans

    def clear(self) -> None:
        """Forget the plan (the solver and its structure stay: they depend on sizes only)."""
        self.knot_times = None
        self.knot_q = None

    def solver_for(self, n: int, hh: int, cfg: PreviewSettings) -> HorizonSolver:
        """The solver for n joints and hh intervals, built anew when a size or the backend
        changed (a preview shorter than the horizon has fewer knots)."""
        s = self.solver
        rate_rows = hh - 1 if cfg.acceleration_limit > 0.0 else 0  # every pair of intervals
        step_rows = cfg.step_acceleration > 0.0
        if s is None or s.layout.n != n or s.layout.hh != hh or s.backend != cfg.solver or \
                s.tolerance != cfg.solver_tolerance or s.layout.rate_rows != rate_rows or \
                s.layout.step_rows != step_rows:
            s = HorizonSolver(HorizonLayout.build(n, hh, rate_rows, step_rows), cfg.solver,
                              cfg.solver_tolerance)
            self.solver = s
        return s


@dataclass(frozen=True)
class PreviewMethod:
    """The registered `preview` method (module docstring)."""

    name: str = "preview"
    settings: PreviewSettings | None = None  # None: the model's config (`preview:` section)
    uses_preview: bool = True

    def settings_for(self, model: ArmModel) -> PreviewSettings:
        return self.settings if self.settings is not None else \
            PreviewSettings.from_config(model.config.preview)

    def new_memory(self) -> PreviewMemory:
        return PreviewMemory()

    def solve(self, model: ArmModel, q: FloatArray, xdot: FloatArray, params: ResolutionParams,
              previous: FloatArray | None = None, limit_q: FloatArray | None = None
              ) -> Resolution:
        """Without a preview: exactly the `optimal` method's step."""
        return replace(get_method("optimal").solve(model, q, xdot, params, previous, limit_q),
                       method=self.name)

    def solve_ahead(self, model: ArmModel, q: FloatArray, xdot: FloatArray,
                    params: ResolutionParams, previous: FloatArray | None,
                    preview: Preview | None, memory: PreviewMemory,
                    limit_q: FloatArray | None = None) -> Resolution:
        start = time.perf_counter()
        cfg = self.settings_for(model)
        dt = params.dt
        speed = float(np.linalg.norm(xdot))
        if preview is None or preview.horizon < dt + cfg.knot_spacing or \
                speed < params.idle_speed:
            memory.clear()
            return self.solve(model, q, xdot, params, previous, limit_q)
        horizon = min(cfg.knots, int((preview.horizon - dt) / cfg.knot_spacing + 1e-9) + 1)
        tau = np.concatenate([[0.0], dt + cfg.knot_spacing * np.arange(horizon)])
        qbar = self._warm(model, q, tau, preview, memory, cfg)
        jac0 = task_jacobian(model, q).copy()
        try:
            for _ in range(max(1, cfg.sqp_iterations)):  # 1: real-time iteration
                qdot, scale, knot_q, at_bound = self._solve_qp(
                    model, q, xdot, params, previous, preview, tau, qbar, cfg, memory, jac0,
                    limit_q)
                qbar = knot_q
        except QPFailure as err:
            memory.clear()
            memory.fallbacks += 1
            memory.failures = (memory.failures + [str(err)])[-5:]
            result = get_method("optimal").solve(model, q, xdot, params, previous, limit_q)
            return replace(result, method=self.name, fallback=True,
                           compute_time=time.perf_counter() - start)
        memory.knot_times, memory.knot_q = tau, knot_q
        memory.solves += 1
        rates = FlowRates.at(model.cylinders, q)
        flows = rates.joint_flows(qdot)
        # demand_flow_before: the pseudo-inverse's (eq 14) demand, for reference; J J^T is 3x3
        jjt = jac0 @ jac0.T
        det = float(np.linalg.det(jjt))
        pinv_xdot = jac0.T @ np.linalg.solve(jjt, xdot) if det > 1e-14 else \
            np.linalg.pinv(jac0) @ xdot
        reference = float(rates.joint_flows(pinv_xdot).sum()) + params.q_leak
        return Resolution(
            method=self.name, qdot=qdot, joint_flows=flows, demand_flow_before=reference,
            demand_flow_after=float(flows.sum()) + params.q_leak, flow_scale=scale, scale=scale,
            saturated=reference > params.q_max,
            manipulability=math.sqrt(max(0.0, det)),
            damped=False,
            near_limit=near_limit(q, model.lower, model.upper, params.near_limit_fraction),
            compute_time=time.perf_counter() - start,
            limit_active=at_bound, task_scale=scale, limit_handling=params.limit_handling)

    # ---- the linearisation point ----------------------------------------------------------

    def _warm(self, model: ArmModel, q: FloatArray, tau: FloatArray, preview: Preview,
              memory: PreviewMemory, cfg: PreviewSettings) -> FloatArray:
        """qbar_j: the last answer one step on, or a pseudo-inverse rollout along the path."""
        h = tau.shape[0]
        qbar = np.empty((h, model.n))
        qbar[0] = q
        if memory.knot_times is not None and memory.knot_q is not None:
            shift = tau[1]  # one control step has passed since the last answer
            old_t, old_q = memory.knot_times, memory.knot_q
            t_new = tau[1:] + shift
            last_v = (old_q[-1] - old_q[-2]) / (old_t[-1] - old_t[-2])
            for c in range(model.n):
                qbar[1:, c] = np.interp(t_new, old_t, old_q[:, c])
            beyond = t_new > old_t[-1]
            qbar[1:][beyond] = old_q[-1] + np.outer(t_new[beyond] - old_t[-1], last_v)
            if float(np.max(np.abs(qbar[1] - q))) > 2.0 * cfg.trust_region:
                memory.clear()  # the arm is not where the plan was: roll out afresh
                return self._warm(model, q, tau, preview, memory, cfg)
        else:
            memory.rollouts += 1
            targets = preview.at(tau[1:])
            for j in range(1, h):
                jac = task_jacobian(model, qbar[j - 1])
                err = targets[j - 1] - model.tool_position(qbar[j - 1])
                qbar[j] = qbar[j - 1] + np.linalg.pinv(jac) @ err
        return np.clip(qbar, model.lower, model.upper)

    # ---- the QP ---------------------------------------------------------------------------

    def _solve_qp(self, model: ArmModel, q: FloatArray, xdot: FloatArray,
                  params: ResolutionParams, previous: FloatArray | None, preview: Preview,
                  tau: FloatArray, qbar: FloatArray, cfg: PreviewSettings,
                  memory: PreviewMemory, jac0: FloatArray, limit_q: FloatArray | None = None
                  ) -> tuple[FloatArray, float, FloatArray, bool]:
        opt = params.optimal if params.optimal is not None else model.config.optimal
        n, hh = model.n, tau.shape[0] - 1  # joints, intervals
        solver = memory.solver_for(n, hh, cfg)
        lay = solver.layout
        nv = lay.nv
        delta = np.diff(tau)
        q_ref = opt.flow_reference
        cyl = model.cylinders
        # Flow rates and their slopes at the linearisation points, one row per interval
        # (eq 7's f_i differentiated by central differences: swing joints have none).
        q_int = qbar[:hh]
        f = cyl.velocity_ratios(q_int)
        df = (cyl.velocity_ratios(q_int + 1e-6) - cyl.velocity_ratios(q_int - 1e-6)) / 2e-6
        g_plus, g_minus = f * cyl.area_extend, f * cyl.area_retract
        ubar = np.diff(qbar, axis=0) / delta[:, None]  # the plan's own velocities
        slope = df * np.where(ubar >= 0.0, cyl.area_extend, cyl.area_retract) * np.abs(ubar)
        weights = delta / delta[0]  # flow volume in units of one control step (as `optimal`)
        weights[-1] *= 1.0 + cfg.terminal_weight

        c = np.zeros(nv)
        c[lay.up] = weights[:, None] * g_plus / q_ref
        c[lay.um] = weights[:, None] * g_minus / q_ref
        # G_i(q_j) u_j linearised about (qbar_j, ubar_j): the pose a knot is moved to changes
        # what the motion after it costs (knot 0 is the measured state, not a variable).
        c[lay.dq[:-1]] = weights[1:, None] * slope[1:] / q_ref
        c[lay.s] = -opt.scale_weight
        # optimal's turn-rate scaling of rho (resolution.optimal.turn_scaled_smoothness)
        rho = turn_scaled_smoothness(cfg.smoothness_weight, xdot, jac0, previous, params.dt,
                                     opt.smoothness_turn_rate)
        prev = np.zeros(n) if previous is None else previous
        c[lay.up[0]] -= rho * prev
        c[lay.um[0]] += rho * prev
        diag = np.full(nv, cfg.regularisation)
        diag[lay.dq] = 2.0 * cfg.step_weight
        diag[lay.e] = 2.0 * cfg.path_weight
        diag[lay.up[0]] += rho
        diag[lay.um[0]] += rho
        # The same smoothness along the plan: (rho/2) dt/c_j ||u_j - u_(j-1)||^2, c_j the time
        # between the interval centres, which is what the per-step term sums to over c_j at a
        # constant acceleration. Without it the plan is rough and the step now, held to the
        # previous command alone, lags the plan it belongs to.
        centre = 0.5 * (delta[1:] + delta[:-1])
        w_d = np.repeat((rho * delta[0] / centre)[:, None], n, axis=1)
        hess = lay.hess.matrix(np.concatenate([
            diag, np.full(2 * n, -rho), (w_d[:, :, None] * PAIR_OUTER).ravel()]))

        # Equalities: motion (hh n rows), the step now (3), the path ahead (3 (hh - 1)).
        jm = np.repeat(np.arange(hh), n)
        knots = [model.kinematics(qbar[j]) for j in range(2, hh + 1)]
        targets = preview.at(tau[2:])
        gaps = targets - np.array([k.position for k in knots]).reshape(hh - 1, 3)
        a_eq = lay.eq.matrix(np.concatenate(
            [np.ones(hh * n), -delta[jm], delta[jm], -np.ones((hh - 1) * n),
             jac0.ravel(), -jac0.ravel(), -np.asarray(xdot, dtype=float)]
            + [k.jacobian.ravel() for k in knots] + [-np.ones(3 * (hh - 1))]))
        b_eq = np.concatenate([(qbar[:-1] - qbar[1:]).ravel(), np.zeros(3), gaps.ravel()])
        # The supply on every interval (eq 23 with Q_f), linearised like the cost.
        g_vals = [g_plus.ravel() / q_ref, g_minus.ravel() / q_ref, slope[1:].ravel() / q_ref]
        h_ineq = np.full(hh, flow_budget(model, params) / q_ref)  # optimal's cap
        h_lower = None
        if lay.rate_rows:
            # The plan's joint accelerations: |u_j - u_(j-1)| <= a c_j (move limits, as MPC's
            # input-rate constraints): the flow-saving plan otherwise accelerates the joints
            # harder than optimal's step does (docs/preview.md, "Roughness").
            m = lay.rate_rows * n
            g_vals += [np.full(m, v) for v in RATE_VALUES]
            rate = np.repeat(cfg.acceleration_limit * centre[:lay.rate_rows], n)
            h_ineq = np.concatenate([h_ineq, rate])
            h_lower = np.concatenate([np.full(hh, -np.inf), -rate])
        if lay.step_rows:
            # The step now: |q_dot_0 - q_dot_prev| <= a_0 dt + sigma, sigma >= 0 at an exact
            # (L1) penalty, so a step that cannot keep it (a corner, a limit) stays feasible.
            g_vals += [np.full(n, v) for v in STEP_VALUES]
            step = cfg.step_acceleration * params.dt
            h_ineq = np.concatenate([h_ineq, step + prev, step - prev])
            if h_lower is not None:
                h_lower = np.concatenate([h_lower, np.full(2 * n, -np.inf)])
        g_ineq = lay.ineq.matrix(np.concatenate(g_vals))

        vmax = model.velocity_limits
        lb = np.full(nv, -np.inf)  # the path slacks e are free
        ub = np.full(nv, np.inf)
        lb[lay.up], lb[lay.um] = 0.0, 0.0
        ub[lay.up], ub[lay.um] = vmax, vmax
        lo_q = model.lower + opt.joint_limit_margin
        hi_q = model.upper - opt.joint_limit_margin
        dq_hi = np.minimum(cfg.trust_region, hi_q - qbar[1:])
        dq_lo = np.minimum(np.maximum(-cfg.trust_region, lo_q - qbar[1:]), dq_hi)
        lb[lay.dq], ub[lay.dq] = dq_lo, dq_hi
        lb[lay.s], ub[lay.s] = 0.0, 1.0
        lb[lay.sig] = 0.0
        c[lay.sig] = cfg.acceleration_penalty
        # The step now has exactly `optimal`'s boxes (optimal.step_problem): speed, the
        # braking-consistent position limits at limit_q and, with limit handling (issue 11),
        # valve flow and the acceleration limits from the previous command. lo <= u+ - u- <= hi
        # as bounds on the split (a box that excludes 0 fixes the direction; both directions
        # cost flow, so nothing is lost).
        box = step_problem(model, q, xdot, params, previous, jacobian=jac0, limit_q=limit_q)
        lo_v, hi_v = box.lower, box.upper
        lb[lay.up[0]] = np.maximum(lo_v, 0.0)
        ub[lay.up[0]] = np.maximum(hi_v, 0.0)
        lb[lay.um[0]] = np.maximum(-hi_v, 0.0)
        ub[lay.um[0]] = np.maximum(-lo_v, 0.0)

        x = solver.solve(HorizonQP(hess_upper=hess, c=c, a_eq=a_eq, b_eq=b_eq, g_ineq=g_ineq,
                                   h_ineq=h_ineq, lb=lb, ub=ub, h_lower=h_lower))
        qdot = x[lay.up[0]] - x[lay.um[0]]
        scale = float(min(1.0, max(0.0, x[lay.s])))
        knot_q = qbar.copy()
        knot_q[1:] += x[lay.dq]
        knot_q[1] = q + qdot * delta[0]
        # a joint on its box: the limits shape this step (as optimal's `limit_active`)
        at_bound = bool(np.any(qdot >= hi_v - 1e-9) or np.any(qdot <= lo_v + 1e-9))
        return qdot, scale, knot_q, at_bound


def preview_reach(model: ArmModel, dt: float) -> float:
    """How far ahead [s] a preview for the model's `preview` settings must reach."""
    return PreviewSettings.from_config(model.config.preview).horizon(dt)


PREVIEW = register(PreviewMethod())
