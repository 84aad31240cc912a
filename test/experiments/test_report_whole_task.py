"""The node-graph report's share of the whole-task cut (issue 17), on the recorded reference
runs in bags/reference/: the registry's `whole_task_share` through `run_metrics`, recomputed
here from the bags' arrays and an optimum solved directly."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hydroarm_control.bags.analysis import load_run
from hydroarm_control.experiments.analysis import protocol_whole_task, run_metrics
from hydroarm_control.experiments.protocol import load_protocol
from hydroarm_control.experiments.report import JobReport, ProtocolReport, render
from hydroarm_control.optimum.problem import OptimumSettings, TaskPath, min_mean_flow
from hydroarm_control.optimum.symbolic import FlowKinematics

REFERENCE = Path(__file__).resolve().parents[2] / "bags" / "reference"
WINDOW = (3.0, 6.0)  # [s] of the reference bags (their run_info window is 2-12 s)


@pytest.fixture(scope="module")
def job(arm):
    data = {r: load_run(REFERENCE / f"nosat_{r}", arm)
            for r in ("pseudo_inverse", "flow_optimization")}
    p = load_protocol("section_4_2")
    p = dataclasses.replace(p, runs=tuple(p.run(r) for r in data), algorithm_start=WINDOW[0],
                            algorithm_end=WINDOW[1], sim_end=WINDOW[1], analysis_window=WINDOW,
                            path_window=WINDOW)
    whole = protocol_whole_task(p, {(p.name, r): d for r, d in data.items()}, arm)
    metrics = {r: run_metrics(d, data["pseudo_inverse"], p, p.run(r), arm, bound=False,
                              whole_task=whole)[0] for r, d in data.items()}
    return {"data": data, "protocol": p, "whole": whole, "metrics": metrics}


def _mean(t: np.ndarray, y: np.ndarray) -> float:
    sel = (t >= WINDOW[0] - 1e-9) & (t <= WINDOW[1] + 1e-9)
    return float(np.trapezoid(y[sel], t[sel]) / (t[sel][-1] - t[sel][0]))


def test_the_whole_task_share_is_the_bags_own_against_a_direct_solve(job, arm) -> None:
    ref = job["data"]["pseudo_inverse"]
    t, first = np.unique(ref.t_state, return_index=True)
    sel = (t >= WINDOW[0] - 1e-9) & (t <= WINDOW[1] + 1e-9)
    path = TaskPath(positions=ref.endpoint[first][sel], dt=0.01, q_guess=ref.q[first][sel])
    direct = min_mean_flow(FlowKinematics.of(arm), path,
                           OptimumSettings(q_leak=arm.config.hydraulics.q_leak,
                                           closure_tolerance=0.0))
    best, why = job["whole"]
    assert why == "" and best == pytest.approx(direct.mean_flow, rel=1e-6)
    q_pi = _mean(ref.t_flow, ref.demand_after)
    fo = job["data"]["flow_optimization"]
    q_fo = _mean(fo.t_flow, fo.demand_after)
    m = job["metrics"]
    assert best < q_fo < q_pi
    assert m["flow_optimization"].whole_task_share == pytest.approx(
        (q_pi - q_fo) / (q_pi - direct.mean_flow), rel=1e-5)
    assert m["pseudo_inverse"].whole_task_share == 0.0  # the reference itself: no cut
    assert m["flow_optimization"].whole_task_optimum_flow == best


def test_the_report_gives_the_whole_task_share_beside_the_per_step_one(job) -> None:
    p = job["protocol"]
    report = JobReport(protocols=(ProtocolReport(p, job["metrics"], ()),), command="test",
                       quick=False, wall_time=1.0, run_wall_times={}, assumptions=())
    text = render(report)
    share = job["metrics"]["flow_optimization"].whole_task_share
    row = next(line for line in text.splitlines()
               if line.startswith(f"| {p.name} | flow_optimization |"))
    assert f"| {100 * share:.1f} % |" in row
    assert "share (whole task)" in text and "per-step share (PI run)" in text


def test_the_protocols_optimum_is_read_back_from_the_cache(job, arm, tmp_path) -> None:
    from hydroarm_control.optimum.cache import OptimumCache

    p = job["protocol"]
    data = {(p.name, r): d for r, d in job["data"].items()}
    cache = OptimumCache(tmp_path)
    first = protocol_whole_task(p, data, arm, cache)
    assert first == job["whole"] and len(list(tmp_path.iterdir())) == 1
    # A poisoned entry is what comes back: the solve is not repeated.
    entry = next(tmp_path.iterdir())
    entry.write_text('{"value": 1.0, "note": ""}', encoding="utf-8")
    assert protocol_whole_task(p, data, arm, cache) == (1.0, "")
    # Other recorded joints are another key.
    other = {k: (dataclasses.replace(d, q=d.q + 1e-6) if k[1] == "pseudo_inverse" else d)
             for k, d in data.items()}
    assert protocol_whole_task(p, other, arm, OptimumCache(tmp_path)) != (1.0, "")
