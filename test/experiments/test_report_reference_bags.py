"""The report generator on the reference runs in bags/reference/ (recorded, not synthetic).

Each figure the report states for a run is checked against the same quantity computed here from
the bag's arrays (eq 38 at the 12 MPa setting, eq 18 from the setpoints, time-weighted means).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from hydroarm_control.bags.analysis import load_run
from hydroarm_control.experiments.analysis import run_metrics
from hydroarm_control.experiments.checks import protocol_checks
from hydroarm_control.experiments.protocol import load_protocols
from hydroarm_control.experiments.report import JobReport, ProtocolReport, render
from hydroarm_control.experiments.tables import compare_table_text

REFERENCE = Path(__file__).resolve().parents[2] / "bags" / "reference"
LPM = 1e-3 / 60.0
BAGS = {  # bag -> (protocol, run)
    "nosat_pseudo_inverse": ("section_4_2", "pseudo_inverse"),
    "nosat_flow_optimization": ("section_4_2", "flow_optimization"),
    "sat_pseudo_inverse": ("section_4_3", "pseudo_inverse"),
    "sat_anti_saturation": ("section_4_3", "anti_saturation"),
    "sat_anti_saturation_flow_optimization": ("section_4_3", "anti_saturation_flow_optimization"),
}


@pytest.fixture(scope="module")
def reference_job(arm):
    protocols = {}
    data = {bag: load_run(REFERENCE / bag, arm) for bag in BAGS}
    window = tuple(data["nosat_pseudo_inverse"].run_info["window"])  # the bags' own window
    for p in load_protocols():
        runs = tuple(p.run(r) for b, (proto, r) in BAGS.items() if proto == p.name)
        protocols[p.name] = dataclasses.replace(
            p, runs=runs, algorithm_start=window[0], algorithm_end=window[1],
            sim_end=window[1], analysis_window=window,
            path_window=(window[0] + 0.5 * (window[1] - window[0]), window[1] - 0.5))
    ref = data["nosat_pseudo_inverse"]
    metrics: dict[str, dict] = {}
    analyses: dict[str, dict] = {}
    for bag, (proto, run) in BAGS.items():
        p = protocols[proto]
        m, a = run_metrics(data[bag], ref, p, p.run(run), arm, bound=False)
        metrics.setdefault(proto, {})[run] = m
        analyses.setdefault(proto, {})[run] = a
    reports = []
    for name, p in protocols.items():
        checks = protocol_checks(p.name, p.claims, metrics[name])
        table = compare_table_text(p, metrics[name], analyses[name])
        reports.append(ProtocolReport(p, metrics[name], tuple(checks), table))
    job = JobReport(protocols=tuple(reports), command="test", quick=False, wall_time=1.0,
                    run_wall_times={}, assumptions=())
    return {"data": data, "protocols": protocols, "metrics": metrics, "job": job,
            "text": render(job), "window": window}


def _mean(t: np.ndarray, y: np.ndarray) -> float:
    return float(np.trapezoid(y, t) / (t[-1] - t[0]))


def test_energy_and_flows_in_the_report_are_the_bags_own(reference_job, arm) -> None:
    lo, hi = reference_job["window"]
    for bag, (proto, run) in BAGS.items():
        d = reference_job["data"][bag]
        m = reference_job["metrics"][proto][run]
        sel = (d.t_hps >= lo - 1e-9) & (d.t_hps <= hi + 1e-9)
        t, q = d.t_hps[sel], d.pump_flow[sel]
        energy = 12e6 * float(np.trapezoid(q, t))  # eq 38 at the 12 MPa setting
        assert m.energy == pytest.approx(energy, rel=1e-6)
        assert m.mean_system_flow == pytest.approx(_mean(t, q), rel=1e-6)
        sp = (d.t_setpoint >= lo - 1e-9) & (d.t_setpoint <= hi + 1e-9)
        eq18 = arm.cylinders.joint_flows(d.q_setpoint[sp], d.qdot_setpoint[sp]).sum(axis=1)
        assert m.mean_theoretical_flow == pytest.approx(_mean(d.t_setpoint[sp], eq18), rel=1e-6)
        # ... and the report prints them in the paper's units
        row = next(line for line in reference_job["text"].splitlines()
                   if line.startswith("| energy E_c (eq 38) | kJ |")
                   and f"{energy / 1e3:.3f}" in line)
        assert row


def test_the_report_on_reference_bags_has_every_section_and_check(reference_job) -> None:
    text = reference_job["text"]
    for title in ("## Section 4.2", "## Section 4.3", "## Beyond the paper",
                  "## Where the magnitudes differ", "## Parameters the paper does not give"):
        assert title in text
    for pr in reference_job["job"].protocols:
        assert pr.checks
        for c in pr.checks:
            assert (c.claim in text and c.detail in text) if c.group == "paper" \
                else c.line in text
        # the compare table carries the paper's column
        assert "paper" in pr.compare_table.splitlines()[1]
    assert "pseudo_inverse 15.687; flow_optimization 14.197" in text
    # the paper's 267.48 mm/s beside our anti_saturation speed, with the difference
    m = reference_job["metrics"]["section_4_3"]["anti_saturation"]
    ours = m.mean_endpoint_speed * 1e3
    row = next(line for line in text.splitlines()
               if line.startswith("| anti_saturation | average endpoint speed"))
    assert f"| {ours:.2f} | 267.48 | mm/s | {100 * (ours - 267.48) / 267.48:+.2f} % |" in row


def test_the_saturated_reference_runs_show_the_papers_directions(reference_job) -> None:
    """The offline reference runs (plant + PID + resolution in one process) are physics too:
    the Section 4.3 directions hold on them."""
    m = reference_job["metrics"]["section_4_3"]
    pi, aso = m["pseudo_inverse"], m["anti_saturation"]
    asfo = m["anti_saturation_flow_optimization"]
    assert pi.peak_system_flow >= 0.95 * 17 * LPM
    assert asfo.mean_endpoint_speed > aso.mean_endpoint_speed
    assert asfo.mean_position_error < aso.mean_position_error
    assert pi.max_direction_error > max(aso.max_direction_error, asfo.max_direction_error)
    assert math.isfinite(pi.max_direction_error)
    checks = [c for pr in reference_job["job"].protocols for c in pr.checks]
    # every claim whose runs are among the reference bags (no ablation runs there) is checked
    present = {(proto, run) for proto, run in BAGS.values()}
    expected = sum(1 for p in reference_job["protocols"].values() for c in p.claims
                   if (p.name, c.run) in present
                   and (not c.against or (p.name, c.against) in present)
                   and c.metric != "bound_share_own")  # needs the bound (bound=False here)
    assert len([c for c in checks if c.group != "sanity"]) >= expected
    # On these bags the max position error falls by 9.2 %, the right direction but short of
    # half the paper's 20.58 %: that claim FAILs, the others PASS.
    failed = [c for c in checks if not c.passed]
    assert [c.claim for c in failed] == [
        "anti_saturation_flow_optimization has a smaller maximum position error than "
        "anti_saturation"], [c.line for c in failed]
    assert 0.0 < failed[0].effect < 10.29
