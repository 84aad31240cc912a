"""Every method against the whole-task optimum (issue 17 item 3, `--suite wholetask`).

On the Section 4.2 circle and on every held-out task (config/experiments/suites/heldout.yaml),
every registered resolution method runs kinematically (`kinematic_loop.run_circle`: perfect
tracking, 10 ms, eq 37 planner), and each is judged against the best any method could do on
the same task (`hydroarm_control.optimum`, IPOPT):

flow (no saturation)
    the pseudo-inverse's endpoint path over the task's window is the task; the whole-task
    optimum is the least mean demand flow along it at its timing (`min_mean_flow`, best of
    several start trajectories: the problem is not convex). Each method's **share of the
    whole-task achievable cut** (Q_PI - Q_m) / (Q_PI - Q_opt) is the registry's
    `whole_task_share`; the **per-step** figure beside it (`reduction_share`) uses the
    instantaneous bound (`flow_lower_bound`, one LP per step along the pseudo-inverse's run).
APF protocol (the paper's Section 4.3)
    the same eq 37 planner and target under a capped supply (the 4.3 file's Q_max/Q_f on the
    circle; the suite's 17/23.5-of-peak rule on the held-out tasks): **speed won back**
    (v_m - v_AS) / (v_unsat - v_AS), the registry's `speed_won_back`.
fastest traversal under Q_f
    the same geometric path, to be traversed as fast as the supply allows: the optimum is the
    least time along it with eq 23's budget, sum_i Q_i <= Q_f (demand Q_f + Q_l), at every step
    (`fastest_under_cap`), the budget every capped method keeps; every method follows
    the path (`traverse`: to the path point one step at the planner's speed cap ahead),
    its own flow handling slowing it where the cap binds. **Share of the achievable speed-up**
    (v_m - v_AS) / (v_opt - v_AS), the registry's `speed_up_share`; v_m / v_opt beside it.

Methods that do not keep the cap (pseudo_inverse, flow_optimization: no eq 20-21) are shown
with their peak demand and get no saturation figure. Solves of the optimum are cached on disk
by the hash of their inputs (`OptimumCache`), so a second job on the same code reuses them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.bags import metrics as bm
from hydroarm_control.experiments.metrics import EXPERIMENT_METRICS
from hydroarm_control.experiments.tasks import Suite, TargetPath, load_suite
from hydroarm_control.kinematic_loop import CircleRun, run_circle
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM
from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.optimum.cache import OptimumCache
from hydroarm_control.optimum.problem import (
    Optimum,
    OptimumSettings,
    TaskPath,
    fastest_under_cap,
    min_mean_flow,
)
from hydroarm_control.optimum.symbolic import FlowKinematics
from hydroarm_control.planning.planner import clip_speed
from hydroarm_control.resolution import ResolutionParams, Resolver, methods
from hydroarm_control.resolution.optimal import flow_lower_bound
from hydroarm_control.resolution.preview import Preview

CIRCLE_SETTLE = 5.0  # [s] the eq 37 lag settles the endpoint onto the circle (hydroarm-optimum)
END_TOLERANCE = 1e-4  # [m] traverse(): the end is reached this close along the path
TRAVERSE_TIME_LIMIT = 4.0  # traverse() gives up after this x the pseudo-inverse's time
MIN_SEGMENT = 1e-4  # [m] path samples closer than this are merged (a standing endpoint)
CAP_TOLERANCE = 1.001  # a step "passes Q_max" when its demand is above this x Q_max
OVER_CAP_SHARE = 0.05  # a run with more of its steps above Q_max gets no saturation figure
# Start trajectories of the flow optimum (not convex): preview's lap as a third start changed no
# figure of the study (8 tasks, 2026-12-15), so it is left out (a solve each).
OPTIMUM_STARTS = ("pseudo_inverse", "optimal")
# The table's order: the paper's four (Section 3), then every other registered method.
ORDER = ("pseudo_inverse", "anti_saturation", "flow_optimization",
         "anti_saturation_flow_optimization")


def study_methods() -> list[str]:
    """Every registered method, the paper's first."""
    names = list(methods())
    return [m for m in ORDER if m in names] + [m for m in names if m not in ORDER]


@dataclass(frozen=True)
class Task:
    """One task: the target, the start pose, the window and the two supplies (SI)."""

    name: str
    description: str
    target: TargetPath | None  # None: the config's eq 36 circle
    start_joints: tuple[float, ...] | None  # None: the config's
    window: tuple[float, float]  # [s] algorithm time: the task's path is the PI's over this
    free_supply: tuple[float, float] | None  # (Q_max, Q_f); None: the config's (Section 4.2)
    saturated_supply: tuple[float, float] | None  # None: the suite's rule on the PI's peak


@dataclass(frozen=True)
class MethodRow:
    """One method on one task: flow protocol, APF protocol under saturation, fastest traversal.
    SI; NaN where the method does not take part (e.g. no cap kept)."""

    method: str
    mean_flow: float  # [m^3/s] window mean of eq 22's demand, free supply
    whole_task_share: float  # fraction of (Q_PI - Q_opt)
    per_step_share: float  # fraction of (Q_PI - mean bound along the PI run)
    path_deviation: float  # [m] max distance from the PI's path, same step
    apf_speed: float  # [m/s] mean endpoint speed under saturation (eq 37 planner)
    apf_peak_flow: float  # [m^3/s]
    apf_over_cap: float  # share of the window's steps with demand above Q_max
    apf_won_back: float  # fraction of (v_unsat - v_AS)
    traverse_speed: float  # [m/s] path length / traversal time under Q_f
    traverse_peak_flow: float  # [m^3/s]
    traverse_over_cap: float  # share of the steps with demand above Q_max
    traverse_deviation: float  # [m] max distance from the path while traversing
    traverse_share: float  # fraction of (v_opt - v_AS)


@dataclass(frozen=True)
class TaskResult:
    task: str
    description: str
    steps: int
    dt: float
    path_length: float  # [m]
    q_pi: float  # [m^3/s] the pseudo-inverse's window mean
    optimum_flow: float  # [m^3/s] whole-task least mean flow along the PI's path
    per_step_bound: float  # [m^3/s] mean instantaneous bound along the PI's run
    q_max: float  # saturated supply [m^3/s]
    q_f: float
    v_unsaturated: float  # [m/s] the free PI's mean speed
    v_pi_own_timing: float  # [m/s] path length / the PI's own time
    optimum_time: float  # [s] fastest traversal under Q_f
    command_speed: float  # [m/s] the traversal's commanded speed (the planner's cap)
    rows: tuple[MethodRow, ...]
    optimum_solves: Mapping[str, float] = field(default_factory=dict)  # what -> wall s (0: cache)
    wall_time: float = 0.0

    @property
    def optimum_speed(self) -> float:
        return self.path_length / self.optimum_time if self.optimum_time > 0 else math.nan

    def row(self, method: str) -> MethodRow:
        return next(r for r in self.rows if r.method == method)


# ---- the optimum ------------------------------------------------------------------------------


def _best(solve: Any, kin: FlowKinematics, path: TaskPath, guesses: Sequence[FloatArray],
          settings: OptimumSettings, *args: float) -> Optimum:
    """The best solve over the start trajectories (the problem is not convex)."""
    found: list[Optimum] = []
    for g in guesses:
        try:
            found.append(solve(kin, replace(path, q_guess=g), *args, settings))
        except HydroarmError:
            continue
    if not found:
        raise HydroarmError("no start trajectory gave a whole-task optimum")
    return min(found, key=lambda o: o.total_time if o.objective == "fastest" else o.mean_flow)


# ---- the fastest-traversal protocol: follow the path as fast as the method's flow allows ----


def compact_path(positions: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The path without samples closer than MIN_SEGMENT to the previous kept one (a standing
    endpoint adds no geometry; a fastest traversal would pass it in no time)."""
    keep = [0]
    for k in range(1, len(positions)):
        if float(np.linalg.norm(positions[k] - positions[keep[-1]])) >= MIN_SEGMENT:
            keep.append(k)
    if keep[-1] != len(positions) - 1 and len(keep) > 1:
        keep[-1] = len(positions) - 1
    return positions[keep].copy(), q[keep].copy()


@dataclass(frozen=True)
class Traversal:
    method: str
    time: float  # [s] until the endpoint's projection reached the path's end (inf: never)
    length: float  # [m] the path's length
    peak_flow: float  # [m^3/s]
    max_deviation: float  # [m]
    over_cap: float = 0.0  # share of the steps whose demand passed Q_max

    @property
    def speed(self) -> float:
        return self.length / self.time if math.isfinite(self.time) and self.time > 0 \
            else 0.0


def _project(path: FloatArray, arc: FloatArray, x: FloatArray, lo: int, hi: int
             ) -> tuple[float, int, float]:
    """(arc length, segment, distance) of the nearest point of segments lo..hi-1 to x."""
    a, b = path[lo:hi], path[lo + 1:hi + 1]
    d = b - a
    den = np.maximum(np.einsum("ij,ij->i", d, d), 1e-18)
    u = np.clip(np.einsum("ij,ij->i", x - a, d) / den, 0.0, 1.0)
    near = a + u[:, None] * d
    dist = np.linalg.norm(near - x, axis=1)
    i = int(np.argmin(dist))
    seg = lo + i
    return float(arc[seg] + u[i] * math.sqrt(den[i])), seg, float(dist[i])


def _point_at(path: FloatArray, arc: FloatArray, s: FloatArray) -> FloatArray:
    s = np.clip(s, 0.0, arc[-1])
    return np.column_stack([np.interp(s, arc, path[:, c]) for c in range(3)])


def traverse(model: ArmModel, method: str, path: FloatArray, q0: FloatArray, *, speed: float,
             time_limit: float, params: ResolutionParams | None = None,
             preview_horizon: float = 0.0) -> Traversal:
    """Follow `path` (M+1, 3) from q0 (on its start) to its end, kinematically, as fast as the
    method lets it: each step the endpoint is commanded to the path point one step of `speed`
    ahead of its projection s, v = (p(s + speed dt) - x) / dt clipped to `speed` (a short-
    lookahead pursuit: round a corner, back onto the path when off it). The method's own flow
    handling (eqs 20-21, the QP's scale) slows it where the supply binds; the time until s
    reaches the end is the method's traversal time. Progress along the path never goes back
    (a path that doubles back on itself is followed in order). A preview method sees the path
    ahead at the commanded pace."""
    dt = model.config.planner.control_period
    p = params if params is not None else ResolutionParams.from_config(model.config)
    resolver = Resolver(model, method, p)
    seg_len = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = float(arc[-1])
    q = np.array(q0, dtype=np.float64)
    x = model.tool_position(q)
    seg, s = 0, 0.0
    peak, worst, over = 0.0, 0.0, 0
    q_max = CAP_TOLERANCE * model.config.hydraulics.q_max
    n_ahead = int(math.ceil(preview_horizon / dt - 1e-9))
    steps = int(math.ceil(time_limit / dt))
    for k in range(steps):
        # Only as far along as one step can reach: a path that passes a place twice (laps,
        # a figure-eight's crossing) is not short-cut to its later pass.
        reach = int(np.searchsorted(arc, s + 2.0 * speed * dt + END_TOLERANCE, side="right"))
        s, seg, dist = _project(path, arc, x, seg, max(min(reach, len(path) - 1), seg + 1))
        worst = max(worst, dist)
        if s >= total - END_TOLERANCE:
            return Traversal(method, k * dt, total, peak, worst, over / max(k, 1))
        carrot = _point_at(path, arc, np.array([s + speed * dt]))[0]
        xdot = clip_speed((carrot - x) / dt, speed)
        ahead = None
        if resolver.uses_preview and n_ahead > 0:
            times = dt * np.arange(1, n_ahead + 1, dtype=np.float64)
            ahead = Preview(times=times, positions=_point_at(path, arc, s + speed * times))
        res = resolver.step(q, xdot, preview=ahead)
        peak = max(peak, float(res.demand_flow_after))
        over += int(res.demand_flow_after > q_max)
        q = q + res.qdot * dt
        x = model.tool_position(q)
    return Traversal(method, math.inf, total, peak, worst, over / max(steps, 1))


# ---- one task --------------------------------------------------------------------------------


def circle_task(model: ArmModel, saturated: tuple[float, float]) -> Task:
    """The Section 4.2 circle: one lap after CIRCLE_SETTLE, the config's (4.2) supply free, the
    Section 4.3 supply `saturated`."""
    omega = model.config.planner.circle.omega
    return Task("section_4_2", "Section 4.2 circle (eq 36), one lap", None, None,
                (CIRCLE_SETTLE, CIRCLE_SETTLE + 2.0 * math.pi / omega), None, saturated)


def heldout_tasks(suite: Suite) -> list[Task]:
    return [Task(t.name, t.description, t.path, t.start_joints, (t.settle, t.duration),
                 (suite.free_q_max, suite.free_q_f), None) for t in suite.tasks]


def _model(base: ArmModel, supply: tuple[float, float] | None) -> ArmModel:
    if supply is None:
        return base
    return ArmModel(base.config.with_hydraulics(q_max=supply[0], q_f=supply[1]))


def _run(model: ArmModel, task: Task, method: str, duration: float) -> CircleRun:
    return run_circle(model, method, duration=duration, target=task.target,
                      start_joints=task.start_joints)


def evaluate_task(task: Task, suite_rule: tuple[float, float] = (17.0 / 23.5, 15.0 / 17.0),
                  methods_: Sequence[str] | None = None, cache_dir: Path | None = None,
                  base: ArmModel | None = None) -> TaskResult:
    """Every method on one task under the three protocols (see the module docstring)."""
    t_start = time.monotonic()
    arm0 = base if base is not None else ArmModel.from_config()
    names = list(methods_) if methods_ is not None else study_methods()
    if "pseudo_inverse" not in names or "anti_saturation" not in names:
        raise HydroarmError("the study needs pseudo_inverse and anti_saturation (its baselines)")
    free = _model(arm0, task.free_supply)
    dt = free.config.planner.control_period
    w0, w1 = (int(round(w / dt)) for w in task.window)
    duration = (w1 + 1) * dt
    kin = FlowKinematics.of(free)
    settings = OptimumSettings(q_leak=free.config.hydraulics.q_leak)
    cache = OptimumCache(cache_dir)
    solves: dict[str, float] = {}

    # -- flow protocol, free supply
    runs = {m: _run(free, task, m, duration) for m in names}
    pi = runs["pseudo_inverse"]
    path = TaskPath(positions=pi.position[w0:w1 + 1].copy(), dt=dt,
                    q_guess=pi.q[w0:w1 + 1].copy())
    guesses = [runs[m].q[w0:w1 + 1].copy() for m in OPTIMUM_STARTS if m in runs]
    # The best of several starts: every start is part of the key.
    key = cache.key_of("mean_flow", (path.positions, *guesses, kin.lower, kin.upper,
                                     kin.velocity_limits, kin.area_extend, kin.area_retract),
                       (path.dt, settings))
    hit, solves["min_mean_flow"] = cache.solved(key, lambda: {
        "mean_flow": _best(min_mean_flow, kin, path, guesses, settings).mean_flow})
    q_opt = float(hit["mean_flow"])
    q_pi = float(np.mean(pi.demand_flow[w0:w1]))
    params = ResolutionParams.from_config(free.config)
    bounds = []
    for k in range(w0, w1):
        xa = free.position_jacobian(pi.q[k]) @ pi.qdot[k]
        try:
            bounds.append(flow_lower_bound(free, pi.q[k], xa, params))
        except Exception:  # noqa: BLE001 (a failed LP is skipped, as in the bag analysis)
            continue
    bound = float(np.mean(bounds)) if bounds else math.nan

    # -- APF protocol under saturation
    if task.saturated_supply is not None:
        q_max, q_f = task.saturated_supply
    else:
        q_max = suite_rule[0] * float(np.max(pi.demand_flow))
        q_f = suite_rule[1] * q_max
    sat = _model(arm0, (q_max, q_f))
    sat_runs = {m: _run(sat, task, m, duration) for m in names}
    v_unsat = float(np.mean(pi.endpoint_speed[w0:w1]))

    # -- fastest traversal under Q_f
    geo, geo_q = compact_path(path.positions, path.q_guess)
    geo_path = TaskPath(positions=geo, dt=dt, q_guess=geo_q)
    closed = float(np.linalg.norm(geo[-1] - geo[0])) < settings.closure_tolerance
    # A traversal from start to end: never a cycle (the lap must be gone round once).
    open_settings = replace(settings, closure_tolerance=0.0) if closed else settings
    # Eq 23's budget, the one every capped method keeps: joint flows sum_i Q_i <= Q_f, so the
    # demand Q_f + Q_l (eq 17).
    cap = q_f + settings.q_leak
    key = cache.key("fastest", geo_path, open_settings, kin, cap)
    hit, solves["fastest_under_cap"] = cache.solved(key, lambda: {
        "total_time": fastest_under_cap(kin, geo_path, cap, open_settings).total_time})
    t_opt = float(hit["total_time"])
    pi_time = path.duration
    speed = free.config.planner.max_speed
    sat_params = ResolutionParams.from_config(sat.config)
    trav = {}
    from hydroarm_control.resolution.preview import preview_reach
    for m in names:
        trav[m] = traverse(sat, m, geo, geo_q[0], speed=speed,
                           time_limit=TRAVERSE_TIME_LIMIT * pi_time, params=sat_params,
                           preview_horizon=preview_reach(sat, dt))
    length = float(np.linalg.norm(np.diff(geo, axis=0), axis=1).sum())
    v_opt = length / t_opt

    rows = []
    v_as = float(np.mean(sat_runs["anti_saturation"].endpoint_speed[w0:w1]))
    v_as_trav = trav["anti_saturation"].speed
    for m in names:
        r, s, tr = runs[m], sat_runs[m], trav[m]
        q_m = float(np.mean(r.demand_flow[w0:w1]))
        apf_peak = float(np.max(s.demand_flow[w0:w1]))
        apf_over = float(np.mean(s.demand_flow[w0:w1] > CAP_TOLERANCE * q_max))
        keeps, keeps_t = apf_over <= OVER_CAP_SHARE, tr.over_cap <= OVER_CAP_SHARE
        v = float(np.mean(s.endpoint_speed[w0:w1]))
        won = bm.speed_won_back(v, v_as, v_unsat)
        up = bm.fraction_of_reduction(-v_as_trav, -tr.speed, -v_opt)  # (v - v_AS)/(v_opt - v_AS)
        if not math.isfinite(tr.time):
            up = None  # never reached the end: no share
        rows.append(MethodRow(
            method=m, mean_flow=q_m,
            whole_task_share=_nan(bm.fraction_of_reduction(q_pi, q_m, q_opt)),
            per_step_share=_nan(bm.fraction_of_reduction(q_pi, q_m, bound)),
            path_deviation=float(np.max(np.linalg.norm(
                r.position[w0:w1 + 1] - path.positions, axis=1))),
            apf_speed=v, apf_peak_flow=apf_peak, apf_over_cap=apf_over,
            apf_won_back=_nan(won) / 100.0 if keeps else math.nan,
            traverse_speed=tr.speed, traverse_peak_flow=tr.peak_flow,
            traverse_over_cap=tr.over_cap,
            traverse_deviation=tr.max_deviation,
            traverse_share=_nan(up) if keeps_t else math.nan))
    return TaskResult(
        task=task.name, description=task.description, steps=path.steps, dt=dt,
        path_length=path.length, q_pi=q_pi, optimum_flow=q_opt, per_step_bound=bound,
        q_max=q_max, q_f=q_f, v_unsaturated=v_unsat, v_pi_own_timing=length / pi_time,
        optimum_time=t_opt, command_speed=speed, rows=tuple(rows), optimum_solves=solves,
        wall_time=time.monotonic() - t_start)


def _nan(x: float | None) -> float:
    return math.nan if x is None else float(x)


# ---- the study -----------------------------------------------------------------------------


def study_tasks(model: ArmModel, suite: Suite | None = None) -> list[Task]:
    """The 4.2 circle (4.3 supply under saturation, from config/experiments/section_4_3.yaml)
    and every held-out task."""
    from hydroarm_control.experiments.protocol import load_protocol

    s43 = load_protocol("section_4_3")
    suite = suite if suite is not None else load_suite()
    return [circle_task(model, (s43.q_max, s43.q_f)), *heldout_tasks(suite)]


def run_study(tasks: Sequence[Task], *, suite: Suite | None = None, jobs: int = 1,
              cache_dir: Path | None = None,
              methods_: Sequence[str] | None = None) -> list[TaskResult]:
    """Every task (one per worker process when jobs > 1)."""
    suite = suite if suite is not None else load_suite()
    rule = (suite.saturated_share_of_peak, suite.saturated_q_f_share)
    if jobs <= 1:
        return [evaluate_task(t, rule, methods_, cache_dir) for t in tasks]
    n = len(tasks)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(evaluate_task, tasks, [rule] * n, [methods_] * n,
                             [cache_dir] * n))


# ---- output ----------------------------------------------------------------------------------


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _num(x: float, scale: float, d: int) -> str:
    return "n/a" if not math.isfinite(x) else f"{x * scale:.{d}f}"


def _cell(speed: float, share: float, peak: float, over: float) -> str:
    """`speed [mm/s]: share`, and the peak demand [L/min] with the share of steps above Q_max
    when the run passed it."""
    if speed == 0.0:  # traverse(): the end not reached within its time limit
        return f"did not reach the end in {TRAVERSE_TIME_LIMIT:g}x PI's time"
    text = f"{_num(speed, 1e3, 1)}: {_pct(share)}"
    if over > 0.0:
        text += f" (peak {peak / LPM:.1f}, {100 * over:.0f} % of steps > Q_max)"
    return text


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def study_section(results: Sequence[TaskResult], command: str, wall_time: float) -> str:
    """The report's section: one table per protocol, methods as columns."""
    reg = EXPERIMENT_METRICS
    names = [r.method for r in results[0].rows] if results else []
    solve_wall = sum(v for r in results for v in r.optimum_solves.values())
    cached = sum(1 for r in results for v in r.optimum_solves.values() if v == 0.0)
    out = ["## Every method against the whole-task optimum (issue 17)", "",
           f"Generated by `{command}`: {len(results)} tasks x {len(names)} methods x 3 "
           f"protocols, kinematic (perfect tracking, 10 ms), in {wall_time:.0f} s wall time; "
           f"the whole-task optima took {solve_wall:.0f} s of it ({cached} of "
           f"{sum(len(r.optimum_solves) for r in results)} from the cache). "
           "The task is the pseudo-inverse's endpoint path over the window (the circle: one lap "
           f"after {CIRCLE_SETTLE:g} s; a held-out task: settle to end). Nothing here was tuned "
           "on the held-out tasks.", ""]
    label = reg["whole_task_share"].title
    rows = []
    for r in results:
        rows.append([r.task, _num(r.q_pi, 1 / LPM, 3), _num(r.optimum_flow, 1 / LPM, 3),
                     _num(r.per_step_bound, 1 / LPM, 3),
                     *(_pct(x.whole_task_share) for x in r.rows)])
    out += [f"### {label[0].upper() + label[1:]} (no saturation)", "",
            "(Q_PI - Q_method) / (Q_PI - Q_opt), window means of the demand flow (eq 22), Q_opt "
            "the least mean flow any trajectory along the pseudo-inverse's path at its timing "
            "reaches (`hydroarm-optimum`): 0 is the pseudo-inverse, 100 % the whole-task "
            "optimum. The circle uses the config's Section 4.2 supply, the held-out tasks the "
            "suite's free supply.", "",
            _table(["task", "Q_PI [L/min]", "whole-task optimum [L/min]",
                    "per-step bound along PI [L/min]", *names], rows), ""]
    rows = [[r.task, *(_pct(x.per_step_share) for x in r.rows)] for r in results]
    out += [f"### Second figure: {reg['reduction_share'].title}", "",
            "(Q_PI - Q_method) / (Q_PI - B), B the instantaneous bound (`flow_lower_bound`) "
            "averaged along the pseudo-inverse's run. It bounds one step from an inherited "
            "state, not a method that chooses its states, so above 100 % is possible.", "",
            _table(["task", *names], rows), ""]
    rows = [[r.task, *(_num(x.mean_flow, 1 / LPM, 3) + f" ({_num(x.path_deviation, 1e3, 1)})"
                       for x in r.rows)] for r in results]
    out += ["Window mean demand flow [L/min] (largest distance from the pseudo-inverse's path "
            "[mm]): a method that leaves the path changes the task.", "",
            _table(["task", *names], rows), ""]
    rows = []
    for r in results:
        rows.append([r.task, f"{r.q_max / LPM:.2f} / {r.q_f / LPM:.2f}",
                     _num(r.v_unsaturated, 1e3, 1),
                     *(_cell(x.apf_speed, x.apf_won_back, x.apf_peak_flow, x.apf_over_cap)
                       for x in r.rows)])
    out += [f"### {reg['speed_won_back'].title[0].upper()}"
            f"{reg['speed_won_back'].title[1:]}: the paper's APF-planner protocol", "",
            "The eq 37 planner and the task's target under a capped supply (Q_max / Q_f; the "
            "circle at Section 4.3's, a held-out task at 17/23.5 of its pseudo-inverse's peak "
            "demand, Q_f 15/17 of that): average endpoint speed [mm/s] and "
            "(v - v_AS) / (v_unsat - v_AS), v_unsat the free pseudo-inverse's. A run whose "
            "demand passed Q_max shows its peak [L/min] and on how many steps; with more than "
            f"{100 * OVER_CAP_SHARE:g} % of its steps above Q_max (no eqs 20-21: the pump would "
            "saturate) it gets no share.", "",
            _table(["task", "Q_max / Q_f [L/min]", "v_unsat [mm/s]", *names], rows), ""]
    rows = []
    for r in results:
        rows.append([r.task, _num(r.optimum_time, 1, 3), _num(r.optimum_speed, 1e3, 1),
                     _num(r.v_pi_own_timing, 1e3, 1),
                     *(_cell(x.traverse_speed, x.traverse_share, x.traverse_peak_flow,
                             x.traverse_over_cap) for x in r.rows)])
    out += [f"### {reg['speed_up_share'].title[0].upper()}{reg['speed_up_share'].title[1:]}: "
            "the fastest traversal of the path under Q_f", "",
            "The same path to be traversed as fast as the supply allows. The whole-task optimum "
            "is the least time along it with eq 23's budget at every step, sum_i Q_i <= Q_f "
            "(demand Q_f + Q_l; `fastest_under_cap`, free timing), the budget every capped "
            "method keeps; each method follows the path, commanded each step to the path "
            f"point one step at the planner's speed cap ({_speeds(results)} mm/s) ahead of its "
            "projection, its flow handling slowing it where the cap binds. Average speed = "
            "path length / time to its end [mm/s], and "
            "(v - v_AS) / (v_opt - v_AS) with v_AS anti_saturation's traversal; peaks and "
            "shares as in the APF table.", "",
            _table(["task", "optimum time [s]", "v_opt [mm/s]", "PI own timing [mm/s]",
                    *names], rows), ""]
    return "\n".join(out)


def _speeds(results: Sequence[TaskResult]) -> str:
    return "/".join(sorted({f"{r.command_speed * 1e3:.0f}" for r in results}))


def study_json(results: Sequence[TaskResult]) -> dict[str, Any]:
    """The figures in SI, shares as fractions (NaN as null)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        return v
    out = []
    for r in results:
        d = {k: clean(getattr(r, k)) for k in (
            "task", "description", "steps", "dt", "path_length", "q_pi", "optimum_flow",
            "per_step_bound", "q_max", "q_f", "v_unsaturated", "v_pi_own_timing",
            "optimum_time", "command_speed", "wall_time")}
        d["optimum_speed"] = clean(r.optimum_speed)
        d["optimum_solve_s"] = dict(r.optimum_solves)
        d["methods"] = [{k: clean(v) for k, v in vars(x).items()} for x in r.rows]
        out.append(d)
    return {"units": "SI (m^3/s, m/s, m, s); shares as fractions", "tasks": out}
