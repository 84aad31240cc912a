"""The blend back from teleop to the eq 36 circle on the simulated arm (in-process lock-step
runner), with the acceleration limit and without it (the old step). Teleop -z at 0.3 m/s from
0.5 s to 2.0 s while the circle target runs; figures over 2-4 s, measured by forward kinematics
of the measured joints (velocity: 110 ms moving average). docs/nodes.md, Teleop.

    .venv/bin/python scripts/teleop_blend.py
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess
from hydroarm_control.model import load_config

V = np.array([0.0, 0.0, -0.3])


def main() -> int:
    cfg = load_config()
    for a in (cfg.planner.max_acceleration, math.inf):
        c = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, max_acceleration=a))
        r = run_inprocess(InProcessRun(duration_s=5.0, method="pseudo_inverse", chain_config=c,
                                       teleop=lambda t: V if 0.5 <= t < 2.0 else None))
        vel = np.diff(r.endpoint, axis=0) / 0.01
        k = 5
        sm = np.array([vel[max(0, i - k):i + k + 1].mean(axis=0) for i in range(len(vel))])
        acc = np.linalg.norm(np.diff(sm, axis=0), axis=1) / 0.01
        win = (r.t[1:-1] >= 2.0) & (r.t[1:-1] < 4.0)
        speed = np.linalg.norm(sm, axis=1)[(r.t[1:] >= 2.0) & (r.t[1:] < 4.0)]
        cmd = np.linalg.norm(np.diff(r.ee_velocity_cmd, axis=0), axis=1) / 0.01
        print(f"a_max {a:>4} m/s^2: measured peak acceleration {acc[win].max():.2f} m/s^2, "
              f"peak speed {speed.max():.3f} m/s; command peak dv/dt "
              f"{cmd[r.t[1:] >= 2.0].max():.1f} m/s^2")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
