"""`hydroarm-optimum`: the best any method could do on a task, next to what the methods do.

    hydroarm-optimum circle                      # Section 4.2 circle, one lap after 5 s
    hydroarm-optimum circle --q-cap-lpm 15       # plus the fastest lap under a 15 L/min cap
    hydroarm-optimum bag bags/reference/nosat_pseudo_inverse --window 4 8

`circle` runs every method kinematically on the config's circle (perfect tracking, 10 ms, as
`hydroarm-circle`), takes one lap after `--settle` seconds and solves the whole-task problems of
`hydroarm_control.optimum.problem` along the pseudo-inverse's path (the "normal trajectory" of
Section 4) and along each method's own path. The solver is local (the problem is not convex), so
it is started from every method's joint trajectory and the best answer is kept. `bag` does the
same for a recorded run's endpoint path (forward kinematics of its joint states).

Share of the achievable cut = (Q_PI - Q_method) / (Q_PI - Q_optimum), all along the same lap:
0 is the pseudo-inverse, 1 the whole-task optimum.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM
from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.optimum.paths import bag_path, circle_lap
from hydroarm_control.optimum.problem import (
    Optimum,
    OptimumSettings,
    TaskPath,
    fastest_under_cap,
    min_mean_flow,
    min_peak_flow,
)
from hydroarm_control.optimum.symbolic import FlowKinematics

DEFAULT_METHODS = ("pseudo_inverse", "flow_optimization", "anti_saturation_flow_optimization",
                   "optimal")


@dataclass(frozen=True)
class MethodLap:
    """One method's lap and the optimum along its own path."""

    method: str
    mean_flow: float  # the method's demand flow averaged over the lap [m^3/s]
    peak_flow: float
    path_deviation: float  # max distance of its lap from the pseudo-inverse lap, same step [m]
    own_optimum: float  # least mean flow along its own path at its own timing [m^3/s]


def best(solve: Callable[..., Optimum], kin: FlowKinematics, path: TaskPath,
         guesses: Sequence[np.ndarray], settings: OptimumSettings, *args: float) -> Optimum:
    """The best of the solves started from each guess (the problem is not convex)."""
    results = []
    for g in guesses:
        try:
            results.append(solve(kin, replace(path, q_guess=g), *args, settings))
        except HydroarmError:
            continue
    if not results:
        raise HydroarmError("no start point gave an optimum")
    key = {"mean_flow": lambda o: o.mean_flow, "peak_flow": lambda o: o.peak_flow,
           "fastest": lambda o: o.total_time}
    return min(results, key=lambda o: key[o.objective](o))


def circle_report(arm: ArmModel, methods: Sequence[str], *, settle: float,
                  q_cap: float | None) -> dict[str, object]:
    kin = FlowKinematics.of(arm)
    settings = OptimumSettings(q_leak=arm.config.hydraulics.q_leak)
    laps = {m: circle_lap(arm, m, settle=settle) for m in methods}
    if "pseudo_inverse" not in laps:
        laps["pseudo_inverse"] = circle_lap(arm, "pseudo_inverse", settle=settle)
    start = int(round(settle / arm.config.planner.control_period))
    guesses = [path.q_guess for path, _ in laps.values()]
    task = laps["pseudo_inverse"][0]
    opt_mean = best(min_mean_flow, kin, task, guesses, settings)
    opt_peak = best(min_peak_flow, kin, task, guesses, settings)
    rows = []
    for m in methods:
        path, run = laps[m]
        lap = slice(start, start + path.steps)
        own = best(min_mean_flow, kin, path, [path.q_guess] + guesses, settings)
        rows.append(MethodLap(
            method=m, mean_flow=float(np.mean(run.demand_flow[lap])),
            peak_flow=float(np.max(run.demand_flow[lap])),
            path_deviation=float(np.max(np.linalg.norm(path.positions - task.positions,
                                                       axis=1))),
            own_optimum=own.mean_flow))
    pi = next(r for r in rows if r.method == "pseudo_inverse") if "pseudo_inverse" in methods \
        else None
    q_pi = pi.mean_flow if pi else float(np.mean(laps["pseudo_inverse"][1].demand_flow[
        start:start + task.steps]))
    out: dict[str, object] = {
        "lap_steps": task.steps, "dt_s": task.dt, "path_length_m": task.length,
        "optimum_mean_flow_lpm": opt_mean.mean_flow / LPM,
        "optimum_peak_flow_lpm": opt_peak.peak_flow / LPM,
        "pseudo_inverse_mean_flow_lpm": q_pi / LPM,
        "methods": [{
            "method": r.method, "mean_flow_lpm": r.mean_flow / LPM,
            "peak_flow_lpm": r.peak_flow / LPM,
            "share_of_cut": (q_pi - r.mean_flow) / (q_pi - opt_mean.mean_flow),
            "path_deviation_mm": r.path_deviation * 1e3,
            "own_path_optimum_lpm": r.own_optimum / LPM} for r in rows],
    }
    if q_cap is not None:
        fast = best(fastest_under_cap, kin, task, guesses, settings, q_cap)
        out["fastest"] = {"q_cap_lpm": q_cap / LPM, "lap_time_s": fast.total_time,
                          "average_speed_m_s": task.length / fast.total_time,
                          "own_timing_s": task.duration,
                          "own_timing_speed_m_s": task.length / task.duration}
    return out


def format_circle(report: dict[str, Any]) -> str:
    r = report
    lines = [f"one lap: {r['lap_steps']} steps of {float(r['dt_s']) * 1e3:.0f} ms, path "
             f"{float(r['path_length_m']) * 1e3:.0f} mm (the pseudo-inverse's)",
             f"whole-task optimum, fixed timing: mean {r['optimum_mean_flow_lpm']:.3f} L/min, "
             f"least peak {r['optimum_peak_flow_lpm']:.3f} L/min",
             "", f"{'method':36s} {'mean L/min':>10s} {'peak L/min':>10s} {'share of cut':>12s}"
             f" {'path dev mm':>11s} {'opt. own path':>13s}"]
    for m in r["methods"]:
        lines.append(f"{m['method']:36s} {m['mean_flow_lpm']:10.3f} {m['peak_flow_lpm']:10.3f} "
                     f"{m['share_of_cut'] * 100:11.1f}% {m['path_deviation_mm']:11.1f} "
                     f"{m['own_path_optimum_lpm']:13.3f}")
    if "fastest" in r:
        f = r["fastest"]
        lines += ["", f"fastest lap under Q <= {f['q_cap_lpm']:.1f} L/min at every step (free "
                  f"timing): {f['lap_time_s']:.3f} s, {f['average_speed_m_s'] * 1e3:.0f} mm/s "
                  f"(the pseudo-inverse's own timing: {f['own_timing_s']:.3f} s, "
                  f"{f['own_timing_speed_m_s'] * 1e3:.0f} mm/s)"]
    return "\n".join(lines)


def bag_report(arm: ArmModel, bag: str, window: tuple[float, float], q_cap: float | None
               ) -> dict[str, object]:
    kin = FlowKinematics.of(arm)
    settings = OptimumSettings(q_leak=arm.config.hydraulics.q_leak)
    path = bag_path(arm, bag, window=window)
    qdot = np.diff(path.q_guess, axis=0) / path.dt
    flows = np.array([arm.joint_flows(path.q_guess[k], qdot[k]).sum()
                      for k in range(path.steps)]) + settings.q_leak
    mean = min_mean_flow(kin, path, settings)
    peak = min_peak_flow(kin, path, settings)
    out: dict[str, object] = {
        "bag": bag, "window_s": list(window), "steps": path.steps,
        "run_mean_flow_lpm": float(np.mean(flows)) / LPM,
        "run_peak_flow_lpm": float(np.max(flows)) / LPM,
        "optimum_mean_flow_lpm": mean.mean_flow / LPM,
        "optimum_peak_flow_lpm": peak.peak_flow / LPM,
    }
    if q_cap is not None:
        fast = fastest_under_cap(kin, path, q_cap, settings)
        out["fastest_time_s"] = fast.total_time
        out["run_time_s"] = path.duration
    return out


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="hydroarm-optimum", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("circle", help="the config's circle, every method kinematically")
    c.add_argument("--methods", default=",".join(DEFAULT_METHODS))
    c.add_argument("--settle", type=float, default=5.0, help="seconds dropped before the lap")
    b = sub.add_parser("bag", help="a recorded run's endpoint path")
    b.add_argument("bag")
    b.add_argument("--window", type=float, nargs=2, required=True, metavar=("T0", "T1"),
                   help="seconds from the bag's first joint state")
    for p in (c, b):
        p.add_argument("--q-cap-lpm", type=float, help="also the fastest traversal under this cap")
        p.add_argument("--json", help="write the figures to this file too")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    q_cap = args.q_cap_lpm * LPM if args.q_cap_lpm is not None else None
    try:
        arm = ArmModel.from_config()
        if args.command == "circle":
            methods = [m.strip() for m in args.methods.split(",") if m.strip()]
            report = circle_report(arm, methods, settle=args.settle, q_cap=q_cap)
            print(format_circle(report))
        else:
            report = bag_report(arm, args.bag, tuple(args.window), q_cap)
            print("\n".join(f"{k}: {v:.3f}" if isinstance(v, float) else f"{k}: {v}"
                            for k, v in report.items()))
    except HydroarmError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=2, default=float)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

