"""The `preview` method (issue 17 item 2): step and QP solve time against `optimal` and FO.

1. Step time on the Section 4.2 circle (kinematic, the preview method's own run, each step
   with its real previous q_dot and plan): the whole preview step (warm start, QP build, solve,
   Resolution), and on the same states in the same run the `optimal` step and the paper's
   gradient-projection step (flow_optimization, eq 34). Median and p99. Goal of issue 17:
   p99 <= 5 ms in the node on the 2-core machine.
2. QP solvers: the same horizon QPs (captured from the run) given to every qpsolvers backend
   installed, cold-started: median time, failures and the worst objective gap to the
   configured one (`preview.solver`). The evidence behind `preview.solver: piqp`.

    python -m bench preview
"""

from __future__ import annotations

import time

import numpy as np

from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution import ResolutionParams, Resolver, get_method
from hydroarm_control.resolution import preview as preview_module
from hydroarm_control.resolution.preview import Preview, PreviewSettings, path_points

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
    captured: list[tuple] = []
    solve_qp = preview_module._qpsolvers.solve_qp  # type: ignore[union-attr]

    def spy(*args: object, **kwargs: object) -> object:
        if len(captured) < 10_000:
            captured.append((args, kwargs))
        return solve_qp(*args, **kwargs)

    preview_module._qpsolvers.solve_qp = spy  # type: ignore[union-attr]
    t_step: dict[str, list[float]] = {"preview": [], "predict": [], **{n: [] for n in others}}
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
            t0 = time.perf_counter()
            res = resolver.step(q, xdot, preview=ahead)
            t_step["preview"].append(time.perf_counter() - t0)
            for name, method in others.items():
                t0 = time.perf_counter()
                method.solve(arm, q, xdot, params, previous)
                t_step[name].append(time.perf_counter() - t0)
            flows.append(res.demand_flow_after)
            q = q + res.qdot * dt
            x = arm.tool_position(q)
    finally:
        preview_module._qpsolvers.solve_qp = solve_qp  # type: ignore[union-attr]
    memory = resolver.memory
    print(f"steps {len(flows)}: QP solves {memory.solves}, fallbacks to optimal "
          f"{memory.fallbacks}, plans started afresh {memory.rollouts}; mean demand "
          f"{np.mean(flows) / LPM:.3f} L/min")
    print("\n1. step time, same states, same run")
    for name, samples in t_step.items():
        label = {"predict": "eq 37 prediction of the path ahead",
                 "preview": "preview step (QP build + solve)"}.get(name, f"{name} step")
        print(f"  {label:40s} {_ms(samples)}")

    print(f"\n2. the horizon QP ({len(captured)} captured; {SOLVER_STATES} cold-started per "
          "backend)")
    import qpsolvers
    stride = max(1, len(captured) // SOLVER_STATES)
    sample = captured[::stride][:SOLVER_STATES]
    reference = []
    for args, kwargs in sample:
        x_ref = qpsolvers.solve_qp(*args, **kwargs)
        p, c = args[0], args[1]
        reference.append(None if x_ref is None else 0.5 * x_ref @ (p @ x_ref) + c @ x_ref)
    for backend in sorted(qpsolvers.available_solvers):
        t_s: list[float] = []
        failed, gap = 0, 0.0
        for (args, kwargs), ref in zip(sample, reference, strict=True):
            kw = dict(kwargs, solver=backend)
            if backend != settings.solver:  # the tolerance keywords are PIQP's
                kw.pop("eps_abs", None)
                kw.pop("eps_rel", None)
            a = list(args)
            if backend in qpsolvers.dense_solvers:
                a = [m.toarray() if hasattr(m, "toarray") else m for m in a]
            t0 = time.perf_counter()
            try:
                xs = qpsolvers.solve_qp(*a, **kw)
            except Exception:  # noqa: BLE001 - a candidate's failure is a figure, not a crash
                xs = None
            t_s.append(time.perf_counter() - t0)
            if xs is None or ref is None:
                failed += 1
                continue
            p, c = args[0], args[1]
            gap = max(gap, abs(0.5 * xs @ (p @ xs) + c @ xs - ref) / max(1.0, abs(ref)))
        print(f"  {backend:10s} {_ms(t_s)}   failed {failed}/{len(sample)}   worst relative "
              f"objective gap {gap:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
