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
               sum_i G+_ij u+_ij + G-_ij u-_ij + Q_l <= Q_f   the supply, every interval (eq 23)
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
import qpsolvers as _qpsolvers  # the QP boundary, as optimal (requirements.txt)
import scipy.sparse as sp

from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import PreviewConfig
from hydroarm_control.resolution.base import FloatArray, Resolution, ResolutionParams
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import near_limit
from hydroarm_control.resolution.optimal import step_problem, turn_scaled_smoothness
from hydroarm_control.resolution.paper import task_jacobian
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

    knots: int = 20  # H intervals after the first step
    knot_spacing: float = 0.15  # h [s] between knots after the first step
    smoothness_weight: float = 118.0  # rho [s^2/rad^2] on q_dot_0 - q_dot_prev, optimal's
    terminal_weight: float = 0.0  # extra weight of the last interval's flow
    path_weight: float = 1.0e6  # mu [1/m^2] on the path slack
    trust_region: float = math.radians(10.0)  # r [rad] on dq per knot
    step_weight: float = 10.0  # [1/rad^2] on dq: the SQP step's proximal term
    sqp_iterations: int = 1  # QPs per control step (1: real-time iteration, re-linearised
    # about the last answer shifted by one step)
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

    def clear(self) -> None:
        self.knot_times = None
        self.knot_q = None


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
        try:
            for _ in range(max(1, cfg.sqp_iterations)):  # 1: real-time iteration
                qdot, scale, knot_q, at_bound = self._solve_qp(
                    model, q, xdot, params, previous, preview, tau, qbar, cfg, limit_q)
                qbar = knot_q
        except _QPFailure as err:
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
        reference = float(rates.joint_flows(np.linalg.pinv(task_jacobian(model, q))
                                            @ xdot).sum()) + params.q_leak
        return Resolution(
            method=self.name, qdot=qdot, joint_flows=flows, demand_flow_before=reference,
            demand_flow_after=float(flows.sum()) + params.q_leak, flow_scale=scale, scale=scale,
            saturated=reference > params.q_max,
            manipulability=float(math.sqrt(max(0.0, np.linalg.det(
                task_jacobian(model, q) @ task_jacobian(model, q).T)))),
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
                  limit_q: FloatArray | None = None
                  ) -> tuple[FloatArray, float, FloatArray, bool]:
        opt = params.optimal if params.optimal is not None else model.config.optimal
        n, hh = model.n, tau.shape[0] - 1  # joints, intervals
        delta = np.diff(tau)
        o_up, o_um, o_dq = 0, hh * n, 2 * hh * n
        o_s = 3 * hh * n
        o_e = o_s + 1
        nv = o_e + 3 * (hh - 1)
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
        c[o_up:o_um] = (weights[:, None] * g_plus).ravel() / q_ref
        c[o_um:o_dq] = (weights[:, None] * g_minus).ravel() / q_ref
        # G_i(q_j) u_j linearised about (qbar_j, ubar_j): the pose a knot is moved to changes
        # what the motion after it costs (knot 0 is the measured state, not a variable).
        c[o_dq:o_dq + (hh - 1) * n] = (weights[1:, None] * slope[1:]).ravel() / q_ref
        c[o_s] = -opt.scale_weight
        jac0 = task_jacobian(model, q)
        # optimal's turn-rate scaling of rho (resolution.optimal.turn_scaled_smoothness)
        rho = turn_scaled_smoothness(cfg.smoothness_weight, xdot, jac0, previous, params.dt,
                                     opt.smoothness_turn_rate)
        prev = np.zeros(n) if previous is None else previous
        c[o_up:o_up + n] -= rho * prev
        c[o_um:o_um + n] += rho * prev
        diag = np.full(nv, cfg.regularisation)
        diag[o_dq:o_s] = 2.0 * cfg.step_weight
        diag[o_e:] = 2.0 * cfg.path_weight
        diag[o_up:o_up + n] += rho
        diag[o_um:o_um + n] += rho
        ar = np.arange(n)
        p_rows = np.concatenate([np.arange(nv), o_up + ar, o_um + ar])
        p_cols = np.concatenate([np.arange(nv), o_um + ar, o_up + ar])
        p_vals = np.concatenate([diag, np.full(2 * n, -rho)])
        hess = sp.csc_matrix((p_vals, (p_rows, p_cols)), shape=(nv, nv))
        if rho > 0.0 and hh > 1:
            # The same smoothness along the plan: (rho/2) dt/c_j ||u_j - u_(j-1)||^2, c_j the
            # time between the interval centres, which is what the per-step term sums to over
            # c_j at a constant acceleration. Without it the plan is rough and the step now, held
            # to the previous command alone, lags the plan it belongs to.
            jd = np.repeat(np.arange(1, hh), n)
            idn = np.tile(ar, hh - 1)
            rd = np.arange((hh - 1) * n)
            cur, before = jd * n + idn, (jd - 1) * n + idn
            d_mat = sp.csc_matrix((
                np.concatenate([np.ones(rd.size), -np.ones(rd.size), -np.ones(rd.size),
                                np.ones(rd.size)]),
                (np.tile(rd, 4), np.concatenate([o_up + cur, o_um + cur, o_up + before,
                                                 o_um + before]))), shape=(rd.size, nv))
            centre = 0.5 * (delta[1:] + delta[:-1])
            w_d = np.repeat(rho * delta[0] / centre, n)
            hess = (hess + d_mat.T @ sp.diags(w_d) @ d_mat).tocsc()

        # Equalities: motion (hh n rows), the step now (3), the path ahead (3 (hh - 1)).
        jm = np.repeat(np.arange(hh), n)
        im = np.tile(ar, hh)
        r_m = jm * n + im
        rows = [r_m, r_m, r_m, r_m[n:]]
        cols = [o_dq + r_m, o_up + r_m, o_um + r_m, o_dq + r_m[n:] - n]
        vals = [np.ones(hh * n), -delta[jm], delta[jm], -np.ones((hh - 1) * n)]
        rhs = [(qbar[:-1] - qbar[1:]).ravel()]
        r0 = hh * n
        kk, ii = np.repeat(np.arange(3), n), np.tile(ar, 3)
        rows += [r0 + kk, r0 + kk, r0 + np.arange(3)]
        cols += [o_up + ii, o_um + ii, np.full(3, o_s)]
        vals += [jac0.ravel(), -jac0.ravel(), -np.asarray(xdot, dtype=float)]
        rhs.append(np.zeros(3))
        r1 = r0 + 3
        targets = preview.at(tau[2:])
        jacs = [task_jacobian(model, qbar[j]) for j in range(2, hh + 1)]
        gaps = targets - np.array([model.tool_position(qbar[j])
                                   for j in range(2, hh + 1)]).reshape(hh - 1, 3)
        jp = np.repeat(np.arange(hh - 1), 3 * n)  # path row block j - 2
        kp = np.tile(np.repeat(np.arange(3), n), hh - 1)
        ip = np.tile(ar, 3 * (hh - 1))
        rows += [r1 + jp * 3 + kp, r1 + np.arange(3 * (hh - 1))]
        cols += [o_dq + (jp + 1) * n + ip, o_e + np.arange(3 * (hh - 1))]
        vals += [np.concatenate([jc.ravel() for jc in jacs] + [np.empty(0)]),
                 -np.ones(3 * (hh - 1))]
        rhs.append(gaps.ravel())
        a_eq = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(r1 + 3 * (hh - 1), nv))
        b_eq = np.concatenate(rhs)
        # The supply on every interval (eq 23 with Q_f), linearised like the cost.
        g_r = [np.repeat(np.arange(hh), n)] * 2 + [np.repeat(np.arange(1, hh), n)]
        g_c = [o_up + r_m, o_um + r_m, o_dq + np.arange((hh - 1) * n)]
        g_v = [g_plus.ravel(), g_minus.ravel(), slope[1:].ravel()]
        g_ineq = sp.csc_matrix((np.concatenate(g_v) / q_ref,
                                (np.concatenate(g_r), np.concatenate(g_c))), shape=(hh, nv))
        h_ineq = np.full(hh, (params.q_f - params.q_leak) / q_ref)

        vmax = model.velocity_limits
        lb = np.zeros(nv)
        ub = np.zeros(nv)
        ub[o_up:o_dq] = np.tile(vmax, 2 * hh)
        lo_q = model.lower + opt.joint_limit_margin
        hi_q = model.upper - opt.joint_limit_margin
        dq_hi = np.minimum(cfg.trust_region, hi_q - qbar[1:])
        dq_lo = np.minimum(np.maximum(-cfg.trust_region, lo_q - qbar[1:]), dq_hi)
        lb[o_dq:o_s] = dq_lo.ravel()
        ub[o_dq:o_s] = dq_hi.ravel()
        lb[o_s], ub[o_s] = 0.0, 1.0
        lb[o_e:], ub[o_e:] = -10.0, 10.0
        # The step now has exactly `optimal`'s boxes (optimal.step_problem): speed, the
        # braking-consistent position limits at limit_q and, with limit handling (issue 11),
        # valve flow and the acceleration limits from the previous command. lo <= u+ - u- <= hi
        # as bounds on the split (a box that excludes 0 fixes the direction; both directions
        # cost flow, so nothing is lost).
        box = step_problem(model, q, xdot, params, previous, jacobian=jac0, limit_q=limit_q)
        lo_v, hi_v = box.lower, box.upper
        lb[o_up:o_up + n] = np.maximum(lo_v, 0.0)
        ub[o_up:o_up + n] = np.maximum(hi_v, 0.0)
        lb[o_um:o_um + n] = np.maximum(-hi_v, 0.0)
        ub[o_um:o_um + n] = np.maximum(-lo_v, 0.0)

        try:
            x = _qpsolvers.solve_qp(hess, c, g_ineq, h_ineq, a_eq, b_eq, lb, ub,
                                    solver=cfg.solver, eps_abs=cfg.solver_tolerance,
                                    eps_rel=cfg.solver_tolerance)
        except Exception as err:  # foreign errors stop at the boundary
            raise _QPFailure(f"{cfg.solver}: {type(err).__name__}: {err}") from err
        if x is None or not np.all(np.isfinite(x)):
            raise _QPFailure(f"{cfg.solver} found no solution")
        qdot = x[o_up:o_up + n] - x[o_um:o_um + n]
        scale = float(min(1.0, max(0.0, x[o_s])))
        knot_q = qbar.copy()
        knot_q[1:] += x[o_dq:o_s].reshape(hh, n)
        knot_q[1] = q + qdot * delta[0]
        # a joint on its box: the limits shape this step (as optimal's `limit_active`)
        at_bound = bool(np.any(qdot >= hi_v - 1e-9) or np.any(qdot <= lo_v + 1e-9))
        return qdot, scale, knot_q, at_bound


def preview_reach(model: ArmModel, dt: float) -> float:
    """How far ahead [s] a preview for the model's `preview` settings must reach."""
    return PreviewSettings.from_config(model.config.preview).horizon(dt)


class _QPFailure(Exception):
    """The preview QP gave no usable answer (the step falls back to `optimal`)."""


PREVIEW = register(PreviewMethod())
