"""The Section 4 claims as PASS/FAIL checks with effect sizes, ablations and stated margins.

Each check compares runs of the same job (never against the paper's magnitudes). Three groups:

paper    the effects the paper reports, each as "the full method beats its ablation (or the
         paper's baseline) by a margin", the claims and margins read from the protocol file
         (`claims:` of config/experiments/*.yaml), fixed before the run: FO against FO with
         k = 0 (eq 30's flow gradient off) and against k_m = 0 (eq 33's joint-limit term off);
         ASFO against AS and against ASFO with k = 0. Only these count as reproduced effects.
optimal  issue 7's goals for the `optimal` method (also `claims:` rows, group optimal), plus the
         joint-limit and smoothness goals below.
sanity   checks that hold by construction of the setup and so prove no effect: the pseudo-
         inverse's pump flow pinned at Q_max and "the unlimited pump needs more than Q_max"
         (k_v was chosen so the pseudo-inverse peaks at 26.6 L/min), "anti-saturation slows the
         endpoint" (eq 21 scales the velocity by k_n <= 1). Reported, not counted.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from hydroarm_control.bags import metrics as bag_metrics
from hydroarm_control.experiments.metrics import EXPERIMENT_METRICS, RunMetrics
from hydroarm_control.experiments.protocol import ClaimSpec
from hydroarm_control.experiments.reference import figure

# "Flow pinned at Q_max" (sanity): the pump delivers at least this share of Q_max at its peak.
PINNED_SHARE = 0.95
LIMIT_TOLERANCE = math.radians(0.1)  # encoder-level tolerance on "never violated" [rad]


@dataclass(frozen=True)
class Check:
    """One claim: which protocol, what is claimed, the numbers, PASS/FAIL, its group."""

    protocol: str
    claim: str
    passed: bool
    detail: str
    source: str  # the paper section / issue that states it
    group: str = "paper"  # "paper" (counted effects), "optimal" (issue 7), "sanity"
    effect: float = math.nan  # the measured effect: % of the ablation, or in the margin's unit
    margin: str = ""  # the stated pass margin, as text

    @property
    def line(self) -> str:
        verdict = "PASS" if self.passed else "FAIL"
        return f"{verdict}  [{self.protocol}] {self.claim}: {self.detail}"


def _lpm(x: float) -> str:
    return f"{EXPERIMENT_METRICS['mean_system_flow'].display.from_si(x):.3f} L/min"


def _pct(new: float, old: float) -> str:
    return f"{100.0 * (new - old) / old:+.2f} %" if old else "n/a"


def bound_share(method: float, baseline: float, bound: float) -> float:
    """(baseline - method) / (baseline - bound); NaN when no cut is possible."""
    share = bag_metrics.share_of_reduction(baseline, method, bound)
    return math.nan if share is None else share / 100.0


def flow_reduction_share(method: RunMetrics, baseline: RunMetrics) -> float:
    """Share of the cut (baseline -> instantaneous bound) along the *baseline's* states:
    (Q_baseline - Q_method) / (Q_baseline - Q_bound(baseline run)). Shown for comparison with
    earlier reports; the goal is judged on the method's own states (`own_states_share`)."""
    return bound_share(method.mean_demand_flow, baseline.mean_demand_flow,
                       baseline.lower_bound_flow)


def own_states_share(method: RunMetrics) -> float:
    """Share of the achievable cut on the method's own states: at the sampled steps of its own
    run, (Q_pi - Q_method) / (Q_pi - Q_bound), with Q_pi the pseudo-inverse's (eq 14) demand and
    Q_bound the instantaneous bound, both for the endpoint velocity the method's command
    achieves at that pose (analysis.own_states_flows)."""
    return bound_share(method.own_method_flow, method.own_pinv_flow, method.own_bound_flow)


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


# ---- claims of the protocol file ----------------------------------------------------------



# What a claim may compare: a registered figure of RunMetrics, or one of the shares across runs.
CROSS_RUN_CLAIMS = ("bound_share_own", "speed_won_back")
CLAIM_METRICS: frozenset[str] = frozenset(
    {f.name for f in dataclasses.fields(RunMetrics) if f.name in EXPERIMENT_METRICS}
    | set(CROSS_RUN_CLAIMS))


def claim_value(spec_metric: str, run: RunMetrics, runs: Mapping[str, RunMetrics]) -> float:
    """The value of a claim's metric for one run (SI; shares as fractions)."""
    if spec_metric == "bound_share_own":
        return own_states_share(run)
    if spec_metric == "speed_won_back":
        aso, unl = runs.get("anti_saturation"), unsaturated_run(runs)
        return math.nan if aso is None or unl is None else speed_won_back(run, aso, unl)
    return float(getattr(run, spec_metric))


def _shown(metric: str, value: float) -> float:
    """A claim's SI value in the metric's display unit (the registry's)."""
    return EXPERIMENT_METRICS[metric].display.from_si(value)


def _show(metric: str, value: float) -> str:
    unit = EXPERIMENT_METRICS[metric].display.symbol
    return "n/a" if not math.isfinite(value) else f"{_shown(metric, value):.2f} {unit}".rstrip()


def evaluate_claim(protocol: str, spec: ClaimSpec, runs: Mapping[str, RunMetrics]
                   ) -> Check | None:
    """One claim of the protocol file as a Check; None when its runs are not in this job."""
    run = runs.get(spec.run)
    other = runs.get(spec.against) if spec.against else None
    if run is None or (spec.against and other is None):
        return None
    value = claim_value(spec.metric, run, runs)
    paper = f"; paper {spec.paper}" if spec.paper else ""
    if spec.kind == "within":
        assert spec.limit is not None
        ok = value <= spec.limit if spec.better == "lower" else value >= spec.limit
        rel = "<=" if spec.better == "lower" else ">="
        detail = (f"{_show(spec.metric, value)} (pass: {rel} {_show(spec.metric, spec.limit)})"
                  + paper)
        return Check(protocol, spec.claim, bool(ok and math.isfinite(value)), detail,
                     spec.source, spec.group, _shown(spec.metric, value),
                     f"{rel} {_show(spec.metric, spec.limit)}")
    assert other is not None
    base = claim_value(spec.metric, other, runs)
    if spec.kind == "equal":
        assert spec.margin_pct is not None
        diff = 100.0 * (value - base) / base if base else math.nan
        ok = math.isfinite(diff) and abs(diff) <= spec.margin_pct
        detail = (f"{_show(spec.metric, value)} vs {_show(spec.metric, base)} ({spec.against}), "
                  f"{diff:+.2f} % (pass: within +-{spec.margin_pct:g} %)" + paper)
        return Check(protocol, spec.claim, bool(ok), detail, spec.source, spec.group, diff,
                     f"+-{spec.margin_pct:g} %")
    # "beats": the improvement of `run` over `against`, in % of `against` or in SI.
    gain = (base - value) if spec.better == "lower" else (value - base)
    if spec.margin_pct is not None:
        effect = 100.0 * gain / abs(base) if base else math.nan
        margin_text = f">= {spec.margin_pct:g} %"
        ok = math.isfinite(effect) and effect >= spec.margin_pct
        effect_text = f"{effect:+.2f} %"
    else:
        assert spec.margin is not None
        effect = _shown(spec.metric, gain)  # in the shown unit
        margin_text = f">= {_show(spec.metric, spec.margin)}"
        ok = math.isfinite(gain) and gain >= spec.margin
        effect_text = f"{_show(spec.metric, gain)}"
    word = "lower" if spec.better == "lower" else "higher"
    detail = (f"{_show(spec.metric, base)} ({spec.against}) -> {_show(spec.metric, value)}: "
              f"{effect_text} {word} (pass: {margin_text})" + paper)
    return Check(protocol, spec.claim, bool(ok), detail, spec.source, spec.group, effect,
                 margin_text)


def claim_checks(protocol: str, claims: Sequence[ClaimSpec], runs: Mapping[str, RunMetrics]
                 ) -> list[Check]:
    out = [evaluate_claim(protocol, c, runs) for c in claims]
    return [c for c in out if c is not None]


# ---- sanity: true by construction, reported and not counted --------------------------------


def sanity_checks(protocol: str, runs: Mapping[str, RunMetrics]) -> list[Check]:
    out: list[Check] = []
    pi, aso, unl = runs.get("pseudo_inverse"), runs.get("anti_saturation"), unsaturated_run(runs)
    if pi is not None and unl is not None:
        pinned = pi.peak_system_flow >= PINNED_SHARE * pi.q_max and pi.saturated_fraction > 0.0
        _check(out, protocol, "pseudo_inverse: the pump flow is pinned at Q_max",
               pinned, f"peak {_lpm(pi.peak_system_flow)} of Q_max {_lpm(pi.q_max)}, demand above "
               f"Q_max {100 * pi.saturated_fraction:.1f} % of the time", "Section 4.3, Figure 12",
               "sanity")
        peak = figure(protocol, "pseudo_inverse", "unsaturated_peak_flow")
        _check(out, protocol, "without the pump limit the pseudo-inverse needs more than Q_max",
               unl.peak_system_flow > pi.q_max,
               f"unlimited-pump peak {_lpm(unl.peak_system_flow)}"
               + (f" (paper {peak.value:g} {peak.unit})" if peak else "") +
               f" > {_lpm(pi.q_max)}", "Section 4.3, Figure 12", "sanity")
    if aso is not None and unl is not None:
        slow = figure(protocol, "anti_saturation", "mean_endpoint_speed")
        fast = figure(protocol, "pseudo_inverse", "mean_endpoint_speed")  # "the original value"
        _check(out, protocol, "anti_saturation slows the endpoint",
               aso.mean_endpoint_speed < unl.mean_endpoint_speed,
               f"{_show('mean_endpoint_speed', aso.mean_endpoint_speed)} vs "
               f"{_show('mean_endpoint_speed', unl.mean_endpoint_speed)} with the unlimited pump"
               + (f" (paper {slow.value:g} vs {fast.value:g})" if slow and fast else ""),
               "Section 4.3, Figure 13", "sanity")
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
        _check(out, protocol,
               "optimal: largest joint velocity step no larger than pseudo_inverse's",
               opt.max_velocity_step <= pi.max_velocity_step,
               f"{math.degrees(opt.max_velocity_step):.3f} vs "
               f"{math.degrees(pi.max_velocity_step):.3f} deg/s per step", "issue 7", "optimal")
    return out


def protocol_checks(protocol: str, claims: Sequence[ClaimSpec],
                    runs: Mapping[str, RunMetrics]) -> list[Check]:
    """Every check of one protocol: its file's claims (paper, optimal), the optimal method's
    joint-limit and smoothness goals, and the sanity list."""
    return (claim_checks(protocol, claims, runs) + _common_optimal_checks(protocol, runs)
            + sanity_checks(protocol, runs))
