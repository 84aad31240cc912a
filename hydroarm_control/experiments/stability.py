"""Hold stability sweep: reach many poses, command zero, measure the residual endpoint motion.

    hydroarm-stability                      # the full sweep (~60 cases), table on stdout
    hydroarm-stability --quick              # the CI subset (test/experiments/test_stability.py)
    hydroarm-stability --no-schedule        # the same with the PID gain schedule off (ablation)
    hydroarm-stability --markdown out.md    # also write the table as Markdown

Every case runs in one process, in lock step (no DDS): the simulated plant
(`hydroarm_sim.plant`), the flow optimizer core and the valve controller core
(`hydroarm_control.chain`) with the shipped config, 10 ms per step. Two ways to reach a pose:

- `teleop`: from the start pose, a constant endpoint velocity (0.5 m/s, as a teleop user would
  command) for a few seconds through the flow optimizer with the given resolution method, into
  joint limits and the edge of the reach; then a zero command (the optimizer holds its setpoint);
- `joint`: the joint setpoint moves straight to the pose at a constant joint speed (30 deg/s,
  stopping abruptly, as a released teleop stick does) and is then held.

After settling (`settle_s`), the residual endpoint motion is measured over `hold_s`: the
peak-to-peak of each coordinate, reported as the norm of the three (>= the largest distance
between any two endpoint positions of the window) and the dominant frequency of the coordinate
that moves most. Then a tracking check: the held setpoint of joints 2, 4 and 5 steps by 1 deg
towards mid-range; after `settle_s` the remaining joint error and the endpoint peak-to-peak over
1 s must be small too (the loop tracks at that pose, not only holds).

docs/stability.md has the cause of the hold oscillation this sweep was built for, the fix
(`hydroarm_control.valve_control.schedule`) and the sweep's results.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from hydroarm_control.chain.controller_core import ControllerCore, ControllerSettings
from hydroarm_control.chain.optimizer_core import OptimizerCore, OptimizerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import HydroarmConfig, load_config
from hydroarm_control.resolution import ResolutionParams
from hydroarm_control.valve_control import JointPid, PidParams
from hydroarm_msgs_py.convert import EndpointVelocity, JointSample, JointSetpoint
from hydroarm_sim.config import load_sim_config
from hydroarm_sim.plant import HydraulicArmPlant, PlantState

FloatArray = NDArray[np.float64]
Kind = Literal["teleop", "joint"]

TELEOP_SPEED = 0.5  # [m/s] the teleop command
JOINT_SPEED_DEG_S = 30.0  # joint-space approach speed
LIMIT_MARGIN_DEG = 0.5  # the flow optimizer's default limit_margin_deg (config/nodes.yaml)
NEAR_LIMIT_DEG = 1.0  # a held joint this close to a limit is reported "at limit"
STEP_DEG = 1.0  # tracking check: setpoint step of joints 2, 4, 5 towards mid-range
STEP_JOINTS = (1, 3, 4)
STILL_MM = 0.05  # below this peak-to-peak no frequency is reported
DRIFT_HZ = 1.0  # a dominant frequency below this (a 3 s window resolves 0.33 Hz) is a drift


@dataclass(frozen=True)
class HoldCase:
    """One pose of the sweep and how it is reached."""

    name: str
    kind: Kind
    target_deg: tuple[float, ...] | None = None  # joint: the pose [deg]
    velocity: tuple[float, float, float] | None = None  # teleop: endpoint velocity [m/s]
    seconds: float = 0.0  # teleop: how long the velocity is commanded [s]
    method: str = "flow_optimization"  # teleop: resolution method


@dataclass(frozen=True)
class HoldResult:
    """Residual motion at one held pose (endpoint in mm, joints in deg)."""

    case: HoldCase
    q_deg: tuple[float, ...]  # the held pose (mean over the window)
    at_limit: tuple[str, ...]  # joints within NEAR_LIMIT_DEG of a limit
    ee_ptp_mm: float
    freq_hz: float  # dominant frequency of the endpoint motion, 0 when still
    joint_ptp_deg: tuple[float, ...]
    gain_factor: tuple[float, ...]  # the PID gain schedule at the held pose
    step_error_deg: float  # largest |q_set - q| of the stepped joints after settling
    step_ptp_mm: float  # endpoint peak-to-peak after the step has settled

    def worst_ptp_mm(self) -> float:
        return max(self.ee_ptp_mm, self.step_ptp_mm)


@dataclass(frozen=True)
class SweepSettings:
    settle_s: float = 1.5
    hold_s: float = 3.0
    step_window_s: float = 1.0
    schedule: bool = True  # the PID gain schedule (valve_control.schedule) on


class ChainLoop:
    """Plant + flow optimizer core + valve controller core in lock step, one case at a time."""

    def __init__(self, config: HydroarmConfig, method: str, schedule: bool = True) -> None:
        self.config = config
        self.model = ArmModel(config)
        self.plant = HydraulicArmPlant(self.model, load_sim_config(None, self.model.joint_names))
        self.period = config.planner.control_period
        params = ResolutionParams.from_config(config)
        # no CPU time budget: the optimal method must not fall back on a loaded machine
        params = replace(params, optimal=replace(params.optimal, time_budget=0.0))
        stamps = StampPolicy(max_future_ns=0, max_age_ns=0)
        self.optimizer = OptimizerCore(self.model, method, params, OptimizerSettings(
            period=self.period, resync_threshold=math.radians(10.0),
            limit_margin=math.radians(LIMIT_MARGIN_DEG), halt_manipulability=1e-4,
            joint_state_timeout_ns=0, command_timeout_ns=0, stamps=stamps))
        pid_cfg = config.pid if schedule else replace(config.pid, gains=tuple(
            replace(g, schedule_floor=0.0) for g in config.pid.gains))
        self.pid = JointPid(PidParams.from_config(pid_cfg), self.model)
        self.controller = ControllerCore(self.model.joint_names, self.pid, ControllerSettings(
            period=self.period, max_gap=5.0 * self.period, stale_timeout_ns=0,
            setpoint_timeout_ns=0, stamps=stamps))
        self.state: PlantState = self.plant.reset(np.array(config.planner.start_joints))
        self.step_index = 0
        self.setpoint: JointSetpoint | None = None

    @property
    def stamp_ns(self) -> int:
        return self.step_index * round(self.period * 1e9)

    def _sample(self) -> JointSample:
        m = self.state.measured
        return JointSample(self.stamp_ns, self.model.joint_names, np.array(m.q),
                           np.array(m.qdot))

    def _apply(self, setpoint: JointSetpoint, sample: JointSample) -> None:
        self.controller.on_joint_state(sample, None)
        out = self.controller.on_setpoint(setpoint, None)
        if out is None:
            raise RuntimeError(f"the valve controller did not answer step {self.step_index}")
        self.setpoint = setpoint
        self.state = self.plant.step(out.command.opening, self.period)
        self.step_index += 1
        if not np.all(np.isfinite(self.state.q)):
            raise RuntimeError(f"the simulation diverged at step {self.step_index}")

    def command(self, velocity: FloatArray) -> None:
        """One step of an endpoint velocity command [m/s] through the flow optimizer."""
        sample = self._sample()
        self.optimizer.on_joint_state(sample, None)
        out = self.optimizer.on_command(EndpointVelocity(sample.stamp_ns, velocity), None)
        if out is None:
            raise RuntimeError(f"the flow optimizer did not answer step {self.step_index}")
        self._apply(out.setpoint, sample)

    def joint_setpoint(self, q_set: FloatArray, qdot_set: FloatArray) -> None:
        """One step with a joint setpoint straight to the valve controller."""
        sample = self._sample()
        self._apply(JointSetpoint(sample.stamp_ns, self.model.joint_names, q_set, qdot_set),
                    sample)

    def endpoint(self) -> FloatArray:
        return self.model.tool_position(self.state.q)


def _ptp_and_frequency(x: FloatArray, period: float) -> tuple[float, float]:
    """(norm of the per-axis peak-to-peak [m], dominant frequency [Hz] of the largest axis)."""
    ptp = np.ptp(x, axis=0)
    norm = float(np.linalg.norm(ptp))
    if norm * 1e3 < STILL_MM:
        return norm, 0.0
    axis = int(np.argmax(ptp))
    y = x[:, axis] - x[:, axis].mean()
    spectrum = np.abs(np.fft.rfft(y * np.hanning(len(y))))
    freqs = np.fft.rfftfreq(len(y), period)
    return norm, float(freqs[1 + int(np.argmax(spectrum[1:]))])


def reach(loop: ChainLoop, case: HoldCase) -> None:
    """Drive the loop from the start pose to the case's pose (module docstring)."""
    model = loop.model
    if case.kind == "teleop":
        assert case.velocity is not None
        v = np.array(case.velocity, dtype=float)
        for _ in range(round(case.seconds / loop.period)):
            loop.command(v)
        return
    assert case.target_deg is not None
    target = np.clip(np.radians(case.target_deg), model.lower, model.upper)
    start = np.array(loop.state.q)
    travel = target - start
    speed = math.radians(JOINT_SPEED_DEG_S)
    steps = max(1, math.ceil(float(np.max(np.abs(travel))) / speed / loop.period))
    qdot = travel / (steps * loop.period)
    for k in range(1, steps + 1):
        loop.joint_setpoint(start + travel * k / steps, qdot)


def hold(loop: ChainLoop, case: HoldCase, seconds: float) -> tuple[FloatArray, FloatArray]:
    """Zero command for `seconds`: endpoint positions [m] and joint positions [rad] per step."""
    xs, qs = [], []
    held = loop.setpoint
    for _ in range(round(seconds / loop.period)):
        if case.kind == "teleop":
            loop.command(np.zeros(3))
        else:
            assert held is not None and held.position is not None
            loop.joint_setpoint(np.array(held.position), np.zeros(loop.model.n))
        xs.append(loop.endpoint())
        qs.append(np.array(loop.state.q))
    return np.array(xs), np.array(qs)


def step_target(model: ArmModel, q_set: FloatArray) -> FloatArray:
    """The held setpoint with joints 2, 4, 5 moved STEP_DEG towards the middle of their range."""
    out = np.array(q_set, dtype=float)
    mid = 0.5 * (model.lower + model.upper)
    for j in STEP_JOINTS:
        out[j] += math.copysign(math.radians(STEP_DEG), mid[j] - out[j])
    return out


def run_case(config: HydroarmConfig, case: HoldCase, settings: SweepSettings) -> HoldResult:
    loop = ChainLoop(config, case.method, schedule=settings.schedule)
    model = loop.model
    reach(loop, case)
    hold(loop, case, settings.settle_s)
    x, q = hold(loop, case, settings.hold_s)
    ptp, freq = _ptp_and_frequency(x, loop.period)
    assert loop.setpoint is not None and loop.setpoint.position is not None
    q_hold = q.mean(axis=0)
    # tracking check: a small step of the held setpoint, straight to the valve controller
    stepped = step_target(model, np.array(loop.setpoint.position))
    zero = np.zeros(model.n)
    for _ in range(round(settings.settle_s / loop.period)):
        loop.joint_setpoint(stepped, zero)
    xs, errs = [], []
    for _ in range(round(settings.step_window_s / loop.period)):
        loop.joint_setpoint(stepped, zero)
        xs.append(loop.endpoint())
        errs.append(np.abs(stepped - loop.state.q)[list(STEP_JOINTS)])
    step_ptp, _ = _ptp_and_frequency(np.array(xs), loop.period)
    margin = np.degrees(np.minimum(q_hold - model.lower, model.upper - q_hold))
    return HoldResult(
        case=case,
        q_deg=tuple(float(v) for v in np.degrees(q_hold)),
        at_limit=tuple(n for n, m in zip(model.joint_names, margin, strict=True)
                       if m < NEAR_LIMIT_DEG),
        ee_ptp_mm=ptp * 1e3,
        freq_hz=freq,
        joint_ptp_deg=tuple(float(v) for v in np.degrees(np.ptp(q, axis=0))),
        gain_factor=tuple(float(v) for v in loop.pid.schedule.factor(q_hold)),
        step_error_deg=float(np.degrees(np.max(errs))),
        step_ptp_mm=step_ptp * 1e3,
    )


# ---- the cases ------------------------------------------------------------------------------


def joint_cases(config: HydroarmConfig, n_random: int = 10, seed: int = 7) -> list[HoldCase]:
    """Poses in joint space: each joint at each limit, stretched, top of the reach, random."""
    model = ArmModel(config)
    lo, hi = np.degrees(model.lower), np.degrees(model.upper)
    start = np.degrees(np.array(config.planner.start_joints))
    m = LIMIT_MARGIN_DEG
    cases = [HoldCase("start", "joint", tuple(start))]

    def pose(name: str, **joints: float) -> HoldCase:
        q = start.copy()
        for key, value in joints.items():
            q[int(key[1:]) - 1] = value
        return HoldCase(name, "joint", tuple(float(v) for v in q))

    for j in range(model.n):
        cases.append(pose(f"j{j + 1}_lower", **{f"q{j + 1}": lo[j] + m}))
        cases.append(pose(f"j{j + 1}_upper", **{f"q{j + 1}": hi[j] - m}))
    for q2 in (lo[1] + m, -30.0, 0.0, 20.0, hi[1] - m):  # stretched: elbow straight
        cases.append(pose(f"stretched_q2={q2:.0f}", q2=q2, q4=lo[3] + m))
    for q4 in (30.0, 90.0, hi[3] - m):  # joint 2 at its upper limit (j2_upper: q4 = 60)
        cases.append(pose(f"top_q4={q4:.0f}", q2=hi[1] - m, q4=q4))
    cases += [
        pose("top_stretched_q5_lower", q2=hi[1] - m, q4=lo[3] + m, q5=lo[4] + m),
        pose("top_stretched_q5_upper", q2=hi[1] - m, q4=lo[3] + m, q5=hi[4] - m),
        pose("top_stretched_q1_upper", q1=hi[0] - m, q2=hi[1] - m, q4=lo[3] + m),
        pose("folded", q2=lo[1] + m, q4=hi[3] - m),
        pose("j2_on_stop", q2=hi[1]),  # setpoint exactly at the limit: the end stop
        pose("j4_on_stop", q4=lo[3]),
        pose("j2_on_stop_stretched", q2=hi[1], q4=lo[3]),
    ]
    rng = np.random.default_rng(seed)
    for k in range(n_random):
        cases.append(HoldCase(f"random_{k}", "joint",
                              tuple(float(v) for v in rng.uniform(lo + 1.0, hi - 1.0))))
    return cases


DIRECTIONS = {  # unit endpoint directions of the teleop cases
    "+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
    "+z": (0, 0, 1), "-z": (0, 0, -1), "+x+z": (1, 0, 1), "-x+z": (-1, 0, 1),
    "+y+z": (0, 1, 1), "-y+z": (0, -1, 1),
}
METHODS = ("pseudo_inverse", "anti_saturation", "flow_optimization",
           "anti_saturation_flow_optimization", "optimal")


def _teleop(direction: str, seconds: float, method: str = "flow_optimization") -> HoldCase:
    d = np.array(DIRECTIONS[direction], dtype=float)
    v = TELEOP_SPEED * d / np.linalg.norm(d)
    suffix = "" if method == "flow_optimization" else f" {method}"
    return HoldCase(f"teleop {direction} {seconds:g}s{suffix}", "teleop",
                    velocity=(float(v[0]), float(v[1]), float(v[2])), seconds=seconds,
                    method=method)


def teleop_cases() -> list[HoldCase]:
    cases = [_teleop(d, 3.0) for d in DIRECTIONS]
    cases += [_teleop(d, 1.0) for d in ("+z", "-z", "+y", "-y")]
    cases += [_teleop("+z", 3.0, m) for m in METHODS if m != "flow_optimization"]
    return cases


def all_cases(config: HydroarmConfig) -> list[HoldCase]:
    return joint_cases(config) + teleop_cases()


QUICK = ("start", "j2_upper", "stretched_q2=20", "stretched_q2=40", "top_q4=30",
         "top_stretched_q5_lower", "j2_on_stop_stretched", "teleop +z 3s", "teleop -y+z 3s")


def quick_cases(config: HydroarmConfig) -> list[HoldCase]:
    """The CI subset: the poses where the unscheduled gains oscillate, plus the start pose."""
    by_name = {c.name: c for c in all_cases(config)}
    return [by_name[n] for n in QUICK]


def sweep(config: HydroarmConfig, cases: Sequence[HoldCase], settings: SweepSettings,
          progress: bool = False) -> list[HoldResult]:
    results = []
    for case in cases:
        t0 = time.perf_counter()
        results.append(run_case(config, case, settings))
        if progress:
            r = results[-1]
            print(f"  {case.name:32s} {r.ee_ptp_mm:8.3f} mm  ({time.perf_counter() - t0:.1f} s)",
                  file=sys.stderr, flush=True)
    return results


# ---- report ---------------------------------------------------------------------------------


def table(results: Sequence[HoldResult]) -> str:
    """Markdown table of the sweep, one row per case."""
    head = ("| case | reached by | held pose q1..q7 [deg] | at limit | endpoint p-p [mm] | "
            "freq [Hz] | joint 2 p-p [deg] | gain s2 | step: error [deg] / p-p [mm] |")
    rows = [head, "|" + "---|" * 9]
    for r in results:
        how = "joint move" if r.case.kind == "joint" else f"teleop, {r.case.method}"
        pose = ", ".join(f"{v:.0f}" for v in r.q_deg)
        lim = " ".join(n.replace("joint", "j") for n in r.at_limit) or "-"
        freq = "-" if r.freq_hz == 0 else "drift" if r.freq_hz < DRIFT_HZ else f"{r.freq_hz:.1f}"
        rows.append(f"| {r.case.name} | {how} | {pose} | {lim} | {r.ee_ptp_mm:.3f} | {freq} | "
                    f"{r.joint_ptp_deg[1]:.4f} | {r.gain_factor[1]:.2f} | "
                    f"{r.step_error_deg:.3f} / {r.step_ptp_mm:.3f} |")
    return "\n".join(rows)


def summary(results: Sequence[HoldResult], limit_mm: float) -> str:
    worst = max(results, key=HoldResult.worst_ptp_mm)
    over = [r for r in results if r.worst_ptp_mm() > limit_mm]
    at_limit = sum(1 for r in results if r.at_limit)
    return (f"{len(results)} poses ({at_limit} with a joint within {NEAR_LIMIT_DEG:g} deg of a "
            f"limit): largest endpoint peak-to-peak {worst.worst_ptp_mm():.3f} mm "
            f"({worst.case.name}); {len(over)} above {limit_mm:g} mm"
            + (": " + ", ".join(r.case.name for r in over) if over else ""))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="hydroarm-stability", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the CI subset only")
    ap.add_argument("--no-schedule", action="store_true",
                    help="PID gain schedule off (the ablation: today's behaviour before the fix)")
    ap.add_argument("--only", nargs="*", metavar="CASE", help="case names to run")
    ap.add_argument("--limit-mm", type=float, default=2.0,
                    help="largest acceptable endpoint peak-to-peak [mm] (exit 1 above it)")
    ap.add_argument("--markdown", type=Path, help="also write the table to this file")
    ap.add_argument("--progress", action="store_true", help="one line per case on stderr")
    args = ap.parse_args(argv)
    config = load_config()
    cases = quick_cases(config) if args.quick else all_cases(config)
    if args.only:
        known = {c.name for c in all_cases(config)}
        unknown = sorted(set(args.only) - known)
        if unknown:
            ap.error(f"unknown case(s) {unknown}; known: {sorted(known)}")
        cases = [c for c in all_cases(config) if c.name in args.only]
    settings = SweepSettings(schedule=not args.no_schedule)
    t0 = time.perf_counter()
    results = sweep(config, cases, settings, progress=args.progress)
    text = table(results)
    line = summary(results, args.limit_mm)
    print(text)
    print()
    print(line + f" [schedule {'on' if settings.schedule else 'off'}, "
          f"{time.perf_counter() - t0:.0f} s]")
    if args.markdown is not None:
        args.markdown.write_text(text + "\n\n" + line + "\n")
    return 0 if all(r.worst_ptp_mm() <= args.limit_mm for r in results) else 1


__all__ = ["ChainLoop", "HoldCase", "HoldResult", "SweepSettings", "all_cases", "joint_cases",
           "main", "quick_cases", "run_case", "sweep", "table", "teleop_cases"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
