"""The report's figures: `hydroarm-bag plot`'s set (Figures 7-14), with Figure 14 redrawn the way
the report measures it (the protocol's stable period, mean filter and smoothed reference path),
so the plot and the numbers beside it agree."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hydroarm_control.bags.analysis import RunData, Window, path_errors
from hydroarm_control.bags.plots import plot_runs
from hydroarm_control.experiments.analysis import smoothed_reference
from hydroarm_control.experiments.protocol import Protocol
from hydroarm_control.model.arm import ArmModel

PATH_ERRORS = "path_errors.png"


def protocol_figures(protocol: Protocol, runs: Sequence[RunData], reference: RunData | None,
                     out_dir: Path, model: ArmModel) -> list[Path]:
    """Write the figures of one protocol into `out_dir`; returns the files written."""
    written = plot_runs(list(runs), out_dir, reference=reference,
                        window=protocol.analysis_window, model=model,
                        speed_filter=protocol.motion_filter)
    if reference is None:
        return written
    path = out_dir / PATH_ERRORS
    figure_14(protocol, runs, reference, path)
    return [p for p in written if p.name != PATH_ERRORS] + [path]


def figure_14(protocol: Protocol, runs: Sequence[RunData], reference: RunData,
              path: Path) -> Path:
    """Position and velocity-direction error against the (mean-filtered) reference path over the
    stable period, velocities after the protocol's mean filter: what the report's numbers are."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    ref = smoothed_reference(reference, protocol.motion_filter)
    window = Window.parse(protocol.path_window)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for i, run in enumerate(runs):
        errs = path_errors(smoothed_reference(run, protocol.motion_filter), ref, window,
                           velocity_filter=protocol.motion_filter)
        label = run.method if run.method == run.name else f"{run.method} ({run.name})"
        a1.plot(errs.t, errs.position * 1e3, color=f"C{i}", lw=1.0, label=label)
        a2.plot(errs.t, np.degrees(errs.direction), color=f"C{i}", lw=1.0, label=label)
    a1.set_ylabel("position error [mm]")
    a2.set_ylabel("direction error [deg]")
    a2.set_xlabel("time [s]")
    a1.set_title(f"Errors against {reference.name} in the x = 0 plane (Figure 14), stable period "
                 f"{window}, {protocol.motion_filter:g} s mean filter")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
