"""Why the `optimal` method misses its goals on some tasks (issue 13 item 6): per-step evidence.

Runs one task in process (the held-out suite's runner and settings, or Section 4.3's circle)
with the shipped config, optionally with `optimal:` overrides, and compares each sampled step of
the optimal run with linear programs solved independently by HiGHS at the run's own states:

    python scripts/optimal_diagnosis.py own point_to_point_boundary
        free supply: the share of the achievable cut on own states (the suite's measure), and
        the same share for the per-step flow LP restricted to each of the method's own limit
        boxes in turn (physical only; + its 90 deg/s^2 braking and 1 deg margin; + valve flow;
        + acceleration against the previous command; all): which box holds it back.
    python scripts/optimal_diagnosis.py own point_to_point_boundary smoothness_weight=1
        the same with an override of config/hydroarm.yaml `optimal:` (SI, as OptimalConfig)
    python scripts/optimal_diagnosis.py saturated circle_side
    python scripts/optimal_diagnosis.py saturated section_4_3
        under saturation: the task scale s per step against the largest s of the per-step LP
        (same budget) within its own boxes, without the acceleration box, and within the
        physical boxes only; which joints sit on a box, which are within 5 deg of a limit.

    python scripts/optimal_diagnosis.py circle [key=value ...]
        the optimal method's Section 4.2/4.3 goals from in-process runs of both protocols'
        settings (their runs of pseudo_inverse, flow_optimization, anti_saturation, ASFO,
        optimal and the unlimited pseudo-inverse; `experiments.inprocess`, the node graph's
        cores): share of the cut on own states, speed won back, mean position errors. The
        overrides apply to the optimal runs only.

Nothing here is tuned or asserted; it prints the evidence docs/optimal.md quotes.
"""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np
from scipy.optimize import linprog

from hydroarm_control.experiments.inprocess import InProcessResult, InProcessRun, run_inprocess
from hydroarm_control.experiments.protocol import load_protocol
from hydroarm_control.experiments.suite import _run, saturated_supply
from hydroarm_control.experiments.tasks import load_suite
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM, MPA, HydroarmConfig, load_config
from hydroarm_control.resolution.base import ResolutionParams
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.flow_lp import directional_rates, limit_velocity_bounds
from hydroarm_control.resolution.joint_limits import VelocityBounds, joint_velocity_bounds
from hydroarm_control.resolution.limits import JointLimits
from hydroarm_control.resolution.optimal import flow_lower_bound, step_problem


def config(overrides: list[str]) -> HydroarmConfig:
    cfg = load_config()
    kv = {k: float(v) for k, v in (a.split("=") for a in overrides)}
    return dataclasses.replace(cfg, optimal=dataclasses.replace(cfg.optimal, **kv)) if kv else cfg


def split_bounds(lo: np.ndarray, hi: np.ndarray) -> list[tuple[float, float]]:
    return (list(zip(np.maximum(lo, 0), np.maximum(hi, 0), strict=True))
            + list(zip(np.maximum(-hi, 0), np.maximum(-lo, 0), strict=True)))


def min_flow(model: ArmModel, q: np.ndarray, xa: np.ndarray, box: VelocityBounds) -> float:
    """sum_i Q_i of the least-flow q_dot with J q_dot = xa within `box` (HiGHS) [m^3/s]."""
    gp, gm = directional_rates(FlowRates.at(model.cylinders, q))
    jac = model.position_jacobian(q)
    res = linprog(np.concatenate([gp, gm]), A_eq=np.hstack([jac, -jac]), b_eq=xa,
                  bounds=split_bounds(box.lower, box.upper), method="highs")
    return float(res.fun) if res.status == 0 else math.nan


def max_scale(model: ArmModel, q: np.ndarray, xdot: np.ndarray, box: VelocityBounds,
              budget: float) -> float:
    """The largest s with J q_dot = s xdot, sum_i Q_i <= budget, within `box` (HiGHS)."""
    gp, gm = directional_rates(FlowRates.at(model.cylinders, q))
    jac = model.position_jacobian(q)
    c = np.zeros(15)
    c[-1] = -1.0
    res = linprog(c, A_ub=np.concatenate([gp, gm, [0.0]])[None], b_ub=[budget],
                  A_eq=np.hstack([jac, -jac, -xdot[:, None]]), b_eq=np.zeros(3),
                  bounds=split_bounds(box.lower, box.upper) + [(0.0, 1.0)], method="highs")
    return float(res.x[-1]) if res.status == 0 else math.nan


def boxes(model: ArmModel, params: ResolutionParams, q: np.ndarray, lq: np.ndarray,
          prev: np.ndarray) -> dict[str, VelocityBounds]:
    """The physical box, and the method's own boxes one by one and all together."""
    cfg = model.config.optimal
    phys = joint_velocity_bounds(model, q, params.dt, 0.0)
    brake = limit_velocity_bounds(model, lq, params.dt, cfg.joint_limit_margin,
                                  cfg.limit_deceleration)

    def common(valve: bool, acc: bool, own_brake: bool) -> VelocityBounds:
        lim = JointLimits.for_model(model, params.dt, params.limit_margin, 1.0 if acc else None,
                                    valve_fraction=params.valve_flow_fraction if valve else 0.0)
        within = VelocityBounds(np.maximum(phys.lower, brake.lower),
                                np.minimum(phys.upper, brake.upper)) if own_brake else phys
        return lim.bounds(lq, prev, within=within)

    return {"physical": phys, "+ braking 90 deg/s^2, 1 deg": common(False, False, True),
            "+ valve flow": common(True, False, False),
            "+ acceleration": common(False, True, False),
            "all (the method's own)": common(True, True, True)}


def own(task: str, cfg: HydroarmConfig) -> None:
    suite = load_suite()
    t = suite.task(task)
    item = _run(suite, t, "free", "optimal", suite.free_q_max, suite.free_q_f)
    res = run_inprocess(dataclasses.replace(item.run, chain_config=cfg))
    model = ArmModel(cfg)
    params = dataclasses.replace(ResolutionParams.from_config(cfg), q_max=suite.free_q_max,
                                 q_f=suite.free_q_f)
    t0 = suite.target_start
    idx = np.flatnonzero((res.t >= t0 + t.settle) & (res.t <= t0 + t.duration))[::3]
    rows = []
    for k in idx:
        q, qd = res.q[k], res.qdot_set[k]
        jac = model.position_jacobian(q)
        xa = jac @ qd
        if np.linalg.norm(xa) < 1e-6 or not np.all(np.isfinite(res.q_set[k - 1])):
            continue
        row = [model.demand_flow(q, qd), model.demand_flow(q, np.linalg.pinv(jac) @ xa),
               flow_lower_bound(model, q, xa, params)]
        row += [min_flow(model, q, xa, b) + params.q_leak
                for b in boxes(model, params, q, res.q_set[k - 1], res.qdot_set[k - 1]).values()]
        rows.append(row)
    m = np.nanmean(np.array(rows), axis=0)
    print(f"{task}, free supply, {len(rows)} steps: optimal {m[0] / LPM:.3f}, pure eq 14 "
          f"{m[1] / LPM:.3f}, instantaneous bound {m[2] / LPM:.3f} L/min")
    print(f"  optimal's share of the achievable cut on its own states: "
          f"{100 * (m[1] - m[0]) / (m[1] - m[2]):.1f} %")
    for i, name in enumerate([
            "physical", "+ braking 90 deg/s^2, 1 deg", "+ valve flow", "+ acceleration",
            "all (the method's own)"]):
        share = (m[1] - m[3 + i]) / (m[1] - m[2])
        print(f"  per-step LP within {name:28s} {m[3 + i] / LPM:.3f} L/min, "
              f"{100 * share:.1f} % of the cut")


def saturated_run(task: str, cfg: HydroarmConfig) -> tuple[InProcessResult, float, float,
                                                           tuple[float, float]]:
    if task == "section_4_3":
        p = load_protocol("section_4_3")
        r = p.run("optimal")
        run = InProcessRun(duration_s=p.sim_end, method="optimal", q_max_lpm=p.q_max / LPM,
                           q_f_lpm=p.q_f / LPM, supply_pressure_mpa=p.supply_pressure / MPA,
                           start_joints=p.start_joints, target_start_s=p.algorithm_start,
                           target_duration_s=p.algorithm_duration, chain_config=cfg)
        del r
        return run_inprocess(run), p.q_max, p.q_f, p.analysis_window
    suite = load_suite()
    t = suite.task(task)
    free = run_inprocess(_run(suite, t, "free", "pseudo_inverse", suite.free_q_max,
                              suite.free_q_f).run)
    peak = float(np.nanmax(free.pump_flow[free.t >= suite.target_start]))
    q_max, q_f = saturated_supply(suite, peak)
    item = _run(suite, t, "saturated", "optimal", q_max, q_f)
    t0 = suite.target_start
    return (run_inprocess(dataclasses.replace(item.run, chain_config=cfg)), q_max, q_f,
            (t0 + t.settle, t0 + t.duration))


def saturated(task: str, cfg: HydroarmConfig) -> None:
    res, q_max, q_f, (a, b) = saturated_run(task, cfg)
    model = ArmModel(cfg)
    params = dataclasses.replace(ResolutionParams.from_config(cfg), q_max=q_max, q_f=q_f)
    budget = q_f - params.q_leak if cfg.optimal.cap_includes_leakage else q_f
    win = np.flatnonzero((res.t >= a) & (res.t <= b))
    print(f"{task}: Q_max {q_max / LPM:.2f}, Q_f {q_f / LPM:.2f} L/min; s < 1 on "
          f"{100 * np.mean(res.k_n[win] < 0.999):.1f} % of the steps")
    rows = []
    for k in win[::4]:
        if res.k_n[k] >= 0.999:
            continue
        q, prev, xd, lq = res.q[k], res.qdot_set[k - 1], res.ee_velocity_cmd[k], res.q_set[k - 1]
        bx = boxes(model, params, q, lq, prev)
        full = step_problem(model, q, xd, params, prev, limit_q=lq)
        no_acc = JointLimits.for_model(
            model, params.dt, params.limit_margin, None,
            valve_fraction=params.valve_flow_fraction).bounds(
                lq, None, within=bx["+ braking 90 deg/s^2, 1 deg"])
        qd = res.qdot_set[k]
        on_box = [j + 1 for j in range(7)
                  if qd[j] >= full.upper[j] - 1e-7 or qd[j] <= full.lower[j] + 1e-7]
        near = [j + 1 for j in range(7)
                if min(q[j] - model.lower[j], model.upper[j] - q[j]) < math.radians(5.0)]
        rows.append((res.t[k], res.k_n[k],
                     max_scale(model, q, xd, VelocityBounds(full.lower, full.upper), budget),
                     max_scale(model, q, xd, no_acc, budget),
                     max_scale(model, q, xd, bx["physical"], budget), on_box, near))
    for r in rows[::max(1, len(rows) // 25)]:
        print(f"  t {r[0]:6.2f} s  s {r[1]:.3f}  LP max s: own boxes {r[2]:.3f}, without the "
              f"acceleration box {r[3]:.3f}, physical {r[4]:.3f}  on a box {r[5]}  "
              f"< 5 deg from a limit {r[6]}")
    m = np.nanmean(np.array([r[1:5] for r in rows], dtype=float), axis=0)
    print(f"  mean over saturated steps: s {m[0]:.3f}; LP max s: own boxes {m[1]:.3f}, without "
          f"the acceleration box {m[2]:.3f}, physical boxes {m[3]:.3f}")


def circle(cfg: HydroarmConfig) -> None:
    from hydroarm_control.experiments.analysis import run_metrics
    from hydroarm_control.experiments.checks import own_states_share, speed_won_back
    from hydroarm_control.experiments.pool import PoolRun, result_data, run_many

    wanted = {"section_4_2": ("pseudo_inverse", "optimal"),
              "section_4_3": ("anti_saturation", "anti_saturation_flow_optimization", "optimal",
                              "pseudo_inverse_unlimited")}
    items, protocols = [], {}
    for pn, names in wanted.items():
        p = protocols[pn] = load_protocol(pn)
        for rn in names:
            r = p.run(rn)
            run = InProcessRun(
                duration_s=p.sim_end, method=r.method, q_max_lpm=p.run_q_max(r) / LPM,
                q_f_lpm=p.q_f / LPM, supply_pressure_mpa=p.supply_pressure / MPA,
                start_joints=p.start_joints, target_start_s=p.algorithm_start,
                target_duration_s=p.algorithm_duration,
                chain_config=cfg if r.method == "optimal" else None)
            items.append(PoolRun((pn, rn), run, r.method, {"q_max": p.run_q_max(r)}))
    results = run_many(items, jobs=2, label="circle runs", progress=False)
    data = {it.key: result_data(results[it.key], "/".join(it.key), it.method,
                                q_max=it.info["q_max"], q_f=protocols[it.key[0]].q_f,
                                supply_pressure=protocols[it.key[0]].supply_pressure)
            for it in items}
    model = ArmModel.from_config()
    ref = data[("section_4_2", "pseudo_inverse")]
    m = {k: run_metrics(d, ref, protocols[k[0]], protocols[k[0]].run(k[1]), model,
                        bound=k == ("section_4_2", "optimal"))[0] for k, d in data.items()}
    o2, pi2 = m[("section_4_2", "optimal")], m[("section_4_2", "pseudo_inverse")]
    o3, as3, asfo3, unl = (m[("section_4_3", n)] for n in (
        "optimal", "anti_saturation", "anti_saturation_flow_optimization",
        "pseudo_inverse_unlimited"))
    print(f"4.2: optimal {o2.mean_demand_flow / LPM:.3f} vs pseudo_inverse "
          f"{pi2.mean_demand_flow / LPM:.3f} L/min; share of the cut on own states "
          f"{100 * own_states_share(o2):.1f} % (goal 80 %); speed "
          f"{o2.mean_endpoint_speed * 1e3:.1f} vs {pi2.mean_endpoint_speed * 1e3:.1f} mm/s")
    print(f"4.3: speeds optimal {o3.mean_endpoint_speed * 1e3:.1f}, ASFO "
          f"{asfo3.mean_endpoint_speed * 1e3:.1f}, AS {as3.mean_endpoint_speed * 1e3:.1f}, "
          f"unsaturated {unl.mean_endpoint_speed * 1e3:.1f} mm/s; won back "
          f"{100 * speed_won_back(o3, as3, unl):.1f} % (goal 75 %; ASFO "
          f"{100 * speed_won_back(asfo3, as3, unl):.1f} %)")
    print(f"4.3: mean position error optimal {o3.mean_position_error * 1e3:.2f} mm, ASFO "
          f"{asfo3.mean_position_error * 1e3:.2f} mm")


def main(argv: list[str]) -> int:
    if argv[:1] == ["circle"]:
        circle(config(argv[1:]))
        return 0
    if len(argv) < 2 or argv[0] not in ("own", "saturated"):
        print(__doc__)
        return 2
    cfg = config(argv[2:])
    (own if argv[0] == "own" else saturated)(argv[1], cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
