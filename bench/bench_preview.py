"""The `preview` method (issue 17 item 2): step and QP solve time against `optimal` and FO.

1. Step time (wall clock, and the step's own CPU time, which preemption by other processes
   does not inflate) on the Section 4.2 circle (kinematic, the preview method's own run, each step
   with its real previous q_dot and plan): the whole preview step (warm start, QP build, solve,
   Resolution), and on the same states in the same run the `optimal` step and the paper's
   gradient-projection step (flow_optimization, eq 34). Median and p99. Goal of issue 17:
   p99 <= 5 ms in the node on the 2-core machine.
   Also the in-run QP solve alone (the persistent PIQP solver's update + solve).
2. QP solvers: the same horizon QPs (captured from the run) in their order: the configured
   persistent PIQP (multistage KKT, `update` between steps), PIQP's general sparse LDL^T set up
   cold per QP (what the method did before), every qpsolvers backend installed, cold, and OSQP
   warm-started from the previous answer where osqp is installed: median and p99 CPU time,
   failures and the worst relative objective gap to the configured solver's answer. The
   evidence behind `preview.solver: piqp` (resolution/preview_qp.py).

    python -m bench preview
"""

from __future__ import annotations

import os
import time

import numpy as np

from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution import ResolutionParams, Resolver, get_method
from hydroarm_control.resolution.preview import Preview, PreviewSettings, path_points
from hydroarm_control.resolution.preview_qp import HorizonLayout, HorizonQP, HorizonSolver

DURATION = 8.0  # s of the circle (the plan settles within the first seconds)
SOLVER_STATES = 60


def _ms(samples: list[float]) -> str:
    a = np.array(samples) * 1e3
    return f"median {np.median(a):7.3f} ms   p99 {np.percentile(a, 99):7.3f} ms"


def main() -> int:
    arm = ArmModel.from_config()
    cfg = arm.config
    dt = cfg.planner.control_period
    settings = PreviewSettings.from_config(cfg.preview)
    params = ResolutionParams.from_config(cfg)
    circle = CircleTarget.from_config(cfg.planner)
    planner = PotentialFieldPlanner.from_config(cfg.planner)
    reach = settings.horizon(dt)
    times = dt * np.arange(1, int(np.ceil(reach / dt - 1e-9)) + 1)
    print(f"preview: {settings.knots} knots x {settings.knot_spacing:g} s (horizon "
          f"{reach:.2f} s), solver {settings.solver}; Section 4.2 circle, {DURATION:g} s, "
          f"dt {dt * 1e3:g} ms")

    resolver = Resolver(arm, "preview", params)
    others = {name: get_method(name) for name in ("optimal", "flow_optimization")}
    captured: list[tuple[HorizonQP, np.ndarray]] = []
    t_solve: list[float] = []
    solve = HorizonSolver.solve

    def spy(self: HorizonSolver, qp: HorizonQP) -> np.ndarray:
        t0 = time.perf_counter()
        x = solve(self, qp)
        t_solve.append(time.perf_counter() - t0)
        if len(captured) < 10_000:
            captured.append((qp, x))
        return x

    HorizonSolver.solve = spy  # type: ignore[method-assign]
    t_step: dict[str, list[float]] = {"preview": [], "cpu": [], "solve": [], "predict": [],
                                      **{n: [] for n in others}}
    t_cpu = t_step["cpu"]  # the step's own CPU time: what it costs without being preempted
    q = np.array(cfg.planner.start_joints)
    x = arm.tool_position(q)
    flows = []
    try:
        for k in range(int(round(DURATION / dt))):
            t = k * dt
            xdot = planner.velocity(circle.point(t), x)
            previous = resolver.previous
            t0 = time.perf_counter()
            ahead = Preview(times=times, positions=planner.predict(
                path_points(circle, t + times - dt), x, dt))
            t_step["predict"].append(time.perf_counter() - t0)
            t0, c0 = time.perf_counter(), time.thread_time()
            res = resolver.step(q, xdot, preview=ahead)
            t_step["preview"].append(time.perf_counter() - t0)
            t_cpu.append(time.thread_time() - c0)
            for name, method in others.items():
                t0 = time.perf_counter()
                method.solve(arm, q, xdot, params, previous)
                t_step[name].append(time.perf_counter() - t0)
            flows.append(res.demand_flow_after)
            q = q + res.qdot * dt
            x = arm.tool_position(q)
    finally:
        HorizonSolver.solve = solve  # type: ignore[method-assign]
    t_step["solve"] = t_solve
    memory = resolver.memory
    print(f"steps {len(flows)}: QP solves {memory.solves}, fallbacks to optimal "
          f"{memory.fallbacks}, plans started afresh {memory.rollouts}; mean demand "
          f"{np.mean(flows) / LPM:.3f} L/min")
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} "
          "cores (figures under load when it is above the core count)")
    print("\n1. step time, same states, same run")
    for name, samples in t_step.items():
        label = {"predict": "eq 37 prediction of the path ahead",
                 "preview": "preview step (QP build + solve)",
                 "cpu": "  its CPU time (thread_time)",
                 "solve": "  of it the QP solve (PIQP update+solve)"}.get(name, f"{name} step")
        print(f"  {label:40s} {_ms(samples)}")
    _compare_solvers(captured, settings, arm.n)
    return 0


def _compare_solvers(captured: list[tuple[HorizonQP, np.ndarray]], settings: PreviewSettings,
                     n: int) -> None:
    import qpsolvers
    stride = max(1, len(captured) // SOLVER_STATES)
    sample = captured[::stride][:SOLVER_STATES]
    if not sample:
        print("\n2. no horizon QP captured")
        return
    layout = HorizonLayout.build(n, settings.knots,
                                 settings.knots - 1 if settings.acceleration_limit > 0.0 else 0,
                                 settings.step_acceleration > 0.0)
    print(f"\n2. the horizon QP ({len(captured)} captured, {layout.nv} variables, "
          f"{layout.eq.shape[0]} equalities, {layout.ineq.shape[0]} inequality rows; "
          f"{len(sample)} in order per candidate; CPU time per solve)")
    reference = [qp.objective(x) for qp, x in sample]

    def row(label: str, t_s: list[float], xs: list[np.ndarray | None]) -> None:
        failed, gap = 0, 0.0
        for (qp, _), x, ref in zip(sample, xs, reference, strict=True):
            if x is None:
                failed += 1
                continue
            gap = max(gap, abs(qp.objective(x) - ref) / max(1.0, abs(ref)))
        print(f"  {label:34s} {_ms(t_s)}   failed {failed}/{len(sample)}   worst relative "
              f"objective gap {gap:.1e}")

    def timed(fn: object) -> tuple[list[float], list[np.ndarray | None]]:
        t_s, xs = [], []
        for qp, _ in sample:
            t0 = time.thread_time()  # CPU time: a fair comparison on a shared machine
            try:
                x = fn(qp)  # type: ignore[operator]
            except Exception:  # noqa: BLE001 - a candidate's failure is a figure, not a crash
                x = None
            t_s.append(time.thread_time() - t0)
            xs.append(x)
        return t_s, xs

    persistent = HorizonSolver(layout, "piqp", settings.solver_tolerance)
    row("piqp multistage, updated (config)", *timed(persistent.solve))

    def piqp_cold(qp: HorizonQP) -> np.ndarray | None:
        return qpsolvers.solve_qp(qp.hessian(), qp.c, qp.g_ineq, qp.h_ineq, qp.a_eq, qp.b_eq,
                                  qp.lb, qp.ub, solver="piqp", eps_abs=settings.solver_tolerance,
                                  eps_rel=settings.solver_tolerance)
    row("piqp sparse LDL^T, cold (before)", *timed(piqp_cold))
    for backend in sorted(set(qpsolvers.available_solvers) - {"piqp"}):
        cold = HorizonSolver(layout, backend, settings.solver_tolerance)
        row(f"{backend}, cold (qpsolvers)", *timed(cold.solve))
    try:
        import osqp  # not a dependency: measured where installed
    except ImportError:
        print("  osqp warm-started: osqp not installed")
        return
    for eps in (1e-3, 1e-5):
        model: list[object] = []

        def osqp_warm(qp: HorizonQP, eps: float = eps, model: list[object] = model
                      ) -> np.ndarray | None:
            import scipy.sparse as sp
            nv = qp.c.shape[0]
            a = sp.vstack([qp.a_eq, qp.g_ineq, sp.eye(nv)]).tocsc()
            lo = np.concatenate([qp.b_eq, np.full(qp.h_ineq.shape[0], -np.inf), qp.lb])
            hi = np.concatenate([qp.b_eq, qp.h_ineq, qp.ub])
            if not model:
                m = osqp.OSQP()
                m.setup(qp.hess_upper, qp.c, a, lo, hi, eps_abs=eps, eps_rel=eps, verbose=False,
                        polish=True)
                model.append(m)
            else:
                model[0].update(q=qp.c, l=lo, u=hi, Px=qp.hess_upper.data, Ax=a.data)  # type: ignore[attr-defined]
            r = model[0].solve()  # type: ignore[attr-defined]
            return None if r.info.status_val not in (1, 2) else np.asarray(r.x)
        row(f"osqp warm-started, eps {eps:g}", *timed(osqp_warm))


if __name__ == "__main__":
    raise SystemExit(main())
