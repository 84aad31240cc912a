"""Endpoint paths for the whole-task optimum: one lap of the planned circle, or a recorded run.

- `circle_lap`: the Section 4.2 task run kinematically (`hydroarm_control.kinematic_loop`, perfect
  tracking, 10 ms) with a method, its first `settle` seconds dropped (the eq 37 lag settles the
  endpoint onto its circle), then one lap of 2 pi / omega: the method's own endpoint path at its
  own timing. Every unsaturated method tracks the same eq 37 path kinematically, so this one path
  serves them all; the method's joints are the solver's start point.
- `bag_path`: the endpoint path of a recorded run, the forward kinematics (eq 3) of its measured
  joint states, over a time window, at the bag's own stamps (lock-step runs are uniform).
"""

from __future__ import annotations

import math
import os

import numpy as np

from hydroarm_control.bags.reader import Bag
from hydroarm_control.kinematic_loop import CircleRun, run_circle
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.optimum.problem import OptimumError, TaskPath
from hydroarm_control.resolution import ResolutionParams


def circle_lap(model: ArmModel, method: str = "pseudo_inverse", *, settle: float = 5.0,
               laps: float = 1.0, params: ResolutionParams | None = None
               ) -> tuple[TaskPath, CircleRun]:
    """One lap (or `laps`) of the circle after `settle` seconds, as `method` drives it."""
    cfg = model.config
    dt = cfg.planner.control_period
    period = 2.0 * math.pi / cfg.planner.circle.omega
    steps = int(round(laps * period / dt))
    start = int(round(settle / dt))
    run = run_circle(model, method, params=params, duration=settle + steps * dt + dt)
    sl = slice(start, start + steps + 1)
    return TaskPath(positions=run.position[sl].copy(), dt=dt, q_guess=run.q[sl].copy()), run


def bag_path(model: ArmModel, bag: str | os.PathLike[str], *, window: tuple[float, float],
             topic: str = "/hydroarm/joint_states") -> TaskPath:
    """The endpoint path of a recorded run over `window` [s] of its stamps."""
    with Bag(bag) as b:
        series = b.joint_series(topic).last_per_stamp().select(model.joint_names)
    t = (series.time_ns - series.time_ns[0]) * 1e-9 if len(series) else np.empty(0)
    keep = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    if keep.sum() < 3:
        raise OptimumError(f"{bag}: fewer than 3 joint states in the window {window} s")
    q = series.position[keep]
    dts = np.diff(t[keep])
    dt = float(np.median(dts))
    if float(np.max(np.abs(dts - dt))) > 0.05 * dt:
        raise OptimumError(f"{bag}: joint states are not evenly stamped in the window (steps "
                           f"{dts.min() * 1e3:.2f}..{dts.max() * 1e3:.2f} ms); the fixed-timing "
                           "optimum needs one step")
    positions = np.array([model.tool_position(qk) for qk in q])
    return TaskPath(positions=positions, dt=dt, q_guess=q)
