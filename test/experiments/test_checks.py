"""The claims of the protocol files as checks: effect sizes against ablations, stated margins.

The runs here are synthetic RunMetrics; the claims and margins are the shipped ones
(config/experiments/*.yaml), so a changed margin in a file is tested as it is. Each check is
also run on its own ablation: the full method's figures replaced by the ablation's must FAIL.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from hydroarm_control.experiments.checks import (
    flow_reduction_share,
    own_states_share,
    protocol_checks,
    speed_won_back,
)
from hydroarm_control.experiments.metrics import RunMetrics
from hydroarm_control.experiments.protocol import load_protocol

LPM = 1e-3 / 60.0
P42 = load_protocol("section_4_2")
P43 = load_protocol("section_4_3")


def metrics(run: str, method: str | None = None, **kw: object) -> RunMetrics:
    base: dict[str, object] = dict(
        protocol="p", run=run, method=method or run, q_max=17 * LPM, q_f=15 * LPM,
        window=(10.0, 40.0), mean_system_flow=15 * LPM, peak_system_flow=17 * LPM,
        mean_demand_flow=14 * LPM, peak_demand_flow=16 * LPM, peak_demand_before=20 * LPM,
        mean_theoretical_flow=13 * LPM, energy=90e3, mean_power=3000.0,
        cumulative_flow=7e-3, mean_endpoint_speed=0.3, max_position_error=0.05,
        mean_position_error=0.02, max_direction_error=math.radians(10.0),
        saturated_fraction=0.2, mean_compute_time=1e-3, p99_compute_time=2e-3,
        mean_joint_speeds=(0.1,) * 7, lower_bound_flow=10 * LPM, max_velocity_step=0.05,
        limit_violation=0.0, min_limit_margin=math.radians(3.0))
    base.update(kw)
    return RunMetrics(**base)  # type: ignore[arg-type]


def runs_4_2() -> dict[str, RunMetrics]:
    return {
        "pseudo_inverse": metrics("pseudo_inverse", mean_theoretical_flow=12.6 * LPM,
                                  mean_system_flow=15.7 * LPM, mean_demand_flow=13 * LPM,
                                  mean_position_error=0.0, max_velocity_step=0.05,
                                  mean_endpoint_speed=0.310, energy=94e3),
        "flow_optimization": metrics("flow_optimization", mean_theoretical_flow=11.1 * LPM,
                                     mean_system_flow=14.2 * LPM, mean_position_error=0.004,
                                     min_limit_margin=math.radians(2.3), energy=85e3),
        # k = 0: little left of the flow cut (the 3.8 %), joint limits still kept
        "flow_optimization_k0": metrics("flow_optimization_k0", "flow_optimization",
                                        role="ablation", mean_theoretical_flow=12.2 * LPM,
                                        mean_system_flow=15.1 * LPM, mean_position_error=0.003,
                                        min_limit_margin=math.radians(2.5)),
        # k_m = 0: the flow gradient runs joint 5 onto its limit
        "flow_optimization_km0": metrics("flow_optimization_km0", "flow_optimization",
                                         role="ablation", mean_theoretical_flow=11.0 * LPM,
                                         mean_system_flow=14.1 * LPM,
                                         min_limit_margin=math.radians(0.1)),
        # own states: pinv 13 L/min, bound 9 L/min, optimal 9.5 L/min: share 3.5/4
        "optimal": metrics("optimal", mean_demand_flow=9.5 * LPM, max_velocity_step=0.04,
                           mean_endpoint_speed=0.309, mean_position_error=0.005,
                           own_method_flow=9.5 * LPM, own_pinv_flow=13 * LPM,
                           own_bound_flow=9 * LPM),
    }


def runs_4_3() -> dict[str, RunMetrics]:
    return {
        "pseudo_inverse": metrics("pseudo_inverse", peak_system_flow=16.9 * LPM,
                                  saturated_fraction=0.3, max_direction_error=math.radians(29),
                                  max_velocity_step=0.05),
        "anti_saturation": metrics("anti_saturation", mean_endpoint_speed=0.267,
                                   max_direction_error=math.radians(9),
                                   mean_system_flow=15.5 * LPM,
                                   mean_position_error=0.043, max_position_error=0.090),
        "anti_saturation_flow_optimization": metrics(
            "anti_saturation_flow_optimization", mean_endpoint_speed=0.288,
            max_direction_error=math.radians(8), mean_position_error=0.025,
            max_position_error=0.072, mean_system_flow=14.9 * LPM),
        # the k = 0 figures: barely faster than anti_saturation
        "anti_saturation_flow_optimization_k0": metrics(
            "anti_saturation_flow_optimization_k0", "anti_saturation_flow_optimization",
            role="ablation", mean_endpoint_speed=0.2804 * 0.267 / 0.2785,
            max_direction_error=math.radians(8.5), mean_position_error=0.040,
            max_position_error=0.088),
        "optimal": metrics("optimal", mean_endpoint_speed=0.300, mean_position_error=0.02,
                           max_velocity_step=0.04),
        "pseudo_inverse_unlimited": metrics("pseudo_inverse_unlimited", "pseudo_inverse",
                                            role="unsaturated", q_max=62 * LPM,
                                            mean_endpoint_speed=0.308,
                                            peak_system_flow=23.5 * LPM),
    }


def checks_of(section: str, runs: dict[str, RunMetrics]):
    p = P42 if section == "4.2" else P43
    return protocol_checks("p", p.claims, runs)


def test_every_claim_passes_on_paper_like_numbers() -> None:
    for section, runs in (("4.2", runs_4_2()), ("4.3", runs_4_3())):
        checks = checks_of(section, runs)
        p = P42 if section == "4.2" else P43
        # every claim of the file is evaluated, plus the optimal goals and the sanity list
        assert len([c for c in checks if c.group != "sanity"]) >= len(p.claims)
        assert all(c.passed for c in checks), [c.line for c in checks if not c.passed]


def test_sanity_checks_are_not_counted_as_paper_effects() -> None:
    checks = checks_of("4.3", runs_4_3())
    sanity = {c.claim for c in checks if c.group == "sanity"}
    assert any("pinned at Q_max" in c for c in sanity)
    assert any("slows the endpoint" in c for c in sanity)
    assert any("needs more than Q_max" in c for c in sanity)
    paper = [c.claim for c in checks if c.group == "paper"]
    assert not any("pinned" in c or "slows the endpoint" in c for c in paper)
    # energy is reported with the system flow, never as a claim of its own
    assert not any(c.metric == "energy" for c in P42.claims + P43.claims)


def test_margins_are_half_the_papers_effects() -> None:
    """The rule written in the protocol files, against the paper's figures written out."""
    by_metric = {(c.against, c.metric): c.margin_pct for c in P42.claims + P43.claims
                 if c.group == "paper"}
    assert by_metric[("flow_optimization_k0", "mean_theoretical_flow")] == \
        pytest.approx(0.5 * 100 * (12.654 - 11.120) / 12.654, abs=0.01)
    assert by_metric[("flow_optimization_k0", "mean_system_flow")] == \
        pytest.approx(0.5 * 100 * (15.687 - 14.197) / 15.687, abs=0.01)
    assert by_metric[("anti_saturation", "mean_endpoint_speed")] == \
        pytest.approx(0.5 * 100 * (287.60 - 267.48) / 267.48, abs=0.01)
    assert by_metric[("anti_saturation", "mean_position_error")] == \
        pytest.approx(0.5 * 100 * (42.83 - 24.59) / 42.83, abs=0.01)


# The ablation of each check: the full method's figures replaced by its ablation's own must
# turn exactly the claims about that mechanism into FAILs.
@pytest.mark.parametrize("section, full, ablation, claims", [
    ("4.2", "flow_optimization", "flow_optimization_k0", ("flow gradient (eq 30) lowers",)),
    ("4.2", "flow_optimization", "flow_optimization_km0", ("joint-limit term",)),
    ("4.3", "anti_saturation_flow_optimization", "anti_saturation_flow_optimization_k0",
     ("faster", "position error", "less system flow")),
])
def test_a_check_run_on_its_own_ablation_fails(section: str, full: str, ablation: str,
                                               claims: tuple[str, ...]) -> None:
    runs = runs_4_2() if section == "4.2" else runs_4_3()
    runs[full] = dataclasses.replace(runs[ablation], run=full, role="method")
    failed = [c for c in checks_of(section, runs) if not c.passed]
    assert failed, "a check that cannot fail on its ablation proves nothing"
    assert any(any(k in c.claim for k in claims) for c in failed), [c.line for c in failed]


def test_an_effect_just_below_its_margin_fails_and_just_above_passes() -> None:
    spec = next(c for c in P42.claims if c.against == "flow_optimization_k0"
                and c.metric == "mean_system_flow")
    base = runs_4_2()["flow_optimization_k0"].mean_system_flow
    for factor, ok in ((1.0 - (spec.margin_pct - 0.05) / 100, False),
                       (1.0 - (spec.margin_pct + 0.05) / 100, True)):
        runs = runs_4_2()
        runs["flow_optimization"] = dataclasses.replace(runs["flow_optimization"],
                                                        mean_system_flow=base * factor)
        check = next(c for c in checks_of("4.2", runs) if c.claim == spec.claim)
        assert check.passed is ok, check.line
        assert check.effect == pytest.approx(100 * (1 - factor), abs=1e-9)


# Each case breaks one claim; the check of that claim must FAIL.
@pytest.mark.parametrize("section, run, change, claim", [
    ("4.2", "flow_optimization", {"mean_theoretical_flow": 11.7 * LPM}, "theoretical joint"),
    ("4.2", "flow_optimization", {"mean_position_error": 0.011}, "keeps the endpoint path"),
    ("4.2", "pseudo_inverse", {"mean_demand_flow": 11.6 * LPM}, ">= 20 % lower"),
    # 80 % of the cut on own states: (13 - 9.9) / (13 - 9) = 77.5 %
    ("4.2", "optimal", {"own_method_flow": 9.9 * LPM}, "own states"),
    # a flow cut by slowing down: 2 % slower than the pseudo-inverse
    ("4.2", "optimal", {"mean_endpoint_speed": 0.310 * 0.98}, "same average endpoint speed"),
    ("4.2", "optimal", {"limit_violation": math.radians(0.5)}, "joint limits"),
    ("4.2", "optimal", {"max_velocity_step": 0.06}, "velocity step"),
    ("4.3", "pseudo_inverse", {"max_direction_error": math.radians(11)}, "keeps the direction"),
    ("4.3", "anti_saturation_flow_optimization", {"max_position_error": 0.085},
     "maximum position error"),
    ("4.3", "optimal", {"mean_endpoint_speed": 0.28}, "won back"),
    ("4.3", "optimal", {"mean_position_error": 0.03}, "lower average position error"),
])
def test_breaking_one_claim_fails_its_check(section: str, run: str, change: dict,
                                            claim: str) -> None:
    runs = runs_4_2() if section == "4.2" else runs_4_3()
    runs[run] = dataclasses.replace(runs[run], **change)
    failed = [c for c in checks_of(section, runs) if not c.passed]
    assert failed and all(claim in c.claim for c in failed), [c.line for c in failed]
    assert all(c.line.startswith("FAIL") for c in failed)


def test_speed_won_back_is_the_share_of_the_lost_speed() -> None:
    r = runs_4_3()
    # (0.300 - 0.267) / (0.308 - 0.267), written out
    assert speed_won_back(r["optimal"], r["anti_saturation"], r["pseudo_inverse_unlimited"]) == \
        pytest.approx(0.033 / 0.041)
    same = dataclasses.replace(r["pseudo_inverse_unlimited"], mean_endpoint_speed=0.267)
    assert math.isnan(speed_won_back(r["optimal"], r["anti_saturation"], same))


def test_the_two_shares_use_different_states() -> None:
    r = runs_4_2()
    # along the pseudo-inverse run: (13 - 9.5) / (13 - 10); on own states (13 - 9.5) / (13 - 9)
    assert flow_reduction_share(r["optimal"], r["pseudo_inverse"]) == pytest.approx(3.5 / 3.0)
    assert own_states_share(r["optimal"]) == pytest.approx(3.5 / 4.0)


def test_missing_runs_give_fewer_checks_not_errors() -> None:
    only = {"pseudo_inverse": runs_4_3()["pseudo_inverse"]}
    assert checks_of("4.3", only) == []


def test_an_unmeasured_share_fails_rather_than_passes() -> None:
    runs = runs_4_2()
    runs["optimal"] = dataclasses.replace(runs["optimal"], own_bound_flow=math.nan)
    check = next(c for c in checks_of("4.2", runs) if "own states" in c.claim)
    assert not check.passed
