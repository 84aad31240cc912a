"""report.md: the Section 4 experiments, ours beside the paper's, with every direction checked.

The report is generated from data only: the runs' metrics (`RunMetrics`), the checks
(`checks.py`), the paper's figures (`reference.py`), the parameters the paper does not give
(`assumptions.py`, read from config) and the tables/figures of `hydroarm-bag compare` / `plot`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydroarm_base.units import LPM
from hydroarm_control.bags.registry import Metric
from hydroarm_control.experiments.assumptions import Assumption
from hydroarm_control.experiments.checks import (
    Check,
    flow_reduction_share,
    own_states_share,
    speed_won_back,
    unsaturated_run,
)
from hydroarm_control.experiments.metrics import EXPERIMENT_METRICS, RunMetrics
from hydroarm_control.experiments.protocol import Protocol
from hydroarm_control.experiments.reference import (
    PAPER_CHANGES,
    S42,
    S43,
    PaperFigure,
    change,
    figure,
    figures_for,
)
from hydroarm_control.experiments.tuning import TUNING_RECORD, value_of


def _metric(key: str) -> Metric[Any]:
    """How a figure is shown: the registry's label, display unit, decimals and cause family."""
    return EXPERIMENT_METRICS[key]


# Why our magnitudes differ from the rig's, by kind of figure. The directions are checked
# separately; these are the known modelling differences behind the sizes. The paper's numbers
# quoted here come from reference.py (Section 4.2's reductions, Section 4.3's time step).
_THEORY_CUT = change(S42, "flow_optimization", "pseudo_inverse", "mean_theoretical_flow")
_MEASURED_CUT = change(S42, "flow_optimization", "pseudo_inverse", "mean_system_flow")
_STEP = figure(S43, "anti_saturation_flow_optimization", "mean_compute_time")
assert _THEORY_CUT is not None and _MEASURED_CUT is not None and _STEP is not None
CAUSES: Mapping[str, str] = {
    "flow": (
        "Absolute flows and energy scale with how fast the endpoint actually moves "
        "(the eq 37 gain "
        "k_v and its speed cap are not in the paper), with the joint distribution the PID loops "
        "realise, and with Q_l and valve leakage (assumed). How much flow optimisation saves "
        "depends on the eq 30 gain k and the eq 34 gain k_m, which the paper does not give "
        "(ours were chosen once on the kinematic circle loop, see the parameters below), and on "
        "the assumed joint speed limits. The rig's measured system flow also "
        "carries pump and valve dynamics the paper itself blames for the gap between its "
        f"{abs(_THEORY_CUT):.2f} % theoretical and {abs(_MEASURED_CUT):.2f} % measured "
        "reduction; our plant's valves are ideal critical-centre "
        "orifices with an assumed 40 Hz spool, so measured and theoretical flow stay closer."),
    "speed": (
        "The endpoint speed is set by eq 37 with an assumed k_v and speed cap, and under "
        "saturation by how much flow is left; the assumed masses, friction and valve sizes "
        "change how closely the joints follow their setpoints."),
    "path": (
        "Position and direction errors come from how far saturation bends the path in our plant: "
        "with the assumed rated valve flows and pump droop the least-loaded actuator takes a "
        "different share of the flow than on the rig, and the assumed (uniform-rod) mass model "
        "sets the loads. The paper measures against the same normal trajectory as we do (its "
        "Section 4.2 pseudo-inverse run) but on a real arm with sensor noise and backlash."),
    "compute": (
        f"The paper's {_STEP.value:g} {_STEP.unit} is Simulink on an Intel Core i7 at 2.6 GHz "
        "including its I/O; ours is "
        "the resolution step alone in Python with Pinocchio on this machine (2 cores, shared)."),
    "joints": (
        "Which joint takes the motion depends on the eq 30/34 gains k and k_m (not in the paper) "
        "and on the joint limits the eq 33 term keeps away from; the rig's joints 2/4/5 also see "
        "real valve deadband and friction."),
}


@dataclass(frozen=True)
class ProtocolReport:
    """Everything the report says about one protocol."""

    protocol: Protocol
    metrics: Mapping[str, RunMetrics]  # by run name
    checks: tuple[Check, ...]
    compare_table: str = ""  # `hydroarm-bag compare` table with the paper's column
    figures: tuple[str, ...] = ()  # paths relative to the report file
    bags: Mapping[str, str] = field(default_factory=dict)  # run -> bag path


@dataclass(frozen=True)
class JobReport:
    protocols: tuple[ProtocolReport, ...]
    command: str
    quick: bool
    wall_time: float  # [s]
    run_wall_times: Mapping[str, float]  # "protocol/run" -> [s]
    assumptions: tuple[Assumption, ...]
    pid_assumed: tuple[str, ...] = ()
    run_counters: Mapping[str, Mapping[str, int]] = field(default_factory=dict)  # sim_plant's
    commit: str = ""
    machine: str = ""
    notes: tuple[str, ...] = ()
    extra_sections: tuple[str, ...] = ()  # markdown of the held-out suite / sensitivity study


# ------------------------------------------------------------------------------------------
# Values


def metric_value(m: RunMetrics, key: str) -> float:
    """A metric of one run in SI, including the derived keys the paper's figures use."""
    if key.startswith("mean_joint") and key.endswith("_speed"):
        j = int(key[len("mean_joint"):-len("_speed")]) - 1
        return m.mean_joint_speeds[j] if j < len(m.mean_joint_speeds) else math.nan
    if key == "unsaturated_peak_flow":
        return m.peak_demand_before
    return float(getattr(m, key, math.nan))


def fmt(value: float, key: str) -> str:
    """An SI value of metric `key` as the report shows it (`UnknownMetricError` for others)."""
    return _metric(key).format(value)


def _pct(new: float, old: float) -> float:
    return 100.0 * (new - old) / old if old and math.isfinite(old) and math.isfinite(new) \
        else math.nan


def _share(x: float) -> str:
    """A fraction as the report shows a share: one decimal in %, "n/a" when unmeasured."""
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f} %"


def _p(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:+.2f} %"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------
# Sections


def _paper_rows(pr: ProtocolReport) -> list[list[str]]:
    rows: list[list[str]] = []
    unsat = unsaturated_run(pr.metrics)
    for f in figures_for(pr.protocol.name):
        m = pr.metrics.get(f.run)
        ours, key = _ours_for_figure(f, pr.metrics, unsat)
        if m is None and not math.isfinite(ours):
            continue
        d = _metric(key)
        diff = _pct(ours, d.display.to_si(f.value))
        label = f.run
        if f.metric == "unsaturated_peak_flow" and unsat is not None:
            label = f"{f.run} ({unsat.run}: pump flow peak)"
        rows.append([label, d.title, f"{fmt(ours, key)}",
                     f"{f.value:g}", f.unit, _p(diff), f.source])
    return rows


def _ours_for_figure(f: PaperFigure, runs: Mapping[str, RunMetrics],
                     unsat: RunMetrics | None) -> tuple[float, str]:
    m = runs.get(f.run)
    if f.metric == "unsaturated_peak_flow":
        # The pseudo-inverse's peak without the cap: our unlimited-pump run's pump flow peak.
        if unsat is not None:
            return unsat.peak_system_flow, "unsaturated_peak_flow"
        return (m.peak_demand_before if m else math.nan), "unsaturated_peak_flow"
    if f.metric == "mean_power_change":
        base = runs.get("pseudo_inverse")
        if m is None or base is None:
            return math.nan, f.metric
        return m.mean_power - base.mean_power, f.metric
    if f.metric == "max_flow_reduction":
        return math.nan, f.metric  # a time-series figure; shown in the plots, not computed here
    if m is None:
        return math.nan, f.metric
    return metric_value(m, f.metric), f.metric


def _change_rows(pr: ProtocolReport) -> list[list[str]]:
    rows = []
    for proto, run, base, key, paper_pct, source in PAPER_CHANGES:
        if proto != pr.protocol.base_name:
            continue
        m, b = pr.metrics.get(run), pr.metrics.get(base)
        if m is None or b is None:
            continue
        ours = _pct(metric_value(m, key), metric_value(b, key))
        same_sign = math.isfinite(ours) and (ours > 0) == (paper_pct > 0)
        rows.append([f"{run} vs {base}", _metric(key).title, _p(ours), f"{paper_pct:+.2f} %",
                     "same" if same_sign else "OPPOSITE", source])
    return rows


def _runs_table(pr: ProtocolReport) -> str:
    keys = ("mean_system_flow", "peak_system_flow", "mean_demand_flow", "mean_theoretical_flow",
            "energy", "mean_power", "mean_endpoint_speed", "path_speed", "max_position_error",
            "mean_position_error", "max_direction_error", "saturated_fraction",
            "mean_compute_time", "p99_compute_time", "ripple")
    names = list(pr.metrics)
    header = ["metric", "unit", *names]
    rows = [[_metric(k).title, _metric(k).display.symbol,
             *(fmt(metric_value(pr.metrics[n], k), k) for n in names)] for k in keys]
    rows.append(["ripple: joint, dominant frequency", "Hz",
                 *(f"{pr.metrics[n].ripple_joint} {pr.metrics[n].ripple_hz:.1f}"
                   if pr.metrics[n].ripple_joint else "n/a" for n in names)])
    return _table(header, rows)


def _checks_block(checks: Sequence[Check]) -> str:
    if not checks:
        return "_No checks (runs missing)._"
    return "```\n" + "\n".join(c.line for c in checks) + "\n```"


def _claims_table(checks: Sequence[Check]) -> str:
    """Paper claims: the effect against the ablation / baseline beside the stated margin."""
    rows = [["PASS" if c.passed else "FAIL", c.claim, c.detail, c.source] for c in checks]
    return _table(["", "claim", "measured (pass margin fixed in the protocol file)", "source"],
                  rows)


def _optimal_section(job: JobReport) -> str:
    out = ["## Beyond the paper: the `optimal` method (issue 7)", ""]
    rows = []
    for pr in job.protocols:
        base = pr.metrics.get("pseudo_inverse")
        if base is None:
            continue
        for name, m in pr.metrics.items():
            if m.role == "unsaturated":
                continue
            share = flow_reduction_share(m, base) if name != "pseudo_inverse" else 0.0
            own = own_states_share(m)
            rows.append([pr.protocol.name, name, fmt(m.mean_demand_flow, "mean_demand_flow"),
                         fmt(m.whole_task_optimum_flow, "whole_task_optimum_flow"),
                         _share(m.whole_task_share),
                         fmt(m.lower_bound_flow, "lower_bound_flow"),
                         "n/a" if not math.isfinite(share) else f"{100 * share:.1f} %",
                         fmt(m.own_pinv_flow, "lower_bound_flow"),
                         fmt(m.own_bound_flow, "lower_bound_flow"),
                         "n/a" if not math.isfinite(own) else f"{100 * own:.1f} %"])
    out += ["### Share of the possible flow reduction captured", "",
            f"First figure, *{_metric('whole_task_share').title}*: (Q_pseudo_inverse - "
            "Q_method) / (Q_pseudo_inverse - Q_opt), Q_opt the least mean demand flow any joint "
            "trajectory along the pseudo-inverse run's recorded endpoint path at its timing "
            "reaches over the window (issue 17's whole-task optimum, `hydroarm-optimum`; "
            "solved once per protocol whose reference is its own pseudo-inverse run). Every "
            "method of the registry on the 4.2 circle and the held-out tasks is in *Every "
            "method against the whole-task optimum* below. Second figure, "
            f"*{_metric('reduction_share').title}*: the instantaneous lower bound is, at each "
            "recorded step, the least demand flow any "
            "instantaneous method could use for that step's endpoint velocity within the joint "
            "limits (the optimal method's problem without smoothing, solved to optimality "
            "offline by the bag analysis). Share = (Q_pseudo_inverse - Q_method) / "
            "(Q_pseudo_inverse - Q_bound). Two versions: *along the pseudo-inverse run* (the "
            "bound averaged over the pseudo-inverse run's states, as earlier reports gave it) "
            "and *on its own states*, the one the goal is judged on: at sampled steps of the "
            "method's own run, the pure eq 14 pseudo-inverse's demand and the bound for the "
            "endpoint velocity the method's command achieves at that pose, so neither a "
            "different posture nor slowing down can earn a share.", "",
            _table(["protocol", "run", "avg demand [L/min]",
                    "whole-task optimum along PI run [L/min]", "share (whole task)",
                    "per-step bound along PI run [L/min]", "per-step share (PI run)",
                    "eq 14 on own states [L/min]", "bound on own states "
                    "[L/min]", "share (own states)"], rows),
            ""]
    rows = []
    for pr in job.protocols:
        aso = pr.metrics.get("anti_saturation")
        unl = unsaturated_run(pr.metrics)
        if aso is None or unl is None:
            continue
        for name, m in pr.metrics.items():
            if name == "anti_saturation" or m.role == "unsaturated":
                continue
            won = speed_won_back(m, aso, unl)
            rows.append([pr.protocol.name, name, fmt(m.mean_endpoint_speed, "mean_endpoint_speed"),
                         "n/a" if not math.isfinite(won) else f"{100 * won:.1f} %"])
        out += ["### Speed won back under saturation", "",
                f"(v_method - v_anti_saturation) / (v_unsaturated - v_anti_saturation) with "
                f"v_anti_saturation = {fmt(aso.mean_endpoint_speed, 'mean_endpoint_speed')} "
                f"mm/s and "
                f"v_unsaturated = {fmt(unl.mean_endpoint_speed, 'mean_endpoint_speed')} mm/s "
                f"(run `{unl.run}`, Q_max {unl.q_max / LPM:.1f} L/min).", "",
                _table(["protocol", "run", "avg endpoint speed [mm/s]", "speed won back"], rows),
                ""]
    rows = []
    for pr in job.protocols:
        for name, m in pr.metrics.items():
            rows.append([pr.protocol.name, name,
                         f"{math.degrees(m.limit_violation):.3f}",
                         f"{math.degrees(m.min_limit_margin):.2f}",
                         fmt(m.max_velocity_step, "max_velocity_step"), str(m.fallback_steps)])
    out += ["### Joint limits and smoothness (every run)", "",
            "Limit excursion: the largest distance by which a measured joint position passed a "
            "Table 1 limit (0 = never). Velocity step: the largest change of any commanded joint "
            "velocity from one 10 ms step to the next.", "",
            _table(["protocol", "run", "max excursion past a limit [deg]",
                    "smallest margin [deg]", "largest velocity step [deg/s]", "fallback steps"],
                   rows), ""]
    checks = [c for pr in job.protocols for c in pr.checks if c.group == "optimal"]
    out += ["### Goals", "", _checks_block(checks), ""]
    return "\n".join(out)


def _assumptions_section(job: JobReport) -> str:
    rows = [[f"`{a.file}` `{a.key}`", a.label, f"`{_value_text(a.value)}`",
             a.reason or "(no reason given in the file)"] for a in job.assumptions]
    out = ["## Parameters the paper does not give", "",
           "The same for every method and run; the experiments set only what the paper's "
           "protocols set (Q_max, Q_f, supply pressure, circle, times) and the ablations' k or "
           "k_m. Values and reasons are read from the config files the runs used. Not all were "
           "chosen blind: see the *Tuning record*.", "",
           _table(["key", "what", "value", "reason (from the file)"], rows), ""]
    if job.pid_assumed:
        out += [f"PID gains of {', '.join(job.pid_assumed)} are assumed (Table 3 gives joints 2, "
                "4 and 5 only); see `pid.gains` in `config/hydroarm.yaml`.", ""]
    return "\n".join(out)


def _tuning_section() -> str:
    rows = [[f"`{t.file}` `{t.key}`" if t.file else f"`{t.key}`", t.label,
             "" if value_of(t) is None else f"`{_value_text(value_of(t))}`", t.task, t.metric,
             t.consequence] for t in TUNING_RECORD]
    return "\n".join([
        "## Tuning record", "",
        "Every value chosen by looking at results, with the task and the metric it was tuned "
        "on (`hydroarm_control/experiments/tuning.py`). All were tuned on the paper's circle; "
        "the held-out suite and the sensitivity study run them frozen.", "",
        _table(["key", "what", "value", "tuned on (task)", "metric looked at",
                "what it weakens"], rows), ""])


def _value_text(v: object) -> str:
    return ", ".join(str(x) for x in v) if isinstance(v, list) else str(v)


def _protocol_section(pr: ProtocolReport, job: JobReport) -> str:
    p = pr.protocol
    ref = f"{p.reference.protocol}/{p.reference.run}"
    out = [f"## {p.title}" + (" (quick)" if p.is_quick else ""), "",
           f"Q_max {p.q_max / LPM:.1f} L/min, Q_f {p.q_f / LPM:.1f} L/min, "
           f"{p.supply_pressure / 1e6:.0f} MPa; circle eq 36 centre {tuple(p.center)} m, "
           f"R {p.radius} m, w {p.omega} rad/s; "
           f"start {tuple(round(math.degrees(v)) for v in p.start_joints)} deg; "
           f"algorithm {p.algorithm_start:g}-{p.algorithm_end:g} s, metrics over "
           f"{p.analysis_window[0]:g}-{p.analysis_window[1]:g} s; "
           f"paths compared with `{ref}` over "
           f"the stable period {p.path_window[0]:g}-{p.path_window[1]:g} s; "
           f"endpoint speeds and directions after a {p.motion_filter:g} s mean filter "
           "(`motion_filter_s`). "
           f"Source: {p.source}. Settings: `{Path(p.source_file).name}`.", ""]
    if pr.compare_table:
        out += ["### `hydroarm-bag compare`, with the paper's figures", "", "```",
                pr.compare_table.rstrip(), "```", ""]
    out += ["### Every run", "", _runs_table(pr), ""]
    rows = _paper_rows(pr)
    if rows:
        out += ["### Ours versus the paper", "",
                "Difference = (ours - paper) / paper. Directions are what must match; sizes "
                "differ for the reasons given under *Where the magnitudes differ*.", "",
                _table(["run", "figure", "ours", "paper", "unit", "difference", "source"], rows),
                ""]
    rows = _change_rows(pr)
    if rows:
        out += ["### The paper's percentages", "",
                _table(["comparison", "figure", "ours", "paper", "direction", "source"], rows), ""]
    paper_checks = [c for c in pr.checks if c.group == "paper"]
    sanity = [c for c in pr.checks if c.group == "sanity"]
    out += ["### The paper's effects, each against its ablation", "",
            "A claim passes only if the full method beats its ablation (or the paper's own "
            "baseline) by the margin in the protocol file, fixed before the run as half of the "
            "effect the paper reports (`claims:` in "
            f"`{Path(p.source_file).name}`). Energy (eq 38) is the system flow times the "
            "constant 12 MPa and is reported with the flow, not as an effect of its own.", "",
            _claims_table(paper_checks) if paper_checks else "_No claims (runs missing)._", "",
            "As printed by the command:", "", _checks_block(paper_checks), ""]
    if sanity:
        out += ["### Sanity checks (true by construction, not counted as effects)", "",
                _checks_block(sanity), ""]
    if pr.figures:
        out += ["### Figures", ""]
        out += [f"![{Path(f).stem}]({f})" for f in pr.figures]
        out += [""]
    if pr.bags:
        out += ["Bags: " + ", ".join(f"`{b}`" for b in pr.bags.values()), ""]
    return "\n".join(out)


def _differences_section(job: JobReport) -> str:
    families: dict[str, list[str]] = {}
    for pr in job.protocols:
        for f in figures_for(pr.protocol.name):
            unsat = unsaturated_run(pr.metrics)
            ours, key = _ours_for_figure(f, pr.metrics, unsat)
            d = _metric(key)
            if not math.isfinite(ours):
                continue
            diff = _pct(ours, d.display.to_si(f.value))
            if math.isfinite(diff) and abs(diff) > 10.0:
                families.setdefault(d.kind, []).append(
                    f"{pr.protocol.name}/{f.run} {d.title}: {fmt(ours, key)} vs {f.value:g} "
                    f"{f.unit} ({_p(diff)})")
    out = ["## Where the magnitudes differ, by how much and why", "",
           "Figures more than 10 % away from the paper's, grouped by cause. Several inputs were "
           "chosen after seeing results on this circle; the *Tuning record* below lists each "
           "with the task and metric it was tuned on.", ""]
    if not families:
        out += ["_All figures are within 10 % of the paper's._", ""]
    for family, items in families.items():
        out += [f"**{family}.** {CAUSES[family]}", ""]
        out += [f"- {i}" for i in items]
        out += [""]
    ripples = [(m.ripple, pr.protocol.name, m) for pr in job.protocols for m in pr.metrics.values()
               if math.isfinite(m.ripple)]
    if ripples:
        worst = max(ripples, key=lambda r: r[0])
        calm = min(ripples, key=lambda r: r[0])
        m = worst[2]
        out += [f"**Joint-velocity ripple of the simulated arm.** The largest is "
                f"{math.degrees(m.ripple):.1f} deg/s rms on {m.ripple_joint} at "
                f"{m.ripple_hz:.1f} Hz in {worst[1]}/{m.run} (smallest: "
                f"{math.degrees(calm[0]):.1f} deg/s rms in {calm[1]}/{calm[2].run}); ripple = "
                "q_dot minus its 0.25 s moving average. A ripple of this size is an oscillation "
                "of the joint around its setpoint in our plant (PID on the 10 ms lock-step with "
                "the Table 3 gains, assumed valve sizes and masses), not something the paper "
                "shows. It lengthens the endpoint path (compare the path-length and the filtered "
                "speeds) and turns 10 ms velocity samples, which is why speeds and directions "
                "are taken after the protocol's mean filter.", ""]
    out += ["**Kinematic versus real arm.** Our arm is the Table 1 DH model exactly, with rigid "
            "links and ideal encoders; the rig has link compliance, backlash and the hydraulic "
            "dynamics the paper cites for its own theory/measurement gap [26-28].", ""]
    return "\n".join(out)


def _which_pseudo_inverse(job: JobReport) -> str:
    """Which path Figure 14's errors are measured against, with its own limit margin."""
    ref = next((pr.metrics.get(pr.protocol.reference.run) for pr in job.protocols
                if pr.protocol.name == pr.protocol.reference.protocol), None)
    margin = ""
    if ref is not None and math.isfinite(ref.min_limit_margin):
        margin = (f" In this job that run came no closer than "
                  f"{math.degrees(ref.min_limit_margin):.2f} deg to a joint limit "
                  f"(largest excursion past one {math.degrees(ref.limit_violation):.2f} deg).")
    return ("**Which pseudo-inverse.** Every position and direction error (Figures 11 and 14) "
            "is measured against the path of the Section 4.2 `pseudo_inverse` run made through "
            "the node graph: the `pseudo_inverse` method as the flow_optimizer node runs it, "
            "with the joint-limit handling of the node and the method (docs/nodes.md, "
            "docs/resolution.md), not pure eq 14, which takes joint 5 about 4.8 deg past its "
            "limit on this circle." + margin + " The optimal method's share of the cut on its "
            "own states, in contrast, compares with pure eq 14.")


def render(job: JobReport) -> str:
    """The whole report.md."""
    all_checks = [c for pr in job.protocols for c in pr.checks]
    paper = [c for c in all_checks if c.group == "paper"]
    opt = [c for c in all_checks if c.group == "optimal"]
    sanity = [c for c in all_checks if c.group == "sanity"]
    runs = sum(len(pr.metrics) for pr in job.protocols)
    head = [
        "# hydroarm: the Section 4 experiments of Cheng et al. (2021)" +
        (" - quick variant" if job.quick else ""), "",
        f"Generated by `{job.command}`" + (f" at commit `{job.commit}`" if job.commit else "") +
        f"; {runs} runs in {job.wall_time:.0f} s wall time" +
        (f" on {job.machine}" if job.machine else "") + ".", "",
        f"**Paper effects beating their ablation by the stated margin: "
        f"{sum(c.passed for c in paper)}/{len(paper)} PASS. Goals of the optimal method "
        f"(issue 7): {sum(c.passed for c in opt)}/{len(opt)} PASS.** Sanity checks (true by "
        f"construction, not counted): {sum(c.passed for c in sanity)}/{len(sanity)}.",
        "",
    ]
    if job.quick:
        head += ["This is the shortened CI variant (a few seconds of sim time): the directions "
                 "are checked, but the magnitudes are not comparable with the paper's 30 s runs.",
                 ""]
    head += [
        "Each run is the real node graph talking over DDS on loopback: target_generator, "
        "the chain (planner, flow_optimizer and valve_controller in one control_chain process; "
        "section_4_2/pseudo_inverse on three separate processes as a cross-check), sim_plant "
        "and bag_recorder, in lock-step on sim time (sim_plant owns /clock), one bag per run. The "
        "metrics are those of `hydroarm-bag analyse` on those bags. The physics is the simulator "
        "of `hydroarm_sim` (pump station, servo valves, cylinders, Pinocchio dynamics); the "
        "parameters the paper does not give are the same for every method (listed with their "
        "reasons at the end); those chosen after seeing results on this circle are in the "
        "*Tuning record*, with what they were tuned on.", "",
        _which_pseudo_inverse(job), ""]
    if job.notes:
        head += [f"- {n}" for n in job.notes] + [""]
    body = [_protocol_section(pr, job) for pr in job.protocols]
    run_rows = []
    for k, v in job.run_wall_times.items():
        c = job.run_counters.get(k, {})
        run_rows.append([k, f"{v:.1f}", str(c.get("steps", "?")), str(c.get("resends", "?")),
                         str(c.get("timeouts", "?")), str(c.get("rejected", "?"))])
    if not run_rows:
        run_rows = [["(no runs made: the bags were re-analysed)", "", "", "", "", ""]]
    tail = [_optimal_section(job), *job.extra_sections, _differences_section(job),
            _tuning_section(), _assumptions_section(job),
            "## Run times", "",
            "Timeouts count plant steps taken without the chain's valve command (lock-step "
            "broken: not reproducible); 0 means the bag depends only on the inputs. Rejected "
            "counts valve commands the plant refused (wrong stamp, bad values).", "",
            _table(["run", "wall time [s]", "plant steps", "re-sends", "timeouts", "rejected"],
                   run_rows),
            ""]
    return "\n".join(head + body + tail)


def write_report(job: JobReport, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(job), encoding="utf-8")
    return path
