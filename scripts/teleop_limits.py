"""Straight-line teleop at 0.5 m/s from the start pose into the joint limits, every method: the
figures of docs/resolution.md ("Joint limits", issue 11 item 1).

    .venv/bin/python scripts/teleop_limits.py kinematic    # q += q_dot dt, 10 ms (seconds)
    .venv/bin/python scripts/teleop_limits.py sim          # chain cores + simulated plant (~1 min)
    .venv/bin/python scripts/teleop_limits.py sim --no-pump-pace   # without the teleop pump pace
    .venv/bin/python scripts/teleop_limits.py kinematic --clip   # the old per-joint clip

Per segment: the largest distance of the endpoint from the commanded line, the peak endpoint
speed over the command (sim: while commanded), the smallest distance of any joint to a limit,
the travel along the line; kinematic: steps whose joint acceleration exceeded the limits; sim:
the largest demand of the method's own velocity (before limit handling), the optimizer core's
last-resort guard count and its teleop pump pace steps (chain/pace.py). The segments are those of
test/experiments/test_teleop_limits_inprocess.py.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np

from hydroarm_control.chain.composed import ChainParameters
from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess
from hydroarm_control.model import ArmModel
from hydroarm_control.model.config import LPM
from hydroarm_control.resolution import ResolutionParams, Resolver
from hydroarm_control.resolution.joint_limits import joint_velocity_bounds

METHODS = ("pseudo_inverse", "anti_saturation", "flow_optimization",
           "anti_saturation_flow_optimization", "optimal")
SPEED = 0.5
DT = 0.01
T0 = 1.0
SEGMENTS = {"+z": ((0, 0, 1), 2.4), "-z": ((0, 0, -1), 2.0), "+y": ((0, 1, 0), 1.8),
            "-y": ((0, -1, 0), 3.2), "+x": ((1, 0, 0), 3.1), "+x+z": ((1, 0, 1), 2.7)}


def _line(d: np.ndarray, xs: np.ndarray) -> float:
    rel = xs - xs[0]
    return float(np.max(np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)))


def kinematic(arm: ArmModel, clip: bool) -> None:
    p = ResolutionParams.from_config(arm.config)
    p = dataclasses.replace(p, optimal=dataclasses.replace(p.optimal, time_budget=1.0),
                            limit_handling=not clip)
    print("method                             dir    dev mm  peak/cmd  margin deg  travel mm"
          "  accel>limit steps")
    for m in METHODS:
        for name, (direction, _) in SEGMENTS.items():
            d = np.array(direction, float) / np.linalg.norm(direction)
            r = Resolver(arm, m, p)
            q = np.array(arm.config.planner.start_joints)
            qs, xs, qd = [q], [arm.tool_position(q)], []
            for _ in range(350):
                v = r.step(q, SPEED * d).qdot
                if clip:
                    v = joint_velocity_bounds(arm, q, DT, p.limit_margin).clip(v)
                q = q + v * DT
                qs.append(q)
                xs.append(arm.tool_position(q))
                qd.append(v)
            qs_a, xs_a, qd_a = np.array(qs), np.array(xs), np.array(qd)
            peak = np.max(np.linalg.norm(np.diff(xs_a, axis=0), axis=1)) / DT / SPEED
            margin = math.degrees(np.min(np.minimum(qs_a - arm.lower, arm.upper - qs_a)))
            acc = np.abs(np.diff(qd_a, axis=0)) / DT
            over = int(np.sum(np.any(acc > arm.acceleration_limits * (1 + 1e-9), axis=1)))
            print(f"{m:34s} {name:5s} {_line(d, xs_a) * 1e3:7.1f}  {peak:8.3f}  {margin:10.2f}"
                  f"  {(xs_a[-1] - xs_a[0]) @ d * 1e3:9.0f}  {over:17d}")


def sim(arm: ArmModel, pump_pace: bool) -> None:
    print("method                             dir    dev mm  peak/cmd  margin deg  travel mm"
          "  own Q_d max L/min  guard  pump paced")
    for m in METHODS:
        for name, (direction, length) in SEGMENTS.items():
            d = np.array(direction, float) / np.linalg.norm(direction)
            t1 = T0 + length
            run = run_inprocess(InProcessRun(
                duration_s=t1 + 0.3, method=m, no_target=True,
                teleop=lambda t, d=d, t1=t1: SPEED * d if T0 <= t < t1 else (0.0, 0.0, 0.0),
                chain=ChainParameters(pump_pace=None if pump_pace else False)))
            k0, k1 = int(round(T0 / DT)), int(round(t1 / DT))
            speed = np.linalg.norm(np.diff(run.endpoint[k0:k1 + 1], axis=0), axis=1) / DT
            margin = math.degrees(np.min(np.minimum(run.q - arm.lower, arm.upper - run.q)))
            travel = (run.endpoint[k1] - run.endpoint[k0]) @ d
            print(f"{m:34s} {name:5s} {_line(d, run.endpoint[k0:]) * 1e3:7.1f}  "
                  f"{np.max(speed) / SPEED:8.3f}  {margin:10.2f}  {travel * 1e3:9.0f}  "
                  f"{np.max(run.demand_flow_before[k0:k1]) / LPM:17.1f}  "
                  f"{run.counters['flow_optimizer']['limit_guard']:5d}  "
                  f"{run.counters['flow_optimizer']['pump_paced_steps']:10d}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("kinematic", "sim"))
    parser.add_argument("--clip", action="store_true",
                        help="kinematic: the paper's velocity clipped per joint (the old core)")
    parser.add_argument("--no-pump-pace", action="store_true",
                        help="sim: without the teleop pump pace (flow_optimizer pump_pace false)")
    args = parser.parse_args()
    arm = ArmModel.from_config()
    if args.mode == "kinematic":
        kinematic(arm, args.clip)
    else:
        sim(arm, not args.no_pump_pace)


if __name__ == "__main__":
    main()
