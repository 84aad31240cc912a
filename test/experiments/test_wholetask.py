"""Every method against the whole-task optimum (issue 17 item 3, experiments.wholetask).

The shares are recomputed by hand here from independent pieces: the kinematic loop's runs, the
optimum solved directly (its flow re-evaluated with Pinocchio's model, not CasADi), the per-step
bound's LP at every step, and the definitions written out: (Q_PI - Q) / (Q_PI - Q_opt),
(v - v_AS) / (v_unsat - v_AS), (v - v_AS) / (v_opt - v_AS). The path-following loop is checked
on a straight line, where the traversal time of an unlimited pseudo-inverse is L / v, and
against the fastest-traversal optimum, which no method that keeps the cap can beat.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hydroarm_control.experiments import wholetask as wt
from hydroarm_control.kinematic_loop import run_circle
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.model.config import LPM
from hydroarm_control.optimum.problem import (
    OptimumSettings,
    TaskPath,
    fastest_under_cap,
    min_mean_flow,
)
from hydroarm_control.optimum.symbolic import FlowKinematics
from hydroarm_control.resolution import ResolutionParams
from hydroarm_control.resolution.optimal import flow_lower_bound

METHODS = ("pseudo_inverse", "anti_saturation", "flow_optimization", "optimal")


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel.from_config()


def tiny_task(arm: ArmModel) -> wt.Task:
    """Half a second of the 4.2 circle's approach (50 steps, 1.5-2 s, where the 4.3 supply
    binds), Section 4.3's supply under saturation."""
    return wt.Task("tiny", "50 steps of the 4.2 circle", None, None, (1.5, 2.0), None,
                   (17.0 * LPM, 15.0 * LPM))


@pytest.fixture(scope="module")
def tiny(arm: ArmModel, tmp_path_factory: pytest.TempPathFactory) -> tuple[wt.TaskResult, str]:
    cache = tmp_path_factory.mktemp("optimum-cache")
    return wt.evaluate_task(tiny_task(arm), methods_=METHODS, cache_dir=cache, base=arm), \
        str(cache)


def test_flow_shares_on_a_tiny_task_equal_a_hand_computation(arm, tiny) -> None:
    result, _ = tiny
    dt = arm.config.planner.control_period
    w0, w1 = 150, 200
    runs = {m: run_circle(arm, m, duration=(w1 + 1) * dt) for m in METHODS}
    pi = runs["pseudo_inverse"]
    path = TaskPath(positions=pi.position[w0:w1 + 1], dt=dt, q_guess=pi.q[w0:w1 + 1])
    kin = FlowKinematics.of(arm)
    settings = OptimumSettings(q_leak=arm.config.hydraulics.q_leak)
    solves = [min_mean_flow(kin, dataclasses.replace(path, q_guess=runs[m].q[w0:w1 + 1]),
                            settings) for m in ("pseudo_inverse", "optimal")]
    best = min(solves, key=lambda o: o.mean_flow)
    # The optimum's own flow, from its joints by Pinocchio and the cylinder model (eq 19).
    qdot = np.diff(best.q, axis=0) / dt
    own = np.mean([arm.joint_flows(best.q[k], qdot[k]).sum() for k in range(w1 - w0)]) \
        + arm.config.hydraulics.q_leak
    assert own == pytest.approx(result.optimum_flow, rel=1e-6)
    assert best.path_error < 1e-6
    q_pi = float(np.mean(pi.demand_flow[w0:w1]))
    assert result.q_pi == pytest.approx(q_pi, rel=1e-12)
    params = ResolutionParams.from_config(arm.config)
    bound = float(np.mean([flow_lower_bound(arm, pi.q[k], arm.position_jacobian(pi.q[k])
                                            @ pi.qdot[k], params) for k in range(w0, w1)]))
    assert result.per_step_bound == pytest.approx(bound, rel=1e-9)
    assert result.optimum_flow < bound < q_pi  # on 50 steps the whole task already gains
    for m in METHODS:
        q_m = float(np.mean(runs[m].demand_flow[w0:w1]))
        row = result.row(m)
        assert row.whole_task_share == pytest.approx((q_pi - q_m) / (q_pi - own), abs=1e-6)
        assert row.per_step_share == pytest.approx((q_pi - q_m) / (q_pi - bound), abs=1e-9)
    # By definition of the cut: the pseudo-inverse is 0; without saturation eq 20's k_n is 1,
    # so anti_saturation is the pseudo-inverse exactly.
    assert result.row("pseudo_inverse").whole_task_share == 0.0
    assert result.row("anti_saturation").whole_task_share == 0.0
    # A trajectory with the optimum's flow has 100 % of the whole-task cut.
    assert (q_pi - own) / (q_pi - result.optimum_flow) == pytest.approx(1.0, abs=1e-6)


def test_speed_won_back_on_a_tiny_task_equals_its_definition(arm, tiny) -> None:
    result, _ = tiny
    dt = arm.config.planner.control_period
    sat = ArmModel(arm.config.with_hydraulics(q_max=17.0 * LPM, q_f=15.0 * LPM))
    w0, w1 = 150, 200
    free_pi = run_circle(arm, "pseudo_inverse", duration=(w1 + 1) * dt)
    v = {m: float(np.mean(run_circle(sat, m, duration=(w1 + 1) * dt).endpoint_speed[w0:w1]))
         for m in ("anti_saturation", "optimal")}
    v_unsat = float(np.mean(free_pi.endpoint_speed[w0:w1]))
    assert result.v_unsaturated == pytest.approx(v_unsat, rel=1e-12)
    assert v["anti_saturation"] < v_unsat  # the approach saturates the 4.3 supply
    row = result.row("optimal")
    assert row.apf_won_back == pytest.approx(
        (v["optimal"] - v["anti_saturation"]) / (v_unsat - v["anti_saturation"]), abs=1e-9)
    assert result.row("anti_saturation").apf_won_back == 0.0
    assert result.row("anti_saturation").traverse_share == 0.0
    # The pseudo-inverse ignores Q_f: no saturation figure, its peak above Q_max instead.
    pi = result.row("pseudo_inverse")
    assert math.isnan(pi.apf_won_back) and pi.apf_over_cap > wt.OVER_CAP_SHARE
    assert pi.apf_peak_flow > 17.0 * LPM


def test_the_optimum_is_cached_and_reused(arm, tiny) -> None:
    result, cache = tiny
    assert result.optimum_solves["min_mean_flow"] > 0.0  # solved the first time
    again = wt.evaluate_task(tiny_task(arm), methods_=METHODS, cache_dir=Path(cache), base=arm)
    assert again.optimum_solves == {"min_mean_flow": 0.0, "fastest_under_cap": 0.0}
    assert again.optimum_flow == result.optimum_flow
    assert again.optimum_time == result.optimum_time
    # Another set of start trajectories is another problem: solved anew.
    other = wt.evaluate_task(tiny_task(arm), methods_=("pseudo_inverse", "anti_saturation"),
                             cache_dir=Path(cache), base=arm)
    assert other.optimum_solves["min_mean_flow"] > 0.0
    assert other.optimum_solves["fastest_under_cap"] == 0.0  # the same path, one start


def line(arm: ArmModel, length: float, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """A straight path from the start pose's endpoint, along +y, and its start joints."""
    q0 = np.asarray(arm.config.planner.start_joints, dtype=float)
    x0 = arm.tool_position(q0)
    s = np.linspace(0.0, length, samples)
    return x0 + s[:, None] * np.array([0.0, 1.0, 0.0]), q0


def test_traverse_with_an_unlimited_pseudo_inverse_takes_length_over_speed(arm) -> None:
    path, q0 = line(arm, 0.12, 61)
    speed = 0.3
    tr = wt.traverse(arm, "pseudo_inverse", path, q0, speed=speed, time_limit=5.0)
    dt = arm.config.planner.control_period
    assert tr.length == pytest.approx(0.12, rel=1e-12)
    assert abs(tr.time - 0.12 / speed) <= 2 * dt
    assert tr.max_deviation < 1e-3


def test_no_method_traverses_faster_than_the_fastest_optimum_under_its_own_peak(arm) -> None:
    """fastest_under_cap(Q) bounds every trajectory along the path whose demand stays <= Q at
    every step, so a method's traversal is no faster than the optimum under its own peak
    demand. anti_saturation keeps eq 23's budget exactly (joint flows <= Q_f: demand Q_f +
    Q_l); `optimal` may pass it where its acceleration box forbids slowing enough."""
    path, q0 = line(arm, 0.15, 76)
    q_f = 4.0 * LPM
    sat = ArmModel(arm.config.with_hydraulics(q_max=q_f * 1.25, q_f=q_f))
    kin = FlowKinematics.of(sat)
    settings = OptimumSettings(q_leak=sat.config.hydraulics.q_leak, closure_tolerance=0.0)
    guess = np.array([q0 + np.linalg.pinv(sat.position_jacobian(q0)) @ (p - path[0])
                      for p in path])
    task = TaskPath(positions=path, dt=sat.config.planner.control_period, q_guess=guess)
    leak = sat.config.hydraulics.q_leak
    for method in ("optimal", "anti_saturation"):
        tr = wt.traverse(sat, method, path, q0, speed=1.0, time_limit=20.0)
        assert math.isfinite(tr.time)
        fast = fastest_under_cap(kin, task, tr.peak_flow * 1.0001, settings)
        assert tr.speed <= tr.length / fast.total_time * 1.001, method
        assert tr.speed > 0.1 * tr.length / fast.total_time  # and it does move
    aso = wt.traverse(sat, "anti_saturation", path, q0, speed=1.0, time_limit=20.0)
    assert aso.peak_flow <= (q_f + leak) * 1.0001 and aso.over_cap == 0.0


def test_the_report_section_and_json_carry_every_method(arm, tiny) -> None:
    result, _ = tiny
    text = wt.study_section([result], "cmd", 1.0)
    for m in METHODS:
        assert m in text
    share = result.row("optimal").whole_task_share
    assert f"{100 * share:.1f} %" in text
    data = json.loads(json.dumps(wt.study_json([result])))
    rows = {r["method"]: r for r in data["tasks"][0]["methods"]}
    assert set(rows) == set(METHODS)
    assert rows["optimal"]["whole_task_share"] == share
    assert rows["pseudo_inverse"]["apf_won_back"] is None  # NaN -> null
    assert data["tasks"][0]["optimum_flow"] == result.optimum_flow


def test_traverse_goes_round_every_lap_of_a_path_that_passes_a_place_twice(arm) -> None:
    """Two laps of a small circle: the endpoint is at the same place on both laps, so the
    projection must not take the second lap's point for the first's (the time would halve)."""
    q0 = np.asarray(arm.config.planner.start_joints, dtype=float)
    x0 = arm.tool_position(q0)
    a = np.linspace(0.0, 4.0 * math.pi, 401)
    r = 0.04
    path = x0 + r * np.column_stack([np.zeros_like(a), np.sin(a), 1.0 - np.cos(a)])
    tr = wt.traverse(arm, "pseudo_inverse", path, q0, speed=0.25, time_limit=10.0)
    dt = arm.config.planner.control_period
    assert tr.length == pytest.approx(2 * 2 * math.pi * r, rel=1e-3)
    assert abs(tr.time - tr.length / 0.25) <= 3 * dt
    assert tr.max_deviation < 2e-3
