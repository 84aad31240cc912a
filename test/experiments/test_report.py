"""report.md states ours beside the paper's figures, every check, and the assumed parameters."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import yaml

from hydroarm_control.experiments.assumptions import assumptions, yaml_comment
from hydroarm_control.experiments.checks import protocol_checks
from hydroarm_control.experiments.protocol import load_protocols
from hydroarm_control.experiments.report import JobReport, ProtocolReport, render
from test.experiments.test_checks import LPM, runs_4_2, runs_4_3


def _job() -> JobReport:
    protocols = {p.name: p for p in load_protocols()}
    r42 = {k: dataclasses.replace(v, protocol="section_4_2") for k, v in runs_4_2().items()}
    # Issue 17's whole-task optimum along the pseudo-inverse run: 8 L/min, optimal's share
    # (13 - 9.5) / (13 - 8) = 70 % as analysis.run_metrics gives it
    r42["optimal"] = dataclasses.replace(r42["optimal"], whole_task_optimum_flow=8.0 * LPM,
                                         whole_task_share=0.7)
    r43 = {k: dataclasses.replace(v, protocol="section_4_3") for k, v in runs_4_3().items()}
    r43["anti_saturation"] = dataclasses.replace(r43["anti_saturation"],
                                                 mean_endpoint_speed=0.26748)
    return JobReport(
        protocols=(
            ProtocolReport(protocols["section_4_2"], r42,
                           tuple(protocol_checks("section_4_2",
                                                 protocols["section_4_2"].claims, r42)),
                           compare_table="run  avg flow\npi   15.7", figures=("figures/a.png",)),
            ProtocolReport(protocols["section_4_3"], r43,
                           tuple(protocol_checks("section_4_3",
                                                 protocols["section_4_3"].claims, r43))),
        ),
        command="hydroarm-experiments", quick=False, wall_time=200.0,
        run_wall_times={"section_4_2/pseudo_inverse": 25.0}, assumptions=tuple(assumptions()),
        pid_assumed=("joint1",))


def test_the_report_puts_our_figures_beside_the_papers() -> None:
    text = render(_job())
    # anti_saturation's speed: ours 267.48 mm/s exactly the paper's -> +0.00 %
    row = next(line for line in text.splitlines()
               if line.startswith("| anti_saturation | average endpoint speed"))
    assert "| 267.48 | 267.48 | mm/s | +0.00 % |" in row
    # flow_optimization's energy: ours 85 kJ against the paper's 85.182 kJ
    row = next(line for line in text.splitlines()
               if line.startswith("| flow_optimization | energy E_c (eq 38)"))
    assert f"{100 * (85.0 - 85.182) / 85.182:+.2f} %" in row


def test_the_report_states_every_check_as_a_pass_or_fail_line() -> None:
    job = _job()
    text = render(job)
    checks = [c for pr in job.protocols for c in pr.checks]
    assert checks
    for c in checks:  # paper claims in a table row, the others as lines
        assert (f"| {'PASS' if c.passed else 'FAIL'} | {c.claim} | {c.detail} |" in text
                if c.group == "paper" else c.line in text), c.line
    n_paper = sum(c.group == "paper" for c in checks)
    assert n_paper >= 8
    assert f"by the stated margin: {n_paper}/{n_paper} PASS" in text


def test_a_failed_direction_shows_as_fail_and_in_the_headline() -> None:
    job = _job()
    pr = job.protocols[1]
    runs = dict(pr.metrics)
    runs["anti_saturation_flow_optimization"] = dataclasses.replace(
        runs["anti_saturation_flow_optimization"], mean_endpoint_speed=0.2)
    bad = dataclasses.replace(pr, metrics=runs, checks=tuple(
        protocol_checks("section_4_3", pr.protocol.claims, runs)))
    text = render(dataclasses.replace(job, protocols=(job.protocols[0], bad)))
    assert "| FAIL | anti_saturation_flow_optimization is faster than anti_saturation |" in text
    # the headline counts it: 0.2 m/s is slower than anti_saturation and than k = 0, so those
    # two claims fail, and the speed won back goal of optimal is unaffected
    n_paper = sum(c.group == "paper" for p in (job.protocols[0], bad) for c in p.checks)
    headline = text.split("\n\n")[2]
    assert f"by the stated margin: {n_paper - 2}/{n_paper} PASS" in headline


def test_percent_changes_are_ours_and_the_papers_with_the_direction_compared() -> None:
    text = render(_job())
    row = next(line for line in text.splitlines()
               if line.startswith("| flow_optimization vs pseudo_inverse | average system flow"))
    # 15.7 -> 14.2 L/min
    # the paper's 15.687 -> 14.197 L/min, written out: -9.50 % (its text says 9.85 %, the energy's)
    paper = f"{100 * (14.197 - 15.687) / 15.687:+.2f} %"
    assert paper == "-9.50 %"
    assert f"{100 * (14.2 - 15.7) / 15.7:+.2f} %" in row and paper in row and "same" in row


def test_magnitudes_far_from_the_paper_are_listed_with_their_cause() -> None:
    job = _job()
    pr = job.protocols[1]
    runs = dict(pr.metrics)
    runs["pseudo_inverse"] = dataclasses.replace(runs["pseudo_inverse"],
                                                 max_position_error=0.030)
    text = render(dataclasses.replace(job, protocols=(job.protocols[0],
                                                      dataclasses.replace(pr, metrics=runs))))
    section = text.split("## Where the magnitudes differ")[1].split("\n## ")[0]
    # 30 mm vs the paper's 91.61 mm
    assert f"section_4_3/pseudo_inverse max position error: 30.00 vs 91.61 mm " \
           f"({100 * (30 - 91.61) / 91.61:+.2f} %)" in section
    assert "**path.**" in section


def test_the_assumed_parameters_are_read_from_the_config_files() -> None:
    found = {a.key: a for a in assumptions()}
    cfg = yaml.safe_load((Path(__file__).resolve().parents[2] / "config" /
                          "hydroarm.yaml").read_text())
    for key in ("planner.k_v", "resolution.k", "resolution.k_m", "hydraulics.q_leak_lpm",
                "dynamics_assumed.link_masses_kg"):
        node = cfg
        for part in key.split("."):
            node = node[part]
        assert found[key].value == node
        assert found[key].reason
    text = render(_job())
    assert "`hydroarm.yaml` `planner.k_v`" in text


def test_yaml_comments_are_found_for_trailing_block_and_sibling_positions() -> None:
    text = ("a:\n  # block about b\n  b: 1\n  c: 2  # trailing c\n  d: 3\n"
            "e:\n  f: 'x # not a comment'\n")
    assert yaml_comment(text, "a.b") == "block about b"
    assert yaml_comment(text, "a.c") == "trailing c"
    assert yaml_comment(text, "a.d") == "block about b"  # shared with its siblings above
    assert yaml_comment(text, "e.f") == ""
    assert yaml_comment(text, "a.zz") == ""


def test_the_optimal_section_reports_share_speed_won_back_limits_and_smoothness() -> None:
    text = render(_job())
    section = text.split("## Beyond the paper")[1].split("\n## ")[0]
    # 4.2 optimal: the whole-task figure first, then along the pseudo-inverse run: (13 - 9.5) /
    # (13 - 10) = 116.7 % of the per-step cut; on its own states (13 - 9.5) / (13 - 9) = 87.5 %
    assert ("| section_4_2 | optimal | 9.500 | 8.000 | 70.0 % | 10.000 | 116.7 % | 13.000 | "
            "9.000 | 87.5 % |") in section
    assert "| section_4_2 | flow_optimization | " in section  # no optimum given: n/a, not 0
    assert "share of the whole-task achievable cut" in section
    # 4.3 optimal: (0.300 - 0.26748) / (0.308 - 0.26748)
    won = 100 * (0.300 - 0.26748) / (0.308 - 0.26748)
    assert f"| section_4_3 | optimal | 300.00 | {won:.1f} % |" in section
    assert "largest velocity step" in section and "max excursion past a limit" in section
    assert math.isclose(LPM, 1e-3 / 60)


def test_the_tuning_record_replaces_the_none_tuned_claim() -> None:
    text = render(_job())
    assert "none was tuned" not in text and "No parameter was tuned" not in text
    record = text.split("## Tuning record")[1].split("\n## ")[0]
    for key in ("`resolution.k`", "`optimal.smoothness_weight_s2_rad2`",
                "`valves.rated_flow_lpm`", "motion_filter_s`", "path_window_s`", "`planner.k_v`"):
        assert key in record, key
    # the optimal method's settings are in the parameter table
    params = text.split("## Parameters the paper does not give")[1]
    assert "`hydroarm.yaml` `optimal.smoothness_weight_s2_rad2`" in params
    assert "`hydroarm.yaml` `optimal.scale_weight`" in params
    # and the report says which pseudo-inverse the Figure 14 errors are measured against
    assert "Which pseudo-inverse." in text
