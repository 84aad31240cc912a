"""Each expected direction turns into a PASS when it holds and a FAIL when it does not."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hydroarm_control.experiments.checks import (
    flow_reduction_share,
    section_4_2_checks,
    section_4_3_checks,
    speed_won_back,
)
from hydroarm_control.experiments.metrics import RunMetrics

LPM = 1e-3 / 60.0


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
        limit_violation=0.0, min_limit_margin=0.1)
    base.update(kw)
    return RunMetrics(**base)  # type: ignore[arg-type]


def runs_4_2() -> dict[str, RunMetrics]:
    return {
        "pseudo_inverse": metrics("pseudo_inverse", mean_theoretical_flow=12.6 * LPM,
                                  mean_system_flow=15.7 * LPM, energy=94e3,
                                  mean_demand_flow=13 * LPM, mean_position_error=0.0,
                                  lower_bound_flow=9 * LPM, max_velocity_step=0.05),
        "flow_optimization": metrics("flow_optimization", mean_theoretical_flow=11.1 * LPM,
                                     mean_system_flow=14.2 * LPM, energy=85e3,
                                     mean_position_error=0.004),
        "optimal": metrics("optimal", mean_demand_flow=9.5 * LPM, lower_bound_flow=9 * LPM,
                           max_velocity_step=0.04),
    }


def runs_4_3() -> dict[str, RunMetrics]:
    return {
        "pseudo_inverse": metrics("pseudo_inverse", peak_system_flow=16.9 * LPM,
                                  saturated_fraction=0.3, max_direction_error=math.radians(29),
                                  max_velocity_step=0.05),
        "anti_saturation": metrics("anti_saturation", mean_endpoint_speed=0.267,
                                   max_direction_error=math.radians(9),
                                   mean_position_error=0.043, energy=80e3),
        "anti_saturation_flow_optimization": metrics(
            "anti_saturation_flow_optimization", mean_endpoint_speed=0.288,
            max_direction_error=math.radians(8), mean_position_error=0.025, energy=76e3),
        "optimal": metrics("optimal", mean_endpoint_speed=0.300, mean_position_error=0.02,
                           max_velocity_step=0.04),
        "pseudo_inverse_unlimited": metrics("pseudo_inverse_unlimited", "pseudo_inverse", role="unsaturated",
                                            q_max=62 * LPM, mean_endpoint_speed=0.308,
                                            peak_system_flow=23.5 * LPM),
    }


def test_all_directions_pass_on_paper_like_numbers() -> None:
    checks = section_4_2_checks("p", runs_4_2()) + section_4_3_checks("p", runs_4_3())
    assert len(checks) == (4 + 2 + 2) + (7 + 2 + 2)
    assert all(c.passed for c in checks), [c.line for c in checks if not c.passed]
    assert all(c.line.startswith("PASS  [p] ") for c in checks)


# Each case breaks one claim; exactly the check of that claim must FAIL.
@pytest.mark.parametrize("section, run, change, claim", [
    ("4.2", "flow_optimization", {"mean_theoretical_flow": 13 * LPM}, "average demand flow"),
    ("4.2", "flow_optimization", {"mean_system_flow": 16 * LPM}, "system (pump) flow"),
    ("4.2", "flow_optimization", {"energy": 95e3}, "lowers the energy"),
    ("4.2", "flow_optimization", {"mean_position_error": 0.011}, "keeps the endpoint path"),
    # 9.5 vs 11.6 L/min is -18.1 % although (11.6 - 9.5) / (11.6 - 9) = 81 % of the possible
    ("4.2", "pseudo_inverse", {"mean_demand_flow": 11.6 * LPM}, ">= 20 % lower"),
    # (13 - 9.5) / (13 - 5) = 44 % of the possible although -27 %
    ("4.2", "pseudo_inverse", {"lower_bound_flow": 5 * LPM}, "possible flow reduction"),
    ("4.2", "optimal", {"limit_violation": math.radians(0.5)}, "joint limits"),
    ("4.2", "optimal", {"max_velocity_step": 0.06}, "velocity step"),
    ("4.3", "pseudo_inverse", {"peak_system_flow": 15 * LPM}, "pinned at Q_max"),
    ("4.3", "pseudo_inverse", {"saturated_fraction": 0.0}, "pinned at Q_max"),
    ("4.3", "pseudo_inverse_unlimited", {"peak_system_flow": 16 * LPM}, "needs more than Q_max"),
    ("4.3", "pseudo_inverse", {"max_direction_error": math.radians(8.5)}, "leaves the path"),
    # (then no speed is lost, so "won back" cannot be measured either)
    ("4.3", "pseudo_inverse_unlimited", {"mean_endpoint_speed": 0.26},
     "slows the endpoint|won back"),
    ("4.3", "anti_saturation_flow_optimization", {"mean_endpoint_speed": 0.26},
     "faster than anti_saturation"),
    ("4.3", "anti_saturation_flow_optimization", {"mean_position_error": 0.05},
     "smaller position error"),
    ("4.3", "anti_saturation_flow_optimization", {"energy": 81e3}, "less energy"),
    ("4.3", "optimal", {"mean_endpoint_speed": 0.28}, "won back"),
    ("4.3", "optimal", {"mean_position_error": 0.03}, "lower average position error"),
])
def test_breaking_one_direction_fails_exactly_its_check(section: str, run: str,
                                                        change: dict, claim: str) -> None:
    runs = runs_4_2() if section == "4.2" else runs_4_3()
    runs[run] = dataclasses.replace(runs[run], **change)
    fn = section_4_2_checks if section == "4.2" else section_4_3_checks
    failed = [c for c in fn("p", runs) if not c.passed]
    claims = claim.split("|")
    assert failed and all(any(k in c.claim for k in claims) for c in failed), \
        [c.line for c in failed]
    assert all(c.line.startswith("FAIL") for c in failed)


def test_speed_won_back_is_the_share_of_the_lost_speed() -> None:
    r = runs_4_3()
    # (0.300 - 0.267) / (0.308 - 0.267), written out
    assert speed_won_back(r["optimal"], r["anti_saturation"], r["pseudo_inverse_unlimited"]) == \
        pytest.approx(0.033 / 0.041)
    same = dataclasses.replace(r["pseudo_inverse_unlimited"], mean_endpoint_speed=0.267)
    assert math.isnan(speed_won_back(r["optimal"], r["anti_saturation"], same))


def test_flow_reduction_share_is_measured_from_baseline_to_bound() -> None:
    r = runs_4_2()
    # (13 - 9.5) / (13 - 9) L/min
    assert flow_reduction_share(r["optimal"], r["pseudo_inverse"]) == pytest.approx(3.5 / 4.0)


def test_missing_runs_give_fewer_checks_not_errors() -> None:
    only = {"pseudo_inverse": runs_4_3()["pseudo_inverse"]}
    checks = section_4_3_checks("p", only)
    assert [c.claim for c in checks] == ["pseudo_inverse: the pump flow is pinned at Q_max"]


def test_an_unmeasured_lower_bound_gives_no_share_check_rather_than_a_fail() -> None:
    runs = runs_4_2()
    runs["pseudo_inverse"] = dataclasses.replace(runs["pseudo_inverse"],
                                                 lower_bound_flow=math.nan)
    claims = [c.claim for c in section_4_2_checks("p", runs)]
    assert not any("possible flow reduction" in c for c in claims)
    assert any(">= 20 % lower" in c for c in claims)
