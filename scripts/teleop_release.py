"""Endpoint speed after a teleop stick release (issue 11): the figures of docs/nodes.md, Teleop.

    .venv/bin/python scripts/teleop_release.py                 # every method, every segment
    .venv/bin/python scripts/teleop_release.py --no-pace -- -z # without the valve pace
    .venv/bin/python scripts/teleop_release.py --no-pump-pace  # without the teleop pump pace

The segments of test/experiments/test_teleop_limits_inprocess.py (0.5 m/s from the start pose
into the joint limits, a step on the stick; the planner ramps it) through the chain cores and
the simulated plant in lock-step (in-process). Per segment: the peak endpoint speed over the
command while commanded and in the 0.3 s after the release (finite differences of the measured
endpoint), the number of paced optimizer steps (chain/pace.py).
"""

from __future__ import annotations

import argparse

import numpy as np

from hydroarm_control.chain import composed
from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess

METHODS = ("pseudo_inverse", "anti_saturation", "flow_optimization",
           "anti_saturation_flow_optimization", "optimal")
SPEED = 0.5
T0 = 1.0
SEGMENTS = {"+z": ((0, 0, 1), 2.4), "-z": ((0, 0, -1), 2.0), "+y": ((0, 1, 0), 1.8),
            "-y": ((0, -1, 0), 3.2), "+x": ((1, 0, 0), 3.1), "+x+z": ((1, 0, 1), 2.7)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("segments", nargs="*", default=list(SEGMENTS))
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--no-pace", action="store_true", help="the optimizer without the pace")
    parser.add_argument("--no-pump-pace", action="store_true",
                        help="without the teleop pump pace (flow_optimizer pump_pace false)")
    args = parser.parse_args()
    if args.no_pace:  # the ablation: OptimizerSettings(valve_pace=False) in the chain
        settings = composed.OptimizerSettings

        def unpaced(**kw: object) -> object:
            return settings(**kw, valve_pace=False)  # type: ignore[arg-type]

        composed.OptimizerSettings = unpaced  # type: ignore[assignment,misc]
    chain = composed.ChainParameters(pump_pace=False if args.no_pump_pace else None)
    print("method                             seg    peak/cmd commanded  after release  paced"
          "  pump paced")
    for m in args.methods.split(","):
        for name in args.segments:
            direction, length = SEGMENTS[name]
            d = np.asarray(direction, float) / np.linalg.norm(direction)
            t1 = T0 + length

            def teleop(t: float, d: np.ndarray = d, t1: float = t1) -> tuple[float, ...]:
                return tuple(SPEED * d) if T0 <= t < t1 else (0.0, 0.0, 0.0)

            run = run_inprocess(InProcessRun(duration_s=t1 + 0.3, method=m, no_target=True,
                                             teleop=teleop, chain=chain))
            speed = np.linalg.norm(np.diff(run.endpoint, axis=0), axis=1) / 0.01
            k0, k1 = int(round(T0 / 0.01)), int(round(t1 / 0.01))
            paced = run.counters["flow_optimizer"].get("paced_steps", 0)
            pumped = run.counters["flow_optimizer"].get("pump_paced_steps", 0)
            print(f"{m:34s} {name:5s} {speed[k0:k1].max() / SPEED:17.2f} "
                  f"{speed[k1:].max() / SPEED:14.2f} {paced:6d} {pumped:11d}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
