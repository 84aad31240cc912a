"""The expected directions of every Section 4 effect, and issue 7's goals, as PASS/FAIL checks.

Each check compares runs of the same job (never against the paper's magnitudes): the paper says
which way each effect goes, the simulator's physics must say the same.

Section 4.2 (no saturation): flow optimisation (eq 34) lowers the average demand flow, the
  system flow and the energy (eq 38) against the pseudo-inverse (eq 14), with the same endpoint
  path.
Section 4.3 (saturation): the pseudo-inverse's flow is pinned at Q_max and it leaves the path
  (largest direction error); anti-saturation (eqs 20-21) keeps the direction but slows the
  endpoint; anti-saturation + flow optimisation is faster than anti-saturation with a smaller
  position error (and uses less energy).
Issue 7 (`optimal`): >= 20 % lower average demand flow than the pseudo-inverse without
  saturation and >= 80 % of the possible reduction (pseudo-inverse -> instantaneous lower bound);
  under saturation >= 75 % of the lost speed won back and a lower average position error than
  anti_saturation_flow_optimization; joint limits never violated; largest step-to-step joint
  velocity change no larger than the pseudo-inverse's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from hydroarm_control.bags import metrics as bag_metrics
from hydroarm_control.experiments.metrics import RunMetrics

LPM = 1e-3 / 60.0

# "Same endpoint path" (Section 4.2, Figure 11a: "almost unchanged"): the paper gives no number;
# we require the average distance between the two paths to stay below 2.5 % of the 0.4 m radius.
SAME_PATH_MEAN_ERROR = 0.010  # [m]
# "Flow pinned at Q_max": the pump delivers at least this share of Q_max at its peak.
PINNED_SHARE = 0.95
OPTIMAL_FLOW_REDUCTION = 0.20
OPTIMAL_BOUND_SHARE = 0.80
OPTIMAL_SPEED_WON_BACK = 0.75
LIMIT_TOLERANCE = math.radians(0.1)  # encoder-level tolerance on "never violated" [rad]


@dataclass(frozen=True)
class Check:
    """One expected direction or goal: which protocol, what is claimed, the numbers, PASS/FAIL."""

    protocol: str
    claim: str
    passed: bool
    detail: str
    source: str  # the paper section / issue that states it
    group: str = "paper"  # "paper" (directions of Section 4) or "optimal" (issue 7 goals)

    @property
    def line(self) -> str:
        return f"{'PASS' if self.passed else 'FAIL'}  [{self.protocol}] {self.claim}: {self.detail}"


def _lpm(x: float) -> str:
    return f"{x / LPM:.3f} L/min"


def _pct(new: float, old: float) -> str:
    return f"{100.0 * (new - old) / old:+.2f} %" if old else "n/a"


def flow_reduction_share(method: RunMetrics, baseline: RunMetrics) -> float:
    """Issue 7: share of the possible reduction (baseline -> instantaneous bound) captured.

    (Q_baseline - Q_method) / (Q_baseline - Q_bound), average demand flows over the window, with
    the bound averaged over the baseline (pseudo-inverse) run's steps, as `hydroarm-bag analyse`
    reports it; NaN when no reduction is possible."""
    share = bag_metrics.share_of_reduction(baseline.mean_demand_flow, method.mean_demand_flow,
                                           baseline.lower_bound_flow)
    return math.nan if share is None else share / 100.0


def speed_won_back(method: RunMetrics, anti_saturation: RunMetrics,
                   unsaturated: RunMetrics) -> float:
    """Issue 7: (v_method - v_AS) / (v_unsaturated - v_AS), average endpoint speeds; NaN when
    no speed was lost."""
    won = bag_metrics.speed_won_back(method.mean_endpoint_speed,
                                     anti_saturation.mean_endpoint_speed,
                                     unsaturated.mean_endpoint_speed)
    return math.nan if won is None else won / 100.0


def unsaturated_run(runs: Mapping[str, RunMetrics]) -> RunMetrics | None:
    """The unlimited-pump run of a protocol (role "unsaturated"), if it has one."""
    return next((m for m in runs.values() if m.role == "unsaturated"), None)


def _check(out: list[Check], protocol: str, claim: str, passed: bool, detail: str, source: str,
           group: str = "paper") -> None:
    out.append(Check(protocol, claim, bool(passed), detail, source, group))


def section_4_2_checks(protocol: str, runs: Mapping[str, RunMetrics]) -> list[Check]:
    out: list[Check] = []
    pi, fo = runs.get("pseudo_inverse"), runs.get("flow_optimization")
    if pi is not None and fo is not None:
        _check(out, protocol, "flow_optimization lowers the average demand flow (eq 18)",
               fo.mean_theoretical_flow < pi.mean_theoretical_flow,
               f"{_lpm(pi.mean_theoretical_flow)} -> {_lpm(fo.mean_theoretical_flow)} "
               f"({_pct(fo.mean_theoretical_flow, pi.mean_theoretical_flow)}; paper -12.12 %)",
               "Section 4.2, Figure 8")
        _check(out, protocol, "flow_optimization lowers the average system (pump) flow",
               fo.mean_system_flow < pi.mean_system_flow,
               f"{_lpm(pi.mean_system_flow)} -> {_lpm(fo.mean_system_flow)} "
               f"({_pct(fo.mean_system_flow, pi.mean_system_flow)}; paper -9.85 %)",
               "Section 4.2, Figure 10")
        _check(out, protocol, "flow_optimization lowers the energy (eq 38)",
               fo.energy < pi.energy,
               f"{pi.energy / 1e3:.3f} kJ -> {fo.energy / 1e3:.3f} kJ "
               f"({_pct(fo.energy, pi.energy)}; paper -9.85 %)", "Section 4.2, eq 38")
        _check(out, protocol, "flow_optimization keeps the endpoint path of the pseudo-inverse",
               fo.mean_position_error < SAME_PATH_MEAN_ERROR,
               f"mean distance between the paths {fo.mean_position_error * 1e3:.2f} mm "
               f"(max {fo.max_position_error * 1e3:.2f} mm; criterion mean < "
               f"{SAME_PATH_MEAN_ERROR * 1e3:.0f} mm)", "Section 4.2, Figure 11a")
    opt = runs.get("optimal")
    if pi is not None and opt is not None:
        cut = 1.0 - opt.mean_demand_flow / pi.mean_demand_flow
        _check(out, protocol, "optimal: >= 20 % lower average demand flow than pseudo_inverse",
               cut >= OPTIMAL_FLOW_REDUCTION,
               f"{_lpm(pi.mean_demand_flow)} -> {_lpm(opt.mean_demand_flow)} "
               f"({-100 * cut:+.2f} %)", "issue 7", "optimal")
        share = flow_reduction_share(opt, pi)
        if not math.isnan(pi.lower_bound_flow):  # NaN: not computed (--no-bound), no check
            _check(out, protocol, "optimal: >= 80 % of the possible flow reduction captured",
                   share >= OPTIMAL_BOUND_SHARE,
                   f"{100 * share:.1f} % (instantaneous bound along the pseudo-inverse run "
                   f"{_lpm(pi.lower_bound_flow)})",
                   "issue 7", "optimal")
    out += _common_optimal_checks(protocol, runs)
    return out


def section_4_3_checks(protocol: str, runs: Mapping[str, RunMetrics]) -> list[Check]:
    out: list[Check] = []
    pi = runs.get("pseudo_inverse")
    aso = runs.get("anti_saturation")
    asfo = runs.get("anti_saturation_flow_optimization")
    unl = unsaturated_run(runs)
    if pi is not None:
        pinned = pi.peak_system_flow >= PINNED_SHARE * pi.q_max and pi.saturated_fraction > 0.0
        _check(out, protocol, "pseudo_inverse: the pump flow is pinned at Q_max",
               pinned, f"peak {_lpm(pi.peak_system_flow)} of Q_max {_lpm(pi.q_max)}, demand above "
               f"Q_max {100 * pi.saturated_fraction:.1f} % of the time", "Section 4.3, Figure 12")
    if pi is not None and unl is not None:
        _check(out, protocol, "without the pump limit the pseudo-inverse needs more than Q_max",
               unl.peak_system_flow > pi.q_max,
               f"unlimited-pump peak {_lpm(unl.peak_system_flow)} (paper 23.5 L/min) > "
               f"{_lpm(pi.q_max)}", "Section 4.3, Figure 12")
    if pi is not None and aso is not None and asfo is not None:
        _check(out, protocol, "pseudo_inverse leaves the path: the largest direction error",
               pi.max_direction_error > max(aso.max_direction_error, asfo.max_direction_error),
               f"max direction error {math.degrees(pi.max_direction_error):.2f} deg vs "
               f"{math.degrees(aso.max_direction_error):.2f} (anti_saturation), "
               f"{math.degrees(asfo.max_direction_error):.2f} (+flow optimisation); paper 28.97 "
               f"vs 8.19 deg", "Section 4.3, Figure 14")
    if aso is not None and unl is not None:
        _check(out, protocol, "anti_saturation slows the endpoint",
               aso.mean_endpoint_speed < unl.mean_endpoint_speed,
               f"{aso.mean_endpoint_speed * 1e3:.2f} mm/s vs {unl.mean_endpoint_speed * 1e3:.2f} "
               "mm/s with the unlimited pump"
               + (f", {pi.mean_endpoint_speed * 1e3:.2f} mm/s for the saturated pseudo-inverse"
                  if pi is not None else "") + " (paper 267.48 vs 308.05)",
               "Section 4.3, Figure 13")
    if aso is not None and asfo is not None:
        _check(out, protocol, "anti_saturation_flow_optimization is faster than anti_saturation",
               asfo.mean_endpoint_speed > aso.mean_endpoint_speed,
               f"{aso.mean_endpoint_speed * 1e3:.2f} -> {asfo.mean_endpoint_speed * 1e3:.2f} mm/s "
               f"({_pct(asfo.mean_endpoint_speed, aso.mean_endpoint_speed)}; paper +7.52 %)",
               "Section 4.3, Figure 13")
        _check(out, protocol,
               "anti_saturation_flow_optimization has a smaller position error than anti_saturation",
               asfo.mean_position_error < aso.mean_position_error,
               f"mean {aso.mean_position_error * 1e3:.2f} -> {asfo.mean_position_error * 1e3:.2f} mm"
               f" ({_pct(asfo.mean_position_error, aso.mean_position_error)}; paper -42.59 %)",
               "Section 4.3, Figure 14")
        _check(out, protocol, "anti_saturation_flow_optimization uses less energy than "
               "anti_saturation", asfo.energy < aso.energy,
               f"{aso.energy / 1e3:.3f} -> {asfo.energy / 1e3:.3f} kJ "
               f"({_pct(asfo.energy, aso.energy)}; paper -4.37 %)", "Section 4.3, eq 38")
    opt = runs.get("optimal")
    if opt is not None and aso is not None and unl is not None:
        won = speed_won_back(opt, aso, unl)
        detail = f"{100 * won:.1f} % of the lost speed won back"
        if asfo is not None:
            detail += f" (anti_saturation_flow_optimization {100 * speed_won_back(asfo, aso, unl):.1f} %)"
        _check(out, protocol, "optimal: >= 75 % of the speed lost to saturation won back",
               won >= OPTIMAL_SPEED_WON_BACK, detail, "issue 7", "optimal")
    if opt is not None and asfo is not None:
        _check(out, protocol, "optimal: lower average position error than "
               "anti_saturation_flow_optimization",
               opt.mean_position_error < asfo.mean_position_error,
               f"{opt.mean_position_error * 1e3:.2f} vs {asfo.mean_position_error * 1e3:.2f} mm",
               "issue 7", "optimal")
    out += _common_optimal_checks(protocol, runs)
    return out


def _common_optimal_checks(protocol: str, runs: Mapping[str, RunMetrics]) -> list[Check]:
    out: list[Check] = []
    opt, pi = runs.get("optimal"), runs.get("pseudo_inverse")
    if opt is None:
        return out
    _check(out, protocol, "optimal: joint limits never violated",
           opt.limit_violation <= LIMIT_TOLERANCE,
           f"largest excursion past a limit {math.degrees(opt.limit_violation):.3f} deg, "
           f"smallest margin {math.degrees(opt.min_limit_margin):.2f} deg", "issue 7", "optimal")
    if pi is not None:
        _check(out, protocol, "optimal: largest joint velocity step no larger than pseudo_inverse's",
               opt.max_velocity_step <= pi.max_velocity_step,
               f"{math.degrees(opt.max_velocity_step):.3f} vs "
               f"{math.degrees(pi.max_velocity_step):.3f} deg/s per step", "issue 7", "optimal")
    return out


def protocol_checks(base_protocol: str, protocol: str,
                    runs: Mapping[str, RunMetrics]) -> list[Check]:
    """The checks of one protocol (`base_protocol` selects which: section_4_2 or section_4_3)."""
    if base_protocol == "section_4_2":
        return section_4_2_checks(protocol, runs)
    if base_protocol == "section_4_3":
        return section_4_3_checks(protocol, runs)
    return _common_optimal_checks(protocol, runs)
