"""Hold stability sweep: reach many poses, command zero, measure the residual endpoint motion.

    hydroarm-stability                      # the full sweep (58 cases), table on stdout
    hydroarm-stability --quick              # the CI subset (test/experiments/test_stability.py)
    hydroarm-stability --no-schedule        # the same with the PID gain schedule off (ablation)
    hydroarm-stability --markdown out.md    # also write the table as Markdown
    hydroarm-stability --circle             # the Section 4 circle runs, schedule off and on

Every case is one lock-step run of `hydroarm_control.experiments.inprocess` (the simulated
plant and the composed chain: planner, flow optimizer and valve controller cores, the shipped
config, 10 ms steps, no DDS), driven by teleop twists only (no target generator):

- `teleop` cases start at the start pose and command a constant endpoint velocity (0.5 m/s, as
  the issue's teleop user did) for a few seconds with the given resolution method, into joint
  limits and the edge of the reach;
- `joint` cases start at rest at a pose in joint space (each joint at each limit, stretched, top
  of the reach, random) and get a teleop nudge (0.2 m/s up for 0.15 s, eq 14: no null-space
  motion), so the hold starts from the stop of a moving arm as it does after teleop.

Then the command is zero (the planner idles, the optimizer holds its setpoint). After settling
(`settle_s`) the residual endpoint motion is measured over `hold_s`: the peak-to-peak of each
coordinate, reported as the norm of the three (>= the largest distance between any two endpoint
positions of the window), and the dominant frequency of the coordinate that moves most
("drift" below 1 Hz: the window resolves 0.33 Hz). Then a tracking check at that pose: a slow
move (5 cm/s for 1 s) back the way the arm came: over the second half of the move, the largest
error of the speed along the command and the peak-to-peak of the endpoint about its 0.1 s moving
mean (the "ripple": what oscillates at a few Hz and above; a ringing loop shows up in both), and
the peak-to-peak over 1 s after it stopped and settled. The sweep's figure is the largest of the
three peak-to-peaks.

docs/stability.md has the cause of the hold oscillation this sweep was built for, the fix
(`hydroarm_control.valve_control.schedule`) and the sweep's results.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_control.experiments.inprocess import InProcessResult, InProcessRun, run_inprocess
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import HydroarmConfig, load_config
from hydroarm_control.valve_control import JointPid

Kind = Literal["teleop", "joint"]

TELEOP_SPEED = 0.5  # [m/s] the teleop command
NUDGE = (0.0, 0.0, 0.2)  # [m/s] joint cases: the teleop nudge before the hold
NUDGE_S = 0.15  # [s]
REST_S = 0.3  # [s] joint cases: at rest before the nudge
# joint cases nudge with eq 14 (no null-space motion: a joint at a limit that the nudge does not
# need stays there; eq 34's limit avoidance would pull it 5-10 deg away first)
NUDGE_METHOD = "pseudo_inverse"
TRACK_SPEED = 0.05  # [m/s] tracking check: slow move back the way the arm came
TRACK_S = 1.0  # [s]
LIMIT_MARGIN_DEG = 0.5  # the flow optimizer's default limit_margin_deg
NEAR_LIMIT_DEG = 1.0  # a held joint this close to a limit is reported "at limit"
STILL_MM = 0.05  # below this peak-to-peak no frequency is reported
DRIFT_HZ = 1.0  # a dominant frequency below this (a 3 s window resolves 0.33 Hz) is a drift
STEP_JOINTS = (1, 3, 4)  # joints 2, 4, 5: Table 3's
RING_WINDOW_S = 0.1  # the slow move's ripple: endpoint minus its moving mean over this


@dataclass(frozen=True)
class HoldCase:
    """One pose of the sweep and how it is reached."""

    name: str
    kind: Kind
    target_deg: tuple[float, ...] | None = None  # joint: the start pose [deg]
    velocity: tuple[float, float, float] | None = None  # teleop: endpoint velocity [m/s]
    seconds: float = 0.0  # teleop: how long the velocity is commanded [s]
    method: str = "flow_optimization"

    def approach(self) -> tuple[FloatArray, float, float]:
        """(velocity [m/s], start [s], duration [s]) of the motion before the hold."""
        if self.kind == "teleop":
            assert self.velocity is not None
            return np.array(self.velocity, dtype=float), 0.0, self.seconds
        return np.array(NUDGE, dtype=float), REST_S, NUDGE_S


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
    track_speed_error_mm_s: float  # largest |speed along the command - 50 mm/s|, 2nd half
    track_ripple_mm: float  # p-p of the endpoint about a straight line in time, 2nd half
    track_ptp_mm: float  # endpoint peak-to-peak after the slow move has stopped and settled

    def worst_ptp_mm(self) -> float:
        return max(self.ee_ptp_mm, self.track_ptp_mm, self.track_ripple_mm)


@dataclass(frozen=True)
class SweepSettings:
    settle_s: float = 1.5
    hold_s: float = 3.0
    track_window_s: float = 1.0
    schedule: bool = True  # the PID gain schedule (valve_control.schedule) on


def unscheduled(config: HydroarmConfig) -> HydroarmConfig:
    """The config with the PID gain schedule off (every `schedule_floor` 0)."""
    return replace(config, pid=replace(config.pid, gains=tuple(
        replace(g, schedule_floor=0.0) for g in config.pid.gains)))


@dataclass(frozen=True)
class _Timeline:
    """The teleop command of a case over sim time: approach, hold, slow move back, hold."""

    v: FloatArray
    t0: float
    t1: float  # end of the approach
    hold: tuple[float, float]  # measured hold window
    track: tuple[float, float]  # slow move back
    after: tuple[float, float]  # measured window after the slow move
    end: float

    @classmethod
    def of(cls, case: HoldCase, s: SweepSettings) -> _Timeline:
        v, t0, dur = case.approach()
        t1 = t0 + dur
        hold = (t1 + s.settle_s, t1 + s.settle_s + s.hold_s)
        track = (hold[1], hold[1] + TRACK_S)
        after = (track[1] + s.settle_s, track[1] + s.settle_s + s.track_window_s)
        return cls(v, t0, t1, hold, track, after, after[1])

    @property
    def back(self) -> FloatArray:
        return -TRACK_SPEED * self.v / float(np.linalg.norm(self.v))

    def command(self, t: float) -> FloatArray:
        if self.t0 <= t < self.t1:
            return self.v
        if self.track[0] <= t < self.track[1]:
            return self.back
        return np.zeros(3)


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


def _ring(x: FloatArray, period: float) -> FloatArray:
    """x minus its moving mean over RING_WINDOW_S (valid part only): what oscillates at a few Hz
    and above, without the path's own slow curvature and speed changes."""
    w = max(2, round(RING_WINDOW_S / period))
    kernel = np.ones(w) / w
    mean = np.column_stack([np.convolve(x[:, k], kernel, mode="valid") for k in range(3)])
    return x[w // 2: w // 2 + len(mean)] - mean


def simulate(config: HydroarmConfig, case: HoldCase, settings: SweepSettings
             ) -> tuple[InProcessResult, _Timeline]:
    """The case's lock-step run (module docstring) and its timeline."""
    line = _Timeline.of(case, settings)
    start = None if case.target_deg is None else tuple(np.radians(case.target_deg))
    run = InProcessRun(
        duration_s=line.end, method=case.method, start_joints=start, no_target=True,
        teleop=line.command, chain_config=config if settings.schedule else unscheduled(config),
        plant_config=config)
    return run_inprocess(run), line


def run_case(config: HydroarmConfig, case: HoldCase, settings: SweepSettings) -> HoldResult:
    res, line = simulate(config, case, settings)
    model = ArmModel(config)
    period = float(res.t[1] - res.t[0])

    def window(span: tuple[float, float]) -> NDArray[np.bool_]:
        return (res.t >= span[0] - 1e-9) & (res.t < span[1] - 1e-9)

    hold = window(line.hold)
    ptp, freq = _ptp_and_frequency(res.endpoint[hold], period)
    q_hold = res.q[hold].mean(axis=0)
    track = window((0.5 * (line.track[0] + line.track[1]), line.track[1]))
    u = line.back / TRACK_SPEED
    speed = np.diff(res.endpoint[track] @ u) / period
    ripple, _ = _ptp_and_frequency(_ring(res.endpoint[track], period), period)
    track_ptp, _ = _ptp_and_frequency(res.endpoint[window(line.after)], period)
    margin = np.degrees(np.minimum(q_hold - model.lower, model.upper - q_hold))
    pid = JointPid.from_config(config if settings.schedule else unscheduled(config), model)
    return HoldResult(
        case=case,
        q_deg=tuple(float(v) for v in np.degrees(q_hold)),
        at_limit=tuple(n for n, m in zip(model.joint_names, margin, strict=True)
                       if m < NEAR_LIMIT_DEG),
        ee_ptp_mm=ptp * 1e3,
        freq_hz=freq,
        joint_ptp_deg=tuple(float(v) for v in np.degrees(np.ptp(res.q[hold], axis=0))),
        gain_factor=tuple(float(v) for v in pid.schedule.factor(q_hold)),
        track_speed_error_mm_s=float(np.max(np.abs(speed - TRACK_SPEED))) * 1e3,
        track_ripple_mm=ripple * 1e3,
        track_ptp_mm=track_ptp * 1e3,
    )


# ---- the cases ------------------------------------------------------------------------------


def joint_cases(config: HydroarmConfig, n_random: int = 10, seed: int = 7) -> list[HoldCase]:
    """Poses in joint space: each joint at each limit, stretched, top of the reach, random."""
    model = ArmModel(config)
    lo, hi = np.degrees(model.lower), np.degrees(model.upper)
    start = np.degrees(np.array(config.planner.start_joints))
    m = LIMIT_MARGIN_DEG
    cases = [HoldCase("start", "joint", tuple(start), method=NUDGE_METHOD)]

    def pose(name: str, **joints: float) -> HoldCase:
        q = start.copy()
        for key, value in joints.items():
            q[int(key[1:]) - 1] = value
        return HoldCase(name, "joint", tuple(float(v) for v in q), method=NUDGE_METHOD)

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
                              tuple(float(v) for v in rng.uniform(lo + 1.0, hi - 1.0)),
                              method=NUDGE_METHOD))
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


# ---- the Section 4 circle with and without the schedule -------------------------------------

CIRCLE_RUNS = (  # (name, method, Q_max [L/min], Q_f [L/min]): Sections 4.2 and 4.3
    ("4.2 pseudo_inverse", "pseudo_inverse", 26.5, 25.0),
    ("4.2 flow_optimization", "flow_optimization", 26.5, 25.0),
    ("4.3 pseudo_inverse", "pseudo_inverse", 17.0, 15.0),
    ("4.3 anti_saturation", "anti_saturation", 17.0, 15.0),
    ("4.3 anti_saturation_flow_optimization", "anti_saturation_flow_optimization", 17.0, 15.0),
)
RIPPLE_WINDOW_S = 0.1  # joint velocity ripple: velocity minus its moving mean over this


@dataclass(frozen=True)
class CircleFigures:
    """Section 4 figures of one circle run (after the first `skip_s` of the algorithm)."""

    name: str
    schedule: bool
    tracking_mean_mm: float  # |FK(q) - FK(q_set)|: the PID's tracking of its setpoint
    tracking_p99_mm: float
    target_mean_mm: float  # |FK(q) - target|: eq 37's lag plus the tracking
    pump_mean_lpm: float
    ripple_rms_deg_s: tuple[float, float, float]  # joints 2, 4, 5 velocity ripple
    peak_valve: float  # largest |valve command|
    min_gain: float  # smallest schedule factor of joint 2 over the run


def circle_figures(config: HydroarmConfig, name: str, method: str, q_max_lpm: float,
                   q_f_lpm: float, schedule: bool, hold_s: float = 2.0, seconds: float = 30.0,
                   skip_s: float = 5.0) -> CircleFigures:
    """One Section 4 circle run (eq 36 target from `hold_s`), in process, lock step."""
    chain_cfg = config if schedule else unscheduled(config)
    res = run_inprocess(InProcessRun(
        duration_s=hold_s + seconds, method=method, q_max_lpm=q_max_lpm, q_f_lpm=q_f_lpm,
        target_start_s=hold_s, chain_config=chain_cfg, plant_config=config))
    model = ArmModel(config)
    period = float(res.t[1] - res.t[0])
    m = (res.t >= hold_s + skip_s) & np.all(np.isfinite(res.q_set), axis=1)
    x_set = np.array([model.tool_position(q) for q in res.q_set[m]])
    track = np.linalg.norm(res.endpoint[m] - x_set, axis=1) * 1e3
    target = np.linalg.norm(res.endpoint[m] - res.target[m], axis=1) * 1e3
    w = max(1, round(RIPPLE_WINDOW_S / period))
    ripple = []
    for j in STEP_JOINTS:
        v = res.qdot[m, j]
        smooth = np.convolve(v, np.ones(w) / w, mode="same")
        ripple.append(float(np.degrees(np.sqrt(np.mean((v - smooth)[w:-w] ** 2)))))
    pid = JointPid.from_config(chain_cfg, model)
    gains = [pid.schedule.factor(q)[1] for q in res.q[m][::10]]
    return CircleFigures(
        name=name, schedule=schedule, tracking_mean_mm=float(track.mean()),
        tracking_p99_mm=float(np.percentile(track, 99)), target_mean_mm=float(target.mean()),
        pump_mean_lpm=float(np.mean(res.pump_flow[m])) * 60_000.0,
        ripple_rms_deg_s=(ripple[0], ripple[1], ripple[2]),
        peak_valve=float(np.max(np.abs(res.valve[m]))), min_gain=float(min(gains)))


def circle_table(figures: Sequence[CircleFigures]) -> str:
    rows = ["| run | schedule | tracking mean / p99 [mm] | endpoint to target mean [mm] | "
            "pump flow mean [L/min] | velocity ripple rms j2 / j4 / j5 [deg/s] | peak valve | "
            "smallest s2 |", "|" + "---|" * 8]
    for f in figures:
        r = " / ".join(f"{v:.2f}" for v in f.ripple_rms_deg_s)
        rows.append(f"| {f.name} | {'on' if f.schedule else 'off'} | {f.tracking_mean_mm:.2f} / "
                    f"{f.tracking_p99_mm:.2f} | {f.target_mean_mm:.1f} | {f.pump_mean_lpm:.2f} | "
                    f"{r} | {f.peak_valve:.3f} | {f.min_gain:.2f} |")
    return "\n".join(rows)


# ---- report ---------------------------------------------------------------------------------


def table(results: Sequence[HoldResult]) -> str:
    """Markdown table of the sweep, one row per case."""
    head = ("| case | reached by | held pose q1..q7 [deg] | at limit | endpoint p-p [mm] | "
            "freq [Hz] | joint 2 p-p [deg] | gain s2 | slow move: speed error [mm/s] / "
            "ripple [mm] / p-p after [mm] |")
    rows = [head, "|" + "---|" * 9]
    for r in results:
        how = "start here, nudge" if r.case.kind == "joint" else f"teleop, {r.case.method}"
        pose = ", ".join(f"{v:.0f}" for v in r.q_deg)
        lim = " ".join(n.replace("joint", "j") for n in r.at_limit) or "-"
        freq = "-" if r.freq_hz == 0 else "drift" if r.freq_hz < DRIFT_HZ else f"{r.freq_hz:.1f}"
        rows.append(f"| {r.case.name} | {how} | {pose} | {lim} | {r.ee_ptp_mm:.3f} | {freq} | "
                    f"{r.joint_ptp_deg[1]:.4f} | {r.gain_factor[1]:.2f} | "
                    f"{r.track_speed_error_mm_s:.1f} / {r.track_ripple_mm:.3f} / "
                    f"{r.track_ptp_mm:.3f} |")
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
    ap.add_argument("--circle", action="store_true",
                    help="instead: the Section 4 circle runs with the schedule on and off")
    args = ap.parse_args(argv)
    config = load_config()
    if args.circle:
        figures = []
        for name, method, q_max, q_f in CIRCLE_RUNS:
            for on in (False, True):
                figures.append(circle_figures(config, name, method, q_max, q_f, on))
                if args.progress:
                    print(f"  {name} schedule {'on' if on else 'off'}", file=sys.stderr,
                          flush=True)
        text = circle_table(figures)
        print(text)
        if args.markdown is not None:
            args.markdown.write_text(text + "\n")
        return 0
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


__all__ = ["HoldCase", "HoldResult", "SweepSettings", "all_cases", "joint_cases",
           "main", "quick_cases", "run_case", "simulate", "sweep", "table", "teleop_cases",
           "unscheduled"]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
