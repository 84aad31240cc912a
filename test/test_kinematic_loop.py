"""The Section 4.2 circle task as a kinematic loop (eqs 36-37) and the `hydroarm-circle` CLI."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from hydroarm_control.kinematic_loop import command, run_circle
from hydroarm_control.resolution import ResolutionParams, UnknownMethodError, methods
from test.ros_env import fresh_domain_environment

LPM = 1e-3 / 60.0


@pytest.fixture(scope="module")
def runs(arm):
    return {m: run_circle(arm, m) for m in ("pseudo_inverse", "flow_optimization",
                                            "anti_saturation_flow_optimization")}


@pytest.fixture(scope="module")
def saturated_runs(arm):
    """Section 4.3: Q_max 17 L/min, Q_f 15 L/min."""
    cfg = arm.config.with_hydraulics(q_max=17 * LPM, q_f=15 * LPM)
    return {m: run_circle(arm, m, config=cfg) for m in (
        "anti_saturation", "anti_saturation_flow_optimization")}


def test_the_loop_is_the_section_4_2_task_with_exact_joint_integration(arm, runs) -> None:
    run = runs["pseudo_inverse"]
    dt = 0.01
    assert run.dt == dt and run.steps == 3000
    np.testing.assert_allclose(run.q[0], np.radians([0, -30, 0, 60, 0, 0, 0]))
    np.testing.assert_allclose(run.q[1:], run.q[:-1] + run.qdot * dt, rtol=0, atol=1e-15)
    t = np.arange(3000) * dt
    circle = np.stack([np.zeros_like(t), 1.4 + 0.4 * np.cos(1.27 * t),
                       1.4 + 0.4 * np.sin(1.27 * t)], axis=1)  # eq 36
    np.testing.assert_allclose(run.target, circle, atol=1e-12)
    k_v = arm.config.planner.k_v
    want = k_v * (run.target - run.position[:-1])  # eq 37 (below the planner's speed cap)
    speed = np.linalg.norm(want, axis=1)
    assert np.all(speed < arm.config.planner.max_speed)
    np.testing.assert_allclose(run.xdot_command, want, atol=1e-12)
    for k in range(0, 3001, 250):
        np.testing.assert_allclose(run.position[k], arm.tool_position(run.q[k]), atol=1e-12)


def test_flow_optimization_lowers_the_average_demand_with_the_same_endpoint_path(runs) -> None:
    pi, fo = runs["pseudo_inverse"], runs["flow_optimization"]
    assert fo.average_demand_flow < 0.9 * pi.average_demand_flow
    # Same endpoint motion: J q_dot = xdot at every step, so the closed loops coincide up to
    # the O(dt^2) integration error of q += q_dot dt.
    path_difference = np.linalg.norm(fo.position - pi.position, axis=1)
    assert path_difference.max() < 2e-3
    assert fo.average_endpoint_speed == pytest.approx(pi.average_endpoint_speed, rel=1e-3)


def test_with_the_joint_limit_term_no_joint_ever_leaves_its_limits(arm, runs) -> None:
    for name in ("flow_optimization", "anti_saturation_flow_optimization"):
        run = runs[name]
        assert np.all(run.q >= arm.lower) and np.all(run.q <= arm.upper), name
        assert run.within_limits and run.worst_limit_margin > 0.0


def test_the_limit_term_is_what_keeps_the_joints_inside(arm) -> None:
    """Without k_m the paper's eq 34 (no limit handling) drives a joint past its limit: the term
    above is not idle. With the limit handling of issue 11 the joints stay inside even so."""
    pure = dataclasses.replace(ResolutionParams.from_config(arm.config), k_m=0.0,
                               limit_handling=False)
    run = run_circle(arm, "flow_optimization", params=pure, duration=10.0)
    assert run.worst_limit_margin < 0.0
    held = run_circle(arm, "flow_optimization",
                      params=dataclasses.replace(pure, limit_handling=True), duration=10.0)
    assert held.worst_limit_margin >= 0.0


def test_with_flow_saturation_the_flow_optimization_keeps_more_endpoint_speed(saturated_runs
                                                                              ) -> None:
    """Section 4.3: both cap the flow at Q_f + Q_l; eq 34 first leaves more speed (Figure 13)."""
    anti, both = saturated_runs["anti_saturation"], saturated_runs[
        "anti_saturation_flow_optimization"]
    for run in (anti, both):
        assert run.peak_demand_flow <= 15.5 * LPM * (1 + 1e-12)
        assert np.min(run.k_n) < 1.0
    assert both.average_endpoint_speed > 1.03 * anti.average_endpoint_speed


@pytest.mark.parametrize("method", sorted(methods()))
def test_run_circle_works_with_every_registered_method(arm, method) -> None:
    run = run_circle(arm, method, duration=0.5)
    assert run.method == method and run.steps == 50
    assert np.all(np.isfinite(run.q)) and np.all(run.demand_flow > 0.0)


def test_run_circle_rejects_an_unknown_method_and_a_bad_duration(arm) -> None:
    with pytest.raises(UnknownMethodError):
        run_circle(arm, "circle_magic")
    with pytest.raises(ValueError, match="duration"):
        run_circle(arm, "pseudo_inverse", duration=0.0)


def test_the_cli_prints_one_row_per_method(capsys) -> None:
    assert command(["--duration", "2"]) == 0
    out = capsys.readouterr().out
    for name in ("pseudo_inverse", "anti_saturation", "flow_optimization",
                 "anti_saturation_flow_optimization"):
        assert any(line.startswith(name + " ") for line in out.splitlines()), name
    assert "avg Q_d L/min" in out and "worst margin deg" in out and "mean step us" in out


def test_the_cli_takes_the_section_4_3_supply(capsys) -> None:
    assert command(["--q-max-lpm", "17", "--q-f-lpm", "15", "--duration", "3",
                    "--methods", "anti_saturation"]) == 0
    out = capsys.readouterr().out
    assert "Q_max 17 L/min, Q_f 15 L/min" in out
    row = next(line for line in out.splitlines() if line.startswith("anti_saturation"))
    peak = float(row.split()[2])
    assert peak <= 15.5 + 1e-9


@pytest.mark.parametrize("argv", [
    ["--q-max-lpm", "17"],  # Q_f 25 from the config would exceed it
    ["--q-f-lpm", "-1"],
    ["--methods", "nope"],
    ["--methods", ","],
    ["--duration", "nan"],
])
def test_the_cli_reports_bad_options_as_errors(capsys, argv) -> None:
    assert command(argv) == 1
    assert capsys.readouterr().err.startswith("ERROR: ")


def test_the_hydroarm_circle_executable_runs() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hydroarm_control.kinematic_loop", "--duration", "1",
         "--methods", "pseudo_inverse"],
        env=fresh_domain_environment(), capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    assert "pseudo_inverse" in proc.stdout
    assert math.isfinite(float(proc.stdout.splitlines()[-1].split()[1]))


def test_the_speed_clip_keeps_the_direction_and_caps_the_norm() -> None:
    """`clip_speed` (eq 37's limit and teleop's): |v'| = min(|v|, v_max), v' parallel to v."""
    from hydroarm_control.planning.planner import PotentialFieldPlanner, clip_speed

    rng = np.random.default_rng(41)
    for _ in range(500):
        v = rng.normal(0.0, 1.0, 3) * rng.uniform(0.0, 3.0)
        v_max = float(rng.uniform(0.05, 2.0))
        out = clip_speed(v, v_max)
        norm = math.sqrt(float(v @ v))
        assert math.sqrt(float(out @ out)) == pytest.approx(min(norm, v_max), rel=1e-12)
        assert np.allclose(np.cross(out, v), 0.0, atol=1e-12) and float(out @ v) >= 0.0
        out[0] += 1.0  # a new array: the caller's v is never changed
        assert not np.shares_memory(out, v)
        target, current = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 1.0, 3)
        field = PotentialFieldPlanner(k_v=1.5, max_speed=v_max).velocity(target, current)
        want = 1.5 * (target - current)  # eq 37, then the clip written out
        want_norm = math.sqrt(float(want @ want))
        if want_norm > v_max:
            want = want * (v_max / want_norm)
        np.testing.assert_allclose(field, want, rtol=1e-12, atol=1e-15)
