"""The held-out suite and the sensitivity study: their rules written out, and one short run of
the in-process runner measured by the suite's own code against the result's arrays."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydroarm_control.experiments.checks import Check
from hydroarm_control.experiments.inprocess import InProcessRun
from hydroarm_control.experiments.pool import PoolRun, result_data, run_many
from hydroarm_control.experiments.study import (
    FACTORS,
    Plant,
    PlantResult,
    load_study,
    study_section,
)
from hydroarm_control.experiments.suite import TaskResult, saturated_supply
from hydroarm_control.experiments.tasks import CirclePath, load_suite
from hydroarm_control.model.config import load_config
from hydroarm_sim.config import load_sim_config
from test.experiments.test_checks import LPM, metrics


def test_the_saturated_supply_is_as_severe_as_the_papers() -> None:
    suite = load_suite()
    q_max, q_f = saturated_supply(suite, 20.0 * LPM)
    # the paper: Q_max 17 against an unsaturated peak of 23.5 L/min, Q_f 15
    assert q_max == pytest.approx(20.0 * 17.0 / 23.5 * LPM, rel=1e-3)
    assert q_f == pytest.approx(q_max * 15.0 / 17.0, rel=1e-3)


def _task_result(**changes: object) -> TaskResult:
    task = load_suite().tasks[0]
    m = {("free", "pseudo_inverse"): metrics("pi", mean_demand_flow=12 * LPM,
                                             mean_endpoint_speed=0.30),
         ("free", "flow_optimization"): metrics("fo", mean_demand_flow=10 * LPM),
         ("free", "optimal"): metrics("opt", mean_demand_flow=8 * LPM),
         ("saturated", "anti_saturation"): metrics("as", mean_endpoint_speed=0.26),
         ("saturated", "anti_saturation_flow_optimization"): metrics(
             "asfo", mean_endpoint_speed=0.28),
         ("saturated", "optimal"): metrics("opt", mean_endpoint_speed=0.295)}
    err = {k: (0.01, 0.005, 0.01, 0.02) for k in m}
    err[("saturated", "anti_saturation")] = (0.02, 0.010, 0.01, 0.02)
    r = TaskResult(task, m, err, {"optimal": 0.9, "flow_optimization": 0.5}, 15 * LPM)
    return dataclasses.replace(r, **changes)


def test_task_goals_pass_and_each_fails_when_its_figure_is_broken() -> None:
    r = _task_result()
    assert all(ok for _, ok, _ in r.goals()), r.goals()
    # (0.295 - 0.26) / (0.30 - 0.26) = 87.5 % won back
    assert r.won_back("optimal") == pytest.approx(0.035 / 0.04)
    worse = dict(r.metrics)
    worse[("free", "optimal")] = metrics("opt", mean_demand_flow=10.5 * LPM)
    failed = [g for g, ok, _ in dataclasses.replace(r, metrics=worse).goals() if not ok]
    assert failed == ["optimal: no more demand flow than flow_optimization"]
    failed = [g for g, ok, _ in _task_result(share_own={"optimal": 0.79}).goals() if not ok]
    assert failed == ["optimal: >= 80 % of the achievable cut on its own states"]


def test_speed_won_back_is_only_asked_where_saturation_costs_speed() -> None:
    r = _task_result()
    m = dict(r.metrics)
    m[("saturated", "anti_saturation")] = metrics("as", mean_endpoint_speed=0.299)
    r = dataclasses.replace(r, metrics=m)
    assert not r.saturation_costs_speed
    assert not any("won back" in g for g, _, _ in r.goals())


def test_a_plant_scales_exactly_its_own_values_and_turns_noise_on() -> None:
    sim0, cfg0 = load_sim_config(), load_config()
    plant = Plant("p", {"valve_sizes": 1.2, "link_masses": 0.8}, seed=7)
    sim, cfg = plant.configs(sim0, cfg0, {"position_deg": 0.01, "flow_lpm": 0.1})
    np.testing.assert_allclose(sim.valves.flow_coefficient,
                               np.array(sim0.valves.flow_coefficient) * 1.2, rtol=1e-15)
    np.testing.assert_allclose(cfg.dynamics.link_masses,
                               np.array(cfg0.dynamics.link_masses) * 0.8, rtol=1e-15)
    assert sim.friction == sim0.friction and sim.fluid == sim0.fluid
    assert sim.sensors.seed == 7
    assert sim.sensors.noise_position == pytest.approx(math.radians(0.01))
    assert sim.sensors.noise_flow == pytest.approx(0.1 * LPM)
    # every factor the study names changes something
    for name, scale in FACTORS.items():
        s, c = scale(sim0, cfg0, 1.2)
        assert (s, c) != (sim0, cfg0), name


def test_the_shipped_study_has_at_least_twenty_plants_within_its_step() -> None:
    study = load_study()
    assert len(study.plants) >= 20
    for p in study.plants:
        assert all(abs(f - 1.0) <= study.step + 1e-12 for f in p.factors.values())
    assert len({p.seed for p in study.plants}) == len(study.plants)


def test_the_study_counts_how_often_each_claim_holds() -> None:
    def c(ok: bool, effect: float) -> Check:
        return Check("section_4_2", "claim A", ok, "", "", "paper", effect, ">= 5 %")
    results = [PlantResult(Plant("a", {}, 1), (c(True, 8.0),), {}),
               PlantResult(Plant("b", {}, 2), (c(False, 3.0),), {})]
    text = study_section(load_study(), results, "cmd", 1.0)
    row = next(line for line in text.splitlines() if "claim A" in line)
    assert "| 1/2 | >= 5 % | +3.00 / +5.50 / +8.00 | b |" in row


def test_a_short_inprocess_run_measured_by_the_suite_matches_its_arrays(arm) -> None:
    """result_data + run_metrics (what the suite reports) against the runner's own arrays."""
    from hydroarm_control.experiments.analysis import run_metrics
    from hydroarm_control.experiments.protocol import RunSpec, load_protocol
    from hydroarm_control.experiments.suite import task_protocol

    suite = load_suite()
    task = dataclasses.replace(suite.tasks[0], duration=2.0, settle=0.5,
                               path=CirclePath((0.0, 1.4, 1.4), 0.25, 2.5))
    items = [PoolRun(("t", "fo"), InProcessRun(
        duration_s=suite.target_start + task.duration, method="flow_optimization",
        q_max_lpm=26.5, q_f_lpm=25.0, start_joints=task.start_joints,
        target=task.path.point, target_start_s=suite.target_start), "flow_optimization")]
    res = run_many(items, jobs=1, progress=False)[("t", "fo")]
    data = result_data(res, "t", "flow_optimization", q_max=26.5 * LPM, q_f=25 * LPM,
                       supply_pressure=12e6)
    p = task_protocol(load_protocol("section_4_2"), suite, task)
    m, _ = run_metrics(data, None, p, RunSpec("fo", "flow_optimization"), arm, bound=False)
    lo, hi = p.analysis_window
    sel = (res.t >= lo - 1e-9) & (res.t <= hi + 1e-9)
    t, q = res.t[sel], res.pump_flow[sel]
    assert m.mean_system_flow == pytest.approx(float(np.trapezoid(q, t) / (t[-1] - t[0])),
                                               rel=1e-9)
    assert m.energy == pytest.approx(12e6 * float(np.trapezoid(q, t)), rel=1e-9)
    d = res.demand_flow_after[sel]
    assert m.mean_demand_flow == pytest.approx(float(np.trapezoid(d, t) / (t[-1] - t[0])),
                                               rel=1e-9)
