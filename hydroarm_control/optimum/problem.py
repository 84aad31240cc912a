"""Whole-task optimum: the least flow (or the least time) any method could reach on a path.

Every per-step method (eq 14, eq 34, the `optimal` QP) is greedy: it resolves one 10 ms step
given the state the previous steps left. The per-step bound (`flow_lower_bound`) therefore only
bounds one step from an inherited state. Here the whole joint trajectory q_0 .. q_N along a given
endpoint path x_0 .. x_N is optimised at once (a nonlinear program, IPOPT through CasADi):

    variables   q_k (n), k = 0..N;  u+_k, u-_k >= 0 (n), k = 0..N-1;  (free timing: dt_k)
    path        f(q_k) = x_k                                       eq 12 at every sample
    motion      q_(k+1) - q_k = (u+_k - u-_k) dt_k                 q_dot_k = u+_k - u-_k
    flow        Q_k = sum_i f_i(q_k) (A_i1 u+_ik + A_i2 u-_ik) + Q_l    eqs 17-19 at q_k
    limits      lower + margin <= q_k <= upper - margin;  u+-_ik <= v_max,i

Q_k is eq 19 exactly whenever u+_ik u-_ik = 0, which holds at every minimiser of a flow or time
objective (both directions cost flow); `Optimum.system_flow` is recomputed from q_dot with
`ArmModel.joint_flows`, so the figures never rest on that argument. Three objectives:

- `min_mean_flow`: fixed timing (dt_k = dt), minimise the time average of Q_k;
- `min_peak_flow`: fixed timing, minimise max_k Q_k (an epigraph variable);
- `fastest_under_cap`: free timing, Q_k <= Q_cap at every step, minimise sum_k dt_k.

A closed path (x_N = x_0 within `closure_tolerance`) is solved as a cycle, q_N = q_0, so the
answer is a repeatable lap; an open path leaves both ends free, so the figure bounds every method
whatever state it starts the path in. The flow at step k uses f(q_k), as every method's demand
flow does (`Resolution.demand_flow_after`), so the figures compare like with like.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.config import LPM
from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.optimum.symbolic import FlowKinematics

Objective = Literal["mean_flow", "peak_flow", "fastest"]


class OptimumError(HydroarmError):
    """The whole-task problem is malformed or IPOPT found no feasible trajectory."""


@dataclass(frozen=True)
class TaskPath:
    """An endpoint path sampled every `dt` [s]: positions (N+1, 3) [m] in the base frame.

    `q_guess` (N+1, n) [rad] is a joint trajectory near the path (a method's run along it): the
    start point of the solver, and the pose family (elbow, wrist) the optimum stays in.
    """

    positions: FloatArray
    dt: float
    q_guess: FloatArray

    def __post_init__(self) -> None:
        p, g = np.asarray(self.positions), np.asarray(self.q_guess)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 3:
            raise OptimumError(f"positions must be (N+1, 3) with N >= 2, got {p.shape}")
        if g.ndim != 2 or g.shape[0] != p.shape[0]:
            raise OptimumError(f"q_guess must be (N+1, n) with N+1 = {p.shape[0]}, got {g.shape}")
        if not self.dt > 0.0:
            raise OptimumError(f"dt must be > 0, got {self.dt!r}")
        if not (np.isfinite(p).all() and np.isfinite(g).all()):
            raise OptimumError("positions and q_guess must be finite")

    @property
    def steps(self) -> int:
        return int(self.positions.shape[0]) - 1

    @property
    def duration(self) -> float:
        return self.steps * self.dt

    @property
    def length(self) -> float:
        """Length of the polyline through the samples [m]."""
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())


@dataclass(frozen=True)
class OptimumSettings:
    """Solver settings. Limits come from the model (config/hydroarm.yaml)."""

    q_leak: float  # Q_l of eq 17 [m^3/s]
    limit_margin: float = 0.0  # joints stay this far inside Table 1's limits [rad]
    closure_tolerance: float = 1e-3  # |x_N - x_0| below this [m]: solve the path as a cycle
    tolerance: float = 1e-8  # IPOPT tol
    max_iterations: int = 3000
    min_step_fraction: float = 0.05  # free timing: dt_k >= this x the path's dt
    max_step_fraction: float = 20.0  # free timing: dt_k <= this x the path's dt
    fixed_start: bool = False  # q_0 = q_guess[0] (a receding-horizon step from a known state)


@dataclass(frozen=True)
class Optimum:
    """A solved whole-task problem. Arrays indexed by step k = 0..N-1 unless said (SI)."""

    objective: Objective
    q: FloatArray  # (N+1, n) joint trajectory [rad]
    qdot: FloatArray  # (N, n) joint velocities [rad/s]
    durations: FloatArray  # (N,) step durations [s]
    system_flow: FloatArray  # (N,) eq 17 demand flow of each step, from `ArmModel.joint_flows`
    path_error: float  # max_k |f(q_k) - x_k| [m], forward kinematics by Pinocchio
    cyclic: bool  # solved with q_N = q_0
    status: str  # IPOPT's return status
    iterations: int
    solve_time: float  # wall time [s]

    @property
    def mean_flow(self) -> float:
        """Time average of the demand flow [m^3/s] (weighted by the step durations)."""
        return float(np.sum(self.system_flow * self.durations) / np.sum(self.durations))

    @property
    def peak_flow(self) -> float:
        return float(np.max(self.system_flow))

    @property
    def total_time(self) -> float:
        return float(np.sum(self.durations))

    def summary(self) -> str:
        return (f"{self.objective}: mean {self.mean_flow / LPM:.3f} L/min, peak "
                f"{self.peak_flow / LPM:.3f} L/min, time {self.total_time:.3f} s, path error "
                f"{self.path_error * 1e3:.3f} mm, {self.status} in {self.iterations} iterations "
                f"({self.solve_time:.1f} s)")


def min_mean_flow(model: FlowKinematics, path: TaskPath, settings: OptimumSettings) -> Optimum:
    """The least time-averaged demand flow along `path` at its own timing [m^3/s]."""
    return _solve(model, path, settings, "mean_flow", None)


def min_peak_flow(model: FlowKinematics, path: TaskPath, settings: OptimumSettings) -> Optimum:
    """The least peak demand flow along `path` at its own timing [m^3/s]."""
    return _solve(model, path, settings, "peak_flow", None)


def fastest_under_cap(model: FlowKinematics, path: TaskPath, q_cap: float,
                      settings: OptimumSettings) -> Optimum:
    """The fastest traversal of `path`'s geometry with Q_k <= `q_cap` [m^3/s] at every step."""
    if not q_cap > settings.q_leak:
        raise OptimumError(f"the flow cap must exceed Q_l = {settings.q_leak / LPM:.3f} L/min, "
                           f"got {q_cap / LPM:.3f} L/min")
    return _solve(model, path, settings, "fastest", q_cap)


def _feasible_durations(model: FlowKinematics, path: TaskPath, q_cap: float,
                        settings: OptimumSettings) -> FloatArray:
    """Step durations that make the start trajectory keep the cap and the speed limits: each
    step of q_guess slowed until its eq 19 flow is Q_cap and no joint passes its speed limit
    (within the free-timing bounds). IPOPT then starts from a feasible timing instead of the
    path's own, which may need several times the cap (a circle lap: 10x fewer iterations)."""
    dq = np.diff(path.q_guess, axis=0)
    budget = q_cap - settings.q_leak
    out = np.empty(dq.shape[0])
    vmax = np.asarray(model.velocity_limits)
    for k in range(dq.shape[0]):
        volume = float(np.sum(model.joint_flows(path.q_guess[k], dq[k])))  # [m^3] per step
        out[k] = max(volume / budget, float(np.max(np.abs(dq[k]) / vmax)))
    lo, hi = settings.min_step_fraction * path.dt, settings.max_step_fraction * path.dt
    return np.clip(out * 1.01, lo, hi)


def _solve(model: FlowKinematics, path: TaskPath, settings: OptimumSettings, objective: Objective,
           q_cap: float | None) -> Optimum:
    n = model.n
    if path.q_guess.shape[1] != n:
        raise OptimumError(f"q_guess has {path.q_guess.shape[1]} joints, the arm has {n}")
    cyclic = float(np.linalg.norm(path.positions[-1] - path.positions[0])) \
        < settings.closure_tolerance
    targets = path.positions[:-1] if cyclic else path.positions  # a cycle's x_N is x_0
    m = targets.shape[0]  # free joint samples
    steps = path.steps
    fk = model.position.map(m)
    ratio = model.ratio.map(steps)

    qs = ca.MX.sym("q", n, m)
    up = ca.MX.sym("u_plus", n, steps)
    um = ca.MX.sym("u_minus", n, steps)
    q_next = ca.horzcat(qs[:, 1:], qs[:, :1]) if cyclic else qs[:, 1:]
    q_start = qs if cyclic else qs[:, :-1]
    free_time = objective == "fastest"
    dts = ca.MX.sym("dt", 1, steps) if free_time else ca.DM.ones(1, steps) * path.dt
    # Flows in L/min keep IPOPT's scaling sane (m^3/s values are ~1e-4).
    a1 = ca.DM(model.area_extend) / LPM
    a2 = ca.DM(model.area_retract) / LPM
    f = ratio(q_start)
    joint_flow_rate = ca.sum1(f * (ca.repmat(a1, 1, steps) * up + ca.repmat(a2, 1, steps) * um))
    q_leak = settings.q_leak / LPM

    vmax = np.asarray(model.velocity_limits)
    variables = [ca.vec(qs), ca.vec(up), ca.vec(um)]
    lower = [np.tile(model.lower + settings.limit_margin, m), np.zeros(2 * n * steps)]
    upper = [np.tile(model.upper - settings.limit_margin, m), np.tile(vmax, 2 * steps)]
    if settings.fixed_start:
        lower[0][:n] = path.q_guess[0]
        upper[0][:n] = path.q_guess[0]
    guess_q = path.q_guess[:m].T
    guess_qdot = np.diff(path.q_guess, axis=0).T / path.dt
    guess = [guess_q.T.ravel(), np.maximum(guess_qdot, 0.0).T.ravel(),
             np.maximum(-guess_qdot, 0.0).T.ravel()]

    constraints = [ca.vec(fk(qs) - ca.DM(targets.T))]
    g_lo = [np.zeros(3 * m)]
    g_hi = [np.zeros(3 * m)]
    if free_time:
        assert q_cap is not None  # "fastest" always has its cap (fastest_under_cap)
        # Motion in displacements (u = q_dot dt) keeps the constraints linear in the variables.
        constraints.append(ca.vec(q_next - q_start - (up - um)))
        g_lo.append(np.zeros(n * steps))
        g_hi.append(np.zeros(n * steps))
        # speed: u+-_i <= v_max,i dt_k;  flow: sum f A u <= (Q_cap - Q_l) dt_k
        vm = ca.repmat(ca.DM(vmax), 1, steps)
        constraints += [ca.vec(up - vm * ca.repmat(dts, n, 1)),
                        ca.vec(um - vm * ca.repmat(dts, n, 1)),
                        ca.vec(joint_flow_rate - (q_cap / LPM - q_leak) * dts)]
        g_lo += [np.full(2 * n * steps, -np.inf), np.full(steps, -np.inf)]
        g_hi += [np.zeros(2 * n * steps), np.zeros(steps)]
        variables.append(ca.vec(dts))
        lower[1] = np.zeros(2 * n * steps)
        upper[1] = np.full(2 * n * steps, np.inf)
        lower.append(np.full(steps, settings.min_step_fraction * path.dt))
        upper.append(np.full(steps, settings.max_step_fraction * path.dt))
        guess[1] = guess[1] * path.dt
        guess[2] = guess[2] * path.dt
        guess.append(_feasible_durations(model, path, q_cap, settings))
        cost = ca.sum2(dts)
    else:
        constraints.append(ca.vec(q_next - q_start - (up - um) * path.dt))
        g_lo.append(np.zeros(n * steps))
        g_hi.append(np.zeros(n * steps))
        flow = joint_flow_rate + q_leak
        if objective == "mean_flow":
            cost = ca.sum2(flow) / steps
        else:
            peak = ca.MX.sym("peak")
            variables.append(peak)
            lower.append(np.array([0.0]))
            upper.append(np.array([np.inf]))
            guess_flow = model.joint_flows(path.q_guess[0], guess_qdot[:, 0]).sum() / LPM
            guess.append(np.array([max(guess_flow, 1.0) * 3.0]))
            constraints.append(ca.vec(flow - peak))
            g_lo.append(np.full(steps, -np.inf))
            g_hi.append(np.zeros(steps))
            # A vanishing mean-flow term picks, among the trajectories of least peak, one that
            # wastes no flow elsewhere (it moves the peak by < 1e-6 of itself).
            cost = peak + 1e-6 * ca.sum2(flow) / steps

    x = ca.vertcat(*variables)
    g = ca.vertcat(*constraints)
    solver = ca.nlpsol("whole_task", "ipopt", {"x": x, "f": cost, "g": g}, {
        "ipopt.tol": settings.tolerance,
        "ipopt.max_iter": settings.max_iterations,
        # Limits and the flow cap are hard: no bound relaxation, constraints met to 1e-10.
        "ipopt.bound_relax_factor": 0.0,
        "ipopt.constr_viol_tol": 1e-10,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
    })
    start = time.perf_counter()
    sol = solver(x0=np.concatenate(guess), lbx=np.concatenate(lower), ubx=np.concatenate(upper),
                 lbg=np.concatenate(g_lo), ubg=np.concatenate(g_hi))
    elapsed = time.perf_counter() - start
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    if not stats.get("success", False):
        raise OptimumError(f"IPOPT found no optimum for {objective}: {status} after "
                           f"{stats.get('iter_count', '?')} iterations")
    xs = np.asarray(sol["x"]).ravel()
    q_free = xs[: n * m].reshape(m, n)
    q = np.vstack([q_free, q_free[:1]]) if cyclic else q_free
    if free_time:
        durations = xs[n * m + 2 * n * steps: n * m + 2 * n * steps + steps].copy()
    else:
        durations = np.full(steps, path.dt)
    qdot = np.diff(q, axis=0) / durations[:, None]
    flows = np.array([model.joint_flows(q[k], qdot[k]).sum() for k in range(steps)])
    flows += settings.q_leak
    error = max(float(np.linalg.norm(model.tool_position(q[k]) - path.positions[k]))
                for k in range(steps + 1))
    return Optimum(objective=objective, q=q, qdot=qdot, durations=durations, system_flow=flows,
                   path_error=error, cyclic=cyclic, status=status,
                   iterations=int(stats.get("iter_count", -1)), solve_time=elapsed)
