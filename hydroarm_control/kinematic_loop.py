"""The Section 4.2 circle task as a kinematic closed loop (`hydroarm-circle`), ROS-free.

Each 10 ms step: x_c = f(q) (eq 12), x_t = the eq 36 circle point at the algorithm time t,
xdot = k_v (x_t - x_c) (eq 37), q_dot from the chosen resolution method, and the arm follows the
commanded joint velocities exactly: q <- q + q_dot dt. No hydraulics, no dynamics: this isolates
what the resolution methods themselves do to the demand flow and the endpoint path.

    hydroarm-circle                                  # the four paper methods, Section 4.2 supply
    hydroarm-circle --q-max-lpm 17 --q-f-lpm 15      # Section 4.3 (flow saturation)
    hydroarm-circle --methods pseudo_inverse,flow_optimization --duration 60

`run_circle(model, method, ...)` is the library form; it works with any registered method name.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.errors import InvalidArgument
from hydroarm_base.typing import FloatArray
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM, HydroarmConfig
from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution import ResolutionParams, Resolver, get_method
from hydroarm_control.resolution.paper import PAPER_METHODS
from hydroarm_control.resolution.preview import Preview, path_points, preview_reach

if TYPE_CHECKING:
    from hydroarm_control.experiments.tasks import TargetPath


@dataclass(frozen=True)
class CircleRun:
    """One run of the circle loop: N steps of `dt`, arrays indexed by step (SI)."""

    method: str
    dt: float  # [s]
    t: FloatArray  # (N,) algorithm time at the start of each step [s]
    q: FloatArray  # (N+1, 7) joint positions, q[0] the start, q[k+1] = q[k] + qdot[k] dt [rad]
    qdot: FloatArray  # (N, 7) commanded joint velocities [rad/s]
    position: FloatArray  # (N+1, 3) endpoint f(q[k]) [m]
    target: FloatArray  # (N, 3) eq 36 target point [m]
    xdot_command: FloatArray  # (N, 3) eq 37 endpoint velocity command [m/s]
    demand_flow: FloatArray  # (N,) eq 22 demand of the commanded q_dot [m^3/s]
    demand_flow_before: FloatArray  # (N,) Q_d before eqs 20-21 [m^3/s]
    k_n: FloatArray  # (N,) Resolution.flow_scale: eq 20's k_n; for optimal/preview the QP's s
    saturated: NDArray[np.bool_]  # (N,) Q_d before correction > Q_max
    step_time: FloatArray  # (N,) compute time of each resolution step [s]
    lower: FloatArray  # (7,) joint limits [rad]
    upper: FloatArray  # (7,)

    @property
    def steps(self) -> int:
        return int(self.t.shape[0])

    @property
    def average_demand_flow(self) -> float:
        """Time average of the demand flow [m^3/s]."""
        return float(np.mean(self.demand_flow))

    @property
    def peak_demand_flow(self) -> float:
        return float(np.max(self.demand_flow))

    @property
    def endpoint_speed(self) -> FloatArray:
        """(N,) |f(q[k+1]) - f(q[k])| / dt: the endpoint speed actually achieved [m/s]."""
        return np.linalg.norm(np.diff(self.position, axis=0), axis=1) / self.dt

    @property
    def average_endpoint_speed(self) -> float:
        return float(np.mean(self.endpoint_speed))

    @property
    def limit_margins(self) -> FloatArray:
        """(N+1, 7) distance of every joint to its nearer limit [rad], negative outside."""
        return np.minimum(self.q - self.lower, self.upper - self.q)

    @property
    def worst_limit_margin(self) -> float:
        """The smallest distance any joint came to a limit over the run [rad] (< 0: left it)."""
        return float(np.min(self.limit_margins))

    @property
    def within_limits(self) -> bool:
        return self.worst_limit_margin >= 0.0

    @property
    def mean_step_time(self) -> float:
        return float(np.mean(self.step_time))

    @property
    def tracking_error(self) -> FloatArray:
        """(N,) |x_t - x_c| at the start of each step [m]."""
        return np.linalg.norm(self.target - self.position[:-1], axis=1)


def run_circle(model: ArmModel, method: str, *, params: ResolutionParams | None = None,
               duration: float = 30.0, config: HydroarmConfig | None = None,
               target: TargetPath | None = None,
               start_joints: Sequence[float] | None = None,
               preview_horizon: float | None = None) -> CircleRun:
    """Run the Section 4.2 circle task (eqs 36-37) kinematically with `method`.

    Planner, circle, start joints and step come from `config` (default the model's), its
    `planner` section; `params` default to the config's resolution gains and hydraulics.
    `target` (any object with `point(t)`, e.g. a held-out path of `experiments.tasks`) and
    `start_joints` [rad] replace the config's circle and start pose. A method that looks ahead
    (`preview`) gets the eq 37 endpoint path predicted `preview_horizon` seconds ahead (default:
    the whole horizon of its settings; 0: no preview, the method is then `optimal`).
    """
    cfg = config if config is not None else model.config
    dt = cfg.planner.control_period
    steps = int(round(duration / dt))
    if steps < 1:
        raise InvalidArgument(f"duration must be at least one step ({dt} s), got {duration!r}")
    get_method(method)  # UnknownMethodError before any work
    p = params if params is not None else ResolutionParams.from_config(cfg)
    circle: TargetPath = target if target is not None else CircleTarget.from_config(cfg.planner)
    planner = PotentialFieldPlanner.from_config(cfg.planner)
    resolver = Resolver(model, method, p)
    if preview_horizon is None:  # what the method needs: its whole horizon
        preview_horizon = preview_reach(model, dt)
    preview_steps = int(math.ceil(preview_horizon / dt - 1e-9))

    n = model.n
    q = np.empty((steps + 1, n))
    pos = np.empty((steps + 1, 3))
    qdot = np.empty((steps, n))
    points = np.empty((steps, 3))  # the target of each step
    xdot = np.empty((steps, 3))
    demand = np.empty(steps)
    before = np.empty(steps)
    k_n = np.empty(steps)
    saturated = np.empty(steps, dtype=bool)
    step_time = np.empty(steps)
    t = np.arange(steps, dtype=np.float64) * dt

    q[0] = cfg.planner.start_joints if start_joints is None else start_joints
    pos[0] = model.tool_position(q[0])
    for k in range(steps):
        points[k] = circle.point(float(t[k]))
        xdot[k] = planner.velocity(points[k], pos[k])
        ahead = None
        if resolver.uses_preview and preview_steps > 0:  # the target's future: eq 37 ahead
            times = np.asarray(dt * np.arange(1, preview_steps + 1), dtype=np.float64)
            ahead = Preview(times=times, positions=planner.predict(
                path_points(circle, t[k] + times - dt), pos[k], dt))
        res = resolver.step(q[k], xdot[k], preview=ahead)
        qdot[k] = res.qdot
        demand[k] = res.demand_flow_after
        before[k] = res.demand_flow_before
        k_n[k] = res.flow_scale
        saturated[k] = res.saturated
        step_time[k] = res.compute_time
        q[k + 1] = q[k] + res.qdot * dt
        pos[k + 1] = model.tool_position(q[k + 1])
    return CircleRun(method=method, dt=dt, t=t, q=q, qdot=qdot, position=pos, target=points,
                     xdot_command=xdot, demand_flow=demand, demand_flow_before=before, k_n=k_n,
                     saturated=saturated, step_time=step_time, lower=np.array(model.lower),
                     upper=np.array(model.upper))


# ---- command line ---------------------------------------------------------------------------

_HEADER = ("method", "avg Q_d L/min", "peak Q_d L/min", "Q_d vs 1st", "avg speed mm/s",
           "min k_n", "over Q_max", "worst margin deg", "mean step us")


def format_table(runs: Sequence[CircleRun], q_max: float) -> str:
    """The hydroarm-circle table, one row per run; 'Q_d vs 1st' compares with the first row's
    average demand, 'over Q_max' is the share of steps whose uncorrected demand exceeds Q_max."""
    rows = [_HEADER]
    ref = runs[0].average_demand_flow if runs else 1.0
    for r in runs:
        over = float(np.mean(r.demand_flow_before > q_max)) * 100.0
        rows.append((
            r.method,
            f"{r.average_demand_flow / LPM:.3f}",
            f"{r.peak_demand_flow / LPM:.3f}",
            f"{(r.average_demand_flow / ref - 1.0) * 100.0:+.2f} %",
            f"{r.average_endpoint_speed * 1e3:.1f}",
            f"{float(np.min(r.k_n)):.3f}",
            f"{over:.1f} %",
            f"{math.degrees(r.worst_limit_margin):.2f}",
            f"{r.mean_step_time * 1e6:.1f}",
        ))
    widths = [max(len(row[i]) for row in rows) for i in range(len(_HEADER))]
    lines = []
    for j, row in enumerate(rows):
        cells = [row[0].ljust(widths[0])]
        cells += [c.rjust(w) for c, w in zip(row[1:], widths[1:], strict=True)]
        lines.append("  ".join(cells))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="hydroarm-circle",
        description="Section 4.2 circle task (eqs 36-37) as a kinematic loop, one row per method.")
    parser.add_argument("--config", help="hydroarm.yaml to use (default: the shipped one)")
    parser.add_argument("--methods", default=",".join(PAPER_METHODS),
                        help="comma-separated method names (default: the paper's four)")
    parser.add_argument("--duration", type=float, default=30.0,
                        help="algorithm time to run [s] (default 30, as in Section 4.2)")
    parser.add_argument("--q-max-lpm", type=float, help="maximum supply flow Q_max [L/min]")
    parser.add_argument("--q-f-lpm", type=float, help="flow threshold Q_f of eq 20 [L/min]")
    return parser.parse_args(argv)


def command(argv: Sequence[str] | None = None) -> int:
    """Run the table; errors print `ERROR: ...` and return 1."""
    args = _parse_args(argv)
    try:
        model = ArmModel.from_config(args.config)
        cfg = model.config
        hyd = cfg.hydraulics
        q_max = hyd.q_max if args.q_max_lpm is None else args.q_max_lpm * LPM
        q_f = hyd.q_f if args.q_f_lpm is None else args.q_f_lpm * LPM
        if not (math.isfinite(q_max) and math.isfinite(q_f) and q_f > 0.0
                and q_f + hyd.q_leak <= q_max):
            raise HydroarmError(
                f"need 0 < Q_f and Q_f + Q_l <= Q_max; got Q_f = {q_f / LPM:g} L/min, "
                f"Q_l = {hyd.q_leak / LPM:g} L/min, Q_max = {q_max / LPM:g} L/min "
                "(give --q-f-lpm with --q-max-lpm)")
        if not (math.isfinite(args.duration) and args.duration > 0.0):
            raise HydroarmError(f"--duration must be a positive number of seconds, "
                                f"got {args.duration}")
        cfg = cfg.with_hydraulics(q_max=q_max, q_f=q_f)
        names = [m.strip() for m in args.methods.split(",") if m.strip()]
        if not names:
            raise HydroarmError("--methods lists no method")
        for name in names:
            get_method(name)
        runs = [run_circle(model, name, duration=args.duration, config=cfg) for name in names]
    except HydroarmError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1
    pl = cfg.planner
    res = cfg.resolution
    print(f"circle (eq 36): centre {pl.circle.center} m, R {pl.circle.radius} m, "
          f"w {pl.circle.omega} rad/s; eq 37 k_v {pl.k_v} 1/s; dt {pl.control_period * 1e3:g} ms; "
          f"{args.duration:g} s")
    print(f"supply: Q_max {q_max / LPM:g} L/min, Q_f {q_f / LPM:g} L/min, "
          f"Q_l {hyd.q_leak / LPM:g} L/min; k {res.k:g}, k_m {res.k_m:g}")
    print(format_table(runs, q_max))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `hydroarm-circle`."""
    return command(argv)


if __name__ == "__main__":
    sys.exit(main())
