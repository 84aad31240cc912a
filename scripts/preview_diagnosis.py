"""Why the receding-horizon `preview` method showed no foresight gain (issue 17 item 2).

Kinematic Section 4.2 circle (perfect tracking, k_v = 1, 10 ms, the config's supply): one lap
after 5 s, as `hydroarm-optimum circle`. Each variant prints the lap's mean demand flow, its
average endpoint speed, its path deviation from the pseudo-inverse's lap and its share of the
whole-task achievable cut (Q_PI - Q) / (Q_PI - Q_opt), Q_opt the whole-task optimum along the
pseudo-inverse's lap (hydroarm_control.optimum, IPOPT).

    python scripts/preview_diagnosis.py sweep          # SQP preview: knots x spacing
    python scripts/preview_diagnosis.py sweep --grid 20:0.05:3   # 3 SQP iterations per step
    python scripts/preview_diagnosis.py nlp            # closed-loop receding horizon by IPOPT
    python scripts/preview_diagnosis.py nlp --nlp 100:10  # ... with a terminal cost to the optimum
    python scripts/preview_diagnosis.py openloop       # converged QP plan vs the horizon NLP
    python scripts/preview_diagnosis.py heldout        # the held-out suite (nothing tuned there)
    python scripts/preview_diagnosis.py final          # the shipped settings, and ablated
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

import numpy as np

from hydroarm_control.kinematic_loop import CircleRun, run_circle
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM
from hydroarm_control.optimum.paths import circle_lap
from hydroarm_control.optimum.problem import OptimumSettings, TaskPath, min_mean_flow
from hydroarm_control.optimum.symbolic import FlowKinematics
from hydroarm_control.resolution import preview as pv

SETTLE = 5.0


def lap_slice(arm: ArmModel) -> slice:
    dt = arm.config.planner.control_period
    steps = int(round(2.0 * math.pi / arm.config.planner.circle.omega / dt))
    start = int(round(SETTLE / dt))
    return slice(start, start + steps)


def duration(arm: ArmModel) -> float:
    s = lap_slice(arm)
    return (s.stop + 1) * arm.config.planner.control_period


class Judge:
    """The pseudo-inverse lap and the whole-task optimum along it."""

    def __init__(self, arm: ArmModel) -> None:
        self.arm = arm
        self.lap = lap_slice(arm)
        path, run = circle_lap(arm, "pseudo_inverse", settle=SETTLE)
        opt_path, _ = circle_lap(arm, "optimal", settle=SETTLE)
        kin = FlowKinematics.of(arm)
        settings = OptimumSettings(q_leak=arm.config.hydraulics.q_leak)
        best = None
        for g in (path.q_guess, opt_path.q_guess):
            o = min_mean_flow(kin, dataclasses.replace(path, q_guess=g), settings)
            if best is None or o.mean_flow < best.mean_flow:
                best = o
        assert best is not None
        self.optimum = best
        self.path = path
        self.q_pi = float(np.mean(run.demand_flow[self.lap]))
        self.q_opt = best.mean_flow

    def row(self, name: str, run: CircleRun, extra: str = "") -> str:
        lap = self.lap
        q = float(np.mean(run.demand_flow[lap]))
        pos = run.position[lap.start:lap.stop + 1]
        dev = float(np.max(np.linalg.norm(pos - self.path.positions, axis=1)))
        speed = float(np.mean(run.endpoint_speed[lap]))
        share = (self.q_pi - q) / (self.q_pi - self.q_opt)
        st = run.step_time[lap]
        rough = float(np.max(np.abs(np.diff(run.qdot[lap], axis=0))))
        return (f"{name:40s} {q / LPM:8.3f} {speed * 1e3:7.1f} {dev * 1e3:7.1f} "
                f"{share * 100:7.1f}% {np.median(st) * 1e3:7.2f} {math.degrees(rough):8.2f} "
                f"{math.degrees(run.worst_limit_margin):7.2f} {extra}")

    def header(self) -> str:
        return (f"lap: Q_PI {self.q_pi / LPM:.3f} L/min, whole-task optimum "
                f"{self.q_opt / LPM:.3f} L/min\n"
                f"{'variant':40s} {'Q L/min':>8s} {'mm/s':>7s} {'dev mm':>7s} {'share':>8s} "
                f"{'med ms':>7s} {'dqd deg/s':>8s} {'margin':>7s}")


def with_preview(settings: pv.PreviewSettings) -> None:
    """Swap the registered preview method's settings (this process only)."""
    from hydroarm_control.resolution import registry
    registry._METHODS["preview"] = pv.PreviewMethod(settings=settings)  # noqa: SLF001


RHO: float | None = None  # --rho: the smoothness weight of optimal and preview


def run(arm: ArmModel, method: str, horizon: float = 1.0) -> CircleRun:
    from hydroarm_control.resolution import ResolutionParams
    params = ResolutionParams.from_config(arm.config)
    if RHO is not None:
        assert params.optimal is not None
        params = dataclasses.replace(params, optimal=dataclasses.replace(
            params.optimal, smoothness_weight=RHO))
    return run_circle(arm, method, params=params, duration=duration(arm),
                      preview_horizon=horizon)


def cmd_sweep(arm: ArmModel, judge: Judge, args: argparse.Namespace) -> None:
    print(judge.header())
    if not args.no_baselines:
        for m in ("pseudo_inverse", "optimal"):
            print(judge.row(m, run(arm, m)), flush=True)
    base = pv.PreviewSettings()
    for knots, spacing, iters in args.grid:
        s = dataclasses.replace(base, knots=knots, knot_spacing=spacing,
                                terminal_weight=args.terminal_weight, sqp_iterations=iters,
                                path_weight=args.path_weight, step_weight=args.step_weight)
        with_preview(s)
        t0 = time.perf_counter()
        r = run(arm, "preview", horizon=0.01 + knots * spacing + 0.01)
        print(judge.row(f"preview H={knots} h={spacing} it={iters}", r,
                        f"({time.perf_counter() - t0:.0f} s)"), flush=True)


class HorizonNLP:
    """The receding-horizon problem solved exactly (IPOPT) over N steps of dt from a fixed q_0:
    min mean flow (eqs 17-19) s.t. f(q_j) = x_j (eq 12), q_(j+1) = q_j + q_dot_j dt, Table 1
    limits less the optimal method's margin, speed limits; plus w |q_N - q_T|^2 if w > 0."""

    def __init__(self, arm: ArmModel, steps: int, terminal_weight: float = 0.0) -> None:
        import casadi as ca
        kin = FlowKinematics.of(arm)
        self.kin, self.n, self.steps = kin, arm.n, steps
        n, N = arm.n, steps
        dt = arm.config.planner.control_period
        self.dt = dt
        margin = arm.config.optimal.joint_limit_margin
        q = ca.MX.sym("q", n, N + 1)
        up = ca.MX.sym("up", n, N)
        um = ca.MX.sym("um", n, N)
        targets = ca.MX.sym("x", 3, N)
        q_t = ca.MX.sym("qT", n)
        fk = kin.position.map(N)
        ratio = kin.ratio.map(N)
        a1 = ca.DM(kin.area_extend) / LPM
        a2 = ca.DM(kin.area_retract) / LPM
        f = ratio(q[:, :-1])
        flow = ca.sum1(f * (ca.repmat(a1, 1, N) * up + ca.repmat(a2, 1, N) * um))
        cost = ca.sum2(flow) / N
        if terminal_weight > 0.0:
            cost = cost + terminal_weight * ca.sumsqr(q[:, -1] - q_t)
        g = ca.vertcat(ca.vec(fk(q[:, 1:]) - targets),
                       ca.vec(q[:, 1:] - q[:, :-1] - (up - um) * dt))
        x = ca.vertcat(ca.vec(q), ca.vec(up), ca.vec(um))
        self.solver = ca.nlpsol("rh", "ipopt", {"x": x, "f": cost, "g": g,
                                                "p": ca.vertcat(ca.vec(targets), q_t)},
                                {"ipopt.tol": 1e-8, "ipopt.print_level": 0, "ipopt.sb": "yes",
                                 "print_time": False, "ipopt.max_iter": 500,
                                 "ipopt.bound_relax_factor": 0.0})
        vmax = kin.velocity_limits
        self.lbx = np.concatenate([np.tile(kin.lower + margin, N + 1), np.zeros(2 * n * N)])
        self.ubx = np.concatenate([np.tile(kin.upper - margin, N + 1), np.tile(vmax, 2 * N)])
        self.ng = 3 * N + n * N
        self.guess: np.ndarray | None = None

    def solve(self, q0: np.ndarray, targets: np.ndarray, q_t: np.ndarray | None) -> np.ndarray:
        """q_dot_0 of the horizon optimum from q0 along targets (N, 3)."""
        n, N = self.n, self.steps
        if self.guess is None:  # pseudo-inverse rollout
            qs = [q0]
            for x in targets:
                jac = self.arm_jac(qs[-1])
                qs.append(qs[-1] + np.linalg.pinv(jac) @ (x - self.kin.tool_position(qs[-1])))
            guess_q = np.array(qs)
        else:
            guess_q = np.vstack([q0, self.guess[2:], self.guess[-1:]])
        qd = np.diff(guess_q, axis=0) / self.dt
        x0 = np.concatenate([guess_q.ravel(), np.maximum(qd, 0).ravel(),
                             np.maximum(-qd, 0).ravel()])
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        lbx[:n] = q0
        ubx[:n] = q0
        p = np.concatenate([targets.ravel(), q_t if q_t is not None else np.zeros(n)])
        sol = self.solver(x0=x0, lbx=lbx, ubx=ubx, lbg=np.zeros(self.ng), ubg=np.zeros(self.ng),
                          p=p)
        xs = np.asarray(sol["x"]).ravel()
        qsol = xs[:n * (N + 1)].reshape(N + 1, n)
        self.guess = qsol
        return (qsol[1] - qsol[0]) / self.dt

    arm_jac = None  # set by the caller (the position Jacobian)


def run_nlp(arm: ArmModel, judge: Judge, steps: int, terminal_weight: float,
            start: float) -> CircleRun:
    """Closed loop: `optimal` until `start` s, then the horizon NLP every step."""
    from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
    from hydroarm_control.resolution.paper import task_jacobian
    cfg = arm.config
    dt = cfg.planner.control_period
    circle = CircleTarget.from_config(cfg.planner)
    planner = PotentialFieldPlanner.from_config(cfg.planner)
    nlp = HorizonNLP(arm, steps, terminal_weight)
    nlp.arm_jac = lambda q: task_jacobian(arm, q)  # type: ignore[assignment]
    warm = run_circle(arm, "optimal", duration=start)
    total = int(round(duration(arm) / dt))
    k0 = warm.steps
    q = np.vstack([warm.q, np.empty((total - k0, arm.n))])
    qdot = np.vstack([warm.qdot, np.empty((total - k0, arm.n))])
    pos = np.vstack([warm.position, np.empty((total - k0, 3))])
    demand = np.concatenate([warm.demand_flow, np.empty(total - k0)])
    step_time = np.concatenate([warm.step_time, np.empty(total - k0)])
    lap = judge.lap
    q_star = judge.optimum.q[:-1]  # cyclic lap, index 0 at lap.start
    for k in range(k0, total):
        t = k * dt
        times = dt * np.arange(1, steps + 1)
        ahead = planner.predict(circle.points(t + times - dt), pos[k], dt)
        q_t = q_star[(k + steps - lap.start) % q_star.shape[0]] if terminal_weight > 0 else None
        t0 = time.perf_counter()
        qd = nlp.solve(q[k], ahead, q_t)
        step_time[k] = time.perf_counter() - t0
        qdot[k] = qd
        demand[k] = float(arm.joint_flows(q[k], qd).sum()) + cfg.hydraulics.q_leak
        q[k + 1] = q[k] + qd * dt
        pos[k + 1] = arm.tool_position(q[k + 1])
    nan = np.full(total, np.nan)
    return CircleRun(method="rh_nlp", dt=dt, t=np.arange(total) * dt, q=q, qdot=qdot,
                     position=pos, target=np.zeros((total, 3)), xdot_command=np.zeros((total, 3)),
                     demand_flow=demand, demand_flow_before=nan, k_n=nan,
                     saturated=np.zeros(total, dtype=bool), step_time=step_time,
                     lower=np.array(arm.lower), upper=np.array(arm.upper))


def cmd_nlp(arm: ArmModel, judge: Judge, args: argparse.Namespace) -> None:
    print(judge.header())
    for steps, w in args.nlp:
        t0 = time.perf_counter()
        r = run_nlp(arm, judge, steps, w, args.start)
        print(judge.row(f"rh_nlp N={steps} w_T={w:g}", r, f"({time.perf_counter() - t0:.0f} s)"),
              flush=True)


def cmd_openloop(arm: ArmModel, judge: Judge, args: argparse.Namespace) -> None:
    """One state of the optimal run at t = 6 s: the SQP plan iterated to convergence against
    the exact horizon optimum, both judged by the true eq 19 flow and the path error."""
    from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
    from hydroarm_control.resolution import ResolutionParams
    from hydroarm_control.resolution.paper import task_jacobian
    cfg = arm.config
    dt = cfg.planner.control_period
    base = run_circle(arm, "optimal", duration=6.0)
    k = base.steps
    q0, x0 = base.q[k], base.position[k]
    circle = CircleTarget.from_config(cfg.planner)
    planner = PotentialFieldPlanner.from_config(cfg.planner)
    steps = 100
    times = dt * np.arange(1, steps + 1)
    ahead = planner.predict(circle.points(k * dt + times - dt), x0, dt)
    xdot = planner.velocity(circle.point(k * dt), x0)
    nlp = HorizonNLP(arm, steps, 0.0)
    nlp.arm_jac = lambda q: task_jacobian(arm, q)  # type: ignore[assignment]
    nlp.solve(q0, ahead, None)
    def judge_plan(name: str, knots_t: np.ndarray, knots_q: np.ndarray) -> None:
        # resample the plan at 10 ms (linear in joint space between knots) and judge it
        tt = np.concatenate([[0.0], times])
        qq = np.column_stack([np.interp(tt, knots_t, knots_q[:, c]) for c in range(arm.n)])
        qd = np.diff(qq, axis=0) / dt
        flow = np.mean([arm.joint_flows(qq[j], qd[j]).sum() for j in range(steps)])
        err = max(float(np.linalg.norm(arm.tool_position(qq[j + 1]) - ahead[j]))
                  for j in range(steps))
        print(f"{name:44s} mean flow {(flow + cfg.hydraulics.q_leak) / LPM:7.3f} L/min, "
              f"path error {err * 1e3:6.2f} mm, end pose vs NLP "
              f"{np.degrees(np.max(np.abs(qq[-1] - nlp.guess[-1]))):6.2f} deg")
    assert nlp.guess is not None
    judge_plan("exact NLP (IPOPT), 100 x 10 ms", np.concatenate([[0.0], times]), nlp.guess)
    params = ResolutionParams.from_config(cfg)
    for knots, spacing, iters in args.grid:
        for pw in (1e6, 1e10):
            m = pv.PreviewMethod(settings=dataclasses.replace(
                pv.PreviewSettings(), knots=knots, knot_spacing=spacing, terminal_weight=0.0,
                sqp_iterations=iters, path_weight=pw))
            mem = m.new_memory()
            prev = pv.Preview(times=times, positions=ahead)
            m.solve_ahead(arm, q0, xdot, params, base.qdot[k - 1], prev, mem)
            assert mem.knot_q is not None and mem.knot_times is not None
            judge_plan(f"SQP H={knots} h={spacing} it={iters} mu={pw:g}", mem.knot_times,
                       mem.knot_q)


def cmd_heldout(arm: ArmModel, judge: Judge | None, args: argparse.Namespace) -> None:
    """The held-out suite kinematically (its free supply), nothing tuned on it: each method's
    mean flow over the task's window and its share of the whole-task cut along the
    pseudo-inverse's path over that window (an open path: both ends free)."""
    from hydroarm_control.experiments.tasks import load_suite
    suite = load_suite()
    cfg = arm.config.with_hydraulics(q_max=suite.free_q_max, q_f=suite.free_q_f)
    model = ArmModel(cfg)
    dt = cfg.planner.control_period
    kin = FlowKinematics.of(model)
    settings = OptimumSettings(q_leak=cfg.hydraulics.q_leak)
    names = args.tasks.split(",") if args.tasks else [t.name for t in suite.tasks]
    print(f"{'task':26s} {'method':16s} {'Q L/min':>8s} {'share':>7s} {'dev mm':>7s} "
          f"{'dqd deg/s':>9s} {'margin':>7s}")
    for name in names:
        task = suite.task(name)
        w0 = int(round(task.settle / dt))
        w1 = int(round(task.duration / dt))
        runs = {m: run_circle(model, m, duration=task.duration, target=task.path,
                              start_joints=task.start_joints)
                for m in ("pseudo_inverse", "optimal", "preview")}
        pi = runs["pseudo_inverse"]
        path = TaskPath(positions=pi.position[w0:w1 + 1].copy(), dt=dt,
                        q_guess=pi.q[w0:w1 + 1].copy())
        best = None
        for g in (pi.q, runs["optimal"].q):
            try:
                o = min_mean_flow(kin, dataclasses.replace(path, q_guess=g[w0:w1 + 1].copy()),
                                  settings)
            except Exception as err:  # noqa: BLE001 - report and go on
                print(f"  optimum from a start failed: {err}")
                continue
            if best is None or o.mean_flow < best.mean_flow:
                best = o
        q_pi = float(np.mean(pi.demand_flow[w0:w1]))
        q_opt = best.mean_flow if best is not None else float("nan")
        for m, r in runs.items():
            q = float(np.mean(r.demand_flow[w0:w1]))
            dev = float(np.max(np.linalg.norm(r.position[w0:w1 + 1] - path.positions, axis=1)))
            rough = float(np.max(np.abs(np.diff(r.qdot[w0:w1], axis=0))))
            print(f"{name:26s} {m:16s} {q / LPM:8.3f} "
                  f"{(q_pi - q) / (q_pi - q_opt) * 100:6.1f}% {dev * 1e3:7.1f} "
                  f"{math.degrees(rough):9.2f} {math.degrees(r.worst_limit_margin):7.2f}",
                  flush=True)
        print(f"{name:26s} {'whole-task opt.':16s} {q_opt / LPM:8.3f}", flush=True)


def cmd_final(arm: ArmModel, judge: Judge, args: argparse.Namespace) -> None:
    """The shipped settings (config/hydroarm.yaml preview:) against optimal, and ablated."""
    print(judge.header())
    for m in ("pseudo_inverse", "optimal", "preview"):
        print(judge.row(m, run_circle(arm, m, duration=duration(arm))), flush=True)
    print(judge.row("preview, preview ablated (horizon 0)",
                    run_circle(arm, "preview", duration=duration(arm), preview_horizon=0.0)))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["sweep", "nlp", "openloop", "heldout", "final"])
    p.add_argument("--nlp", default="100:0", help="steps:terminal_weight,...")
    p.add_argument("--start", type=float, default=3.0, help="rh_nlp: optimal before this [s]")
    p.add_argument("--grid", default="1:0.05,5:0.05,10:0.05,20:0.05,20:0.1")
    p.add_argument("--no-baselines", action="store_true")
    p.add_argument("--rho", type=float)
    p.add_argument("--tasks", default="", help="heldout: task names (default: all)")
    p.add_argument("--path-weight", type=float, default=1e6)
    p.add_argument("--step-weight", type=float, default=10.0)
    p.add_argument("--terminal-weight", type=float, default=0.0)
    args = p.parse_args(argv)
    args.grid = [(int(g.split(":")[0]), float(g.split(":")[1]),
                  int(g.split(":")[2]) if g.count(":") > 1 else 1) for g in args.grid.split(",")]
    args.nlp = [(int(a), float(b)) for a, b in (g.split(":") for g in args.nlp.split(","))]
    global RHO
    RHO = args.rho
    arm = ArmModel.from_config()
    judge = Judge(arm) if args.what != "heldout" else None
    commands = {"sweep": cmd_sweep, "nlp": cmd_nlp, "openloop": cmd_openloop,
                "heldout": cmd_heldout, "final": cmd_final}
    commands[args.what](arm, judge, args)  # type: ignore[arg-type]
    return 0


if __name__ == "__main__":
    sys.exit(main())
