"""`plot BAG... --out DIR`: PNG figures in the manner of the paper's Figures 7-14.

- joint_positions.png (Figure 7), desired_joint_velocities.png (Figure 8),
  joint_velocities.png (Figure 9): per joint, degrees and degrees per second;
- system_flow.png (Figures 10 and 12): pump flow [L/min] with the Q_max and Q_f lines, and the
  demand flow dashed;
- endpoint_path.png (Figure 11): the endpoint path in the x = 0 plane [mm];
- endpoint_speed.png (Figure 13): endpoint speed after mean filtering [mm/s];
- path_errors.png (Figure 14, with a reference run): position error [mm] and velocity-direction
  error [deg] against the reference path.

Rendered with matplotlib's Agg backend (no display needed).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hydroarm_control.bags import metrics as m
from hydroarm_control.bags.analysis import PLANE, RunData, Window, load_run, path_errors
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import ProgressFn
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _label(run: RunData) -> str:
    return run.method if run.method == run.name else f"{run.method} ({run.name})"


def _joint_figure(plt, runs, attr_t, attr_y, title, unit, path):
    names = runs[0].joint_names
    rows = (len(names) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(11, 2.3 * rows), sharex=True, squeeze=False)
    for j, name in enumerate(names):
        ax = axes[j // 2][j % 2]
        for run in runs:
            t, y = getattr(run, attr_t), getattr(run, attr_y)
            if len(t):
                ax.plot(t, np.degrees(y[:, j]), lw=1.0, label=_label(run))
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    if len(names) % 2:
        axes[-1][-1].axis("off")
        axes[-2][-1].xaxis.set_tick_params(labelbottom=True)
        axes[-2][-1].set_xlabel("time [s]")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_runs(bags: Sequence[str | os.PathLike[str] | RunData], out_dir: str | os.PathLike[str],
              *, reference: str | os.PathLike[str] | RunData | None = None,
              window: str | Window | tuple[float, float] | None = None,
              model: ArmModel | None = None,
              speed_filter: float = 0.2, progress: ProgressFn | None = None) -> list[Path]:
    """Write the figures for `bags` into `out_dir`; returns the files written."""
    if not bags:
        raise BagError("plot needs at least one bag")
    model = model or ArmModel.from_config()
    runs = [b if isinstance(b, RunData) else load_run(b, model, progress=progress) for b in bags]
    ref = (reference if isinstance(reference, RunData) or reference is None
           else load_run(reference, model, progress=progress))
    win = Window.parse(window)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BagError(f"cannot create {out}: {err.strerror or err}") from err
    plt = _pyplot()
    written: list[Path] = []

    def save(fig, name: str) -> None:
        fig.tight_layout()
        path = out / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    _joint_figure(plt, runs, "t_state", "q", "Joint positions (Figure 7)", "deg",
                  out / "joint_positions.png")
    written.append(out / "joint_positions.png")
    if any(len(r.t_setpoint) for r in runs):
        _joint_figure(plt, runs, "t_setpoint", "qdot_setpoint",
                      "Desired joint velocities (Figure 8)", "deg/s",
                      out / "desired_joint_velocities.png")
        written.append(out / "desired_joint_velocities.png")
    _joint_figure(plt, runs, "t_state", "qdot", "Actual joint velocities (Figure 9)", "deg/s",
                  out / "joint_velocities.png")
    written.append(out / "joint_velocities.png")

    fig, ax = plt.subplots(figsize=(10, 4.5))
    lines_done: set[tuple[str, float]] = set()
    for i, run in enumerate(runs):
        color = f"C{i}"
        if len(run.t_hps):
            ax.plot(run.t_hps, run.pump_flow / LPM, color=color, lw=1.1,
                    label=f"{_label(run)}: system flow")
        if len(run.t_flow):
            ax.plot(run.t_flow, run.demand_after / LPM, color=color, lw=0.8, ls="--",
                    label=f"{_label(run)}: demand flow")
        for name, arr, style in (("Q_max", run.q_max if len(run.q_max) else run.hps_q_max, "-"),
                                 ("Q_f", run.q_f, ":")):
            finite = arr[np.isfinite(arr)] if len(arr) else arr
            if len(finite):
                value = float(np.median(finite)) / LPM
                if (name, round(value, 3)) not in lines_done:
                    lines_done.add((name, round(value, 3)))
                    ax.axhline(value, color="k", ls=style, lw=0.9)
                    ax.annotate(f"{name} = {value:.1f} L/min", (ax.get_xlim()[0], value),
                                xytext=(4, 3), textcoords="offset points", fontsize=8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("flow [L/min]")
    ax.set_title("System flow (Figures 10 and 12)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    save(fig, "system_flow.png")

    fig, ax = plt.subplots(figsize=(6.5, 6))
    if ref is not None:
        mk = win.mask(ref.t_state)
        p = ref.endpoint[mk][:, PLANE] * 1e3
        ax.plot(p[:, 0], p[:, 1], color="0.6", lw=2.5, label=f"reference: {_label(ref)}")
    for i, run in enumerate(runs):
        mk = win.mask(run.t_state)
        p = run.endpoint[mk][:, PLANE] * 1e3
        ax.plot(p[:, 0], p[:, 1], color=f"C{i}", lw=1.0, label=_label(run))
    ax.set_xlabel("y [mm]")
    ax.set_ylabel("z [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"Endpoint path in the x = 0 plane (Figure 11), {win}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "endpoint_path.png")

    fig, ax = plt.subplots(figsize=(10, 4.5))
    for i, run in enumerate(runs):
        if len(run.t_state) < 2:
            continue
        speed = np.linalg.norm(m.velocities(run.t_state, run.endpoint), axis=1)
        filt = m.mean_filter(speed, m.samples_for(speed_filter, run.t_state))
        ax.plot(run.t_state, filt * 1e3, color=f"C{i}", lw=1.0, label=_label(run))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("endpoint speed [mm/s]")
    ax.set_title(f"Endpoint speed after a {speed_filter * 1e3:.0f} ms mean filter (Figure 13)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "endpoint_speed.png")

    if ref is not None:
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
        for i, run in enumerate(runs):
            errs = path_errors(run, ref, win)
            a1.plot(errs.t, errs.position * 1e3, color=f"C{i}", lw=1.0, label=_label(run))
            a2.plot(errs.t, np.degrees(errs.direction), color=f"C{i}", lw=1.0,
                    label=_label(run))
        a1.set_ylabel("position error [mm]")
        a2.set_ylabel("direction error [deg]")
        a2.set_xlabel("time [s]")
        a1.set_title(f"Errors against {_label(ref)} in the x = 0 plane (Figure 14)")
        for a in (a1, a2):
            a.grid(alpha=0.3)
            a.legend(fontsize=8)
        save(fig, "path_errors.png")
    return written
