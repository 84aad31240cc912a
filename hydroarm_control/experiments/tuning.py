"""The tuning record: every value chosen by looking at results, with what it was tuned on.

The report prints this table as it stands (issue 13): a value listed here was not "chosen once
before any run"; it was picked after seeing its effect on a task and a metric, and the checks
that use that task are weaker for it. The held-out suite (`--suite heldout`) runs every value
frozen as it is here, on tasks none of them was tuned on. Values are read from the config files
(`value_of`), so the table shows what the runs used.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from hydroarm_control.experiments.assumptions import yaml_value
from hydroarm_control.model.config import config_dir


@dataclass(frozen=True)
class TunedValue:
    """One value chosen after seeing results: where it lives, the task and metric it was
    tuned on, and what in the evidence it weakens."""

    file: str  # config file (under config/), or "" for a constant in code
    key: str  # dotted key, or the code name
    label: str
    task: str  # the task it was tuned on
    metric: str  # what was looked at
    consequence: str  # which checks it makes weaker


TUNING_RECORD: tuple[TunedValue, ...] = (
    TunedValue("hydroarm.yaml", "resolution.k", "k, eq 30 flow-adaptive gain",
               "the paper circle, kinematic loop (`hydroarm-circle`, Section 4.2 supply)",
               "flow_optimization's average demand reduction against pseudo_inverse (sweeps of "
               "k, docs/resolution.md), largest |k| without overshoot",
               "the 4.2/4.3 flow-optimisation effects are measured on the task k was tuned on; "
               "the held-out suite is not"),
    TunedValue("hydroarm.yaml", "resolution.k_m", "k_m, eq 34 joint-limit gain",
               "the paper circle, kinematic loop",
               "smallest joint-limit margin (>= 2 deg) against average demand (+1 %)",
               "the joint-limit claim (FO vs k_m = 0) is on its tuning task"),
    TunedValue("hydroarm.yaml", "planner.k_v", "k_v, eq 37 gain",
               "the paper circle", "the paper's normal endpoint speed (308 mm/s): 314 mm/s, and "
               "so a pseudo-inverse peak demand of 26.6 L/min",
               "'pinned at Q_max', 'needs more than Q_max' and 'anti-saturation slows the "
               "endpoint' hold by this choice: they are sanity checks, not effects"),
    TunedValue("hydroarm.yaml", "optimal.smoothness_weight_s2_rad2", "rho, optimal's smoothing",
               "the paper circle through the node graph, Section 4.2 and 4.3",
               "issue 7's goals: set where the >= 80 % share and the speed-won-back goals both "
               "just held (docs/optimal.md)",
               "the optimal method's circle goals sit on their thresholds by construction; the "
               "held-out suite shows them elsewhere"),
    TunedValue("hydroarm.yaml", "optimal.cap_includes_leakage", "optimal's flow budget",
               "the paper circle, Section 4.3 (in-process, per-step diagnosis)",
               "not a tuned number but a choice made after seeing 4.3: eq 23's sum Q_i <= Q_f "
               "(the budget AS/ASFO get) instead of issue 7's Q_l stricter one; speed won back "
               "71.8 -> 76.8 % there (docs/optimal.md, issue 13 item 6)",
               "the 4.3 optimal goals were looked at when it was chosen; the held-out suite "
               "was run once with it, nothing there chose it"),
    TunedValue("sim.yaml", "valves.rated_flow_lpm", "servo valve sizes",
               "the paper circle in the simulator",
               "PID authority at the circle's peak joint speeds, and the 12.6 Hz joint 2 limit "
               "cycle that valves twice the size excite (docs/simulator.md)",
               "every simulated figure of the circle; the sensitivity study varies them +-20 %"),
    TunedValue("hydroarm.yaml", "pid.gains (joints 1, 3, 6, 7) and ff_flow_lpm",
               "assumed PID gains, feed-forward scale", "the paper circle in the simulator",
               "step overshoot and stability (docs/simulator.md); ff_flow_lpm follows the valve "
               "sizes", "tracking on the circle"),
    TunedValue("experiments/section_4_2.yaml", "protocol.motion_filter_s",
               "0.3 s mean filter on endpoint velocities", "the paper circle (both protocols)",
               "the direction error of the reference run against itself and the shrinking of a "
               "smooth circle's speed (< 1 %)",
               "Figure 13/14 speeds and direction errors"),
    TunedValue("experiments/section_4_2.yaml", "protocol.path_window_s",
               "15-39.5 s path window", "the paper circle (both protocols)",
               "the position error of the reference run against itself (the approach from the "
               "start pose is matched to the wrong part of the path before 15 s)",
               "Figure 14 position and direction errors"),
    TunedValue("experiments/section_4_2.yaml", "protocol.claims[*].margin_*",
               "pass margins of the paper claims", "none (a rule): half of the paper's effect",
               "set from the paper's figures; our earlier figures (README) were known when the "
               "rule was chosen",
               "a margin could have been picked to pass; the rule leaves no choice per claim"),
)


def value_of(entry: TunedValue, directory: Path | None = None) -> object:
    """The entry's value in its config file (None for a code constant or a missing key)."""
    if not entry.file or "*" in entry.key or " " in entry.key:
        return None
    path = (directory if directory is not None else config_dir()) / entry.file
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError:
        return None
    return yaml_value(data, entry.key)
