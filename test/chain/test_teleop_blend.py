"""Teleop on the simulated arm with the eq 36 circle running (in-process lock-step runner: plant +
composed chain, no DDS): when teleop ends, the arm blends back to the eq 37 target stream
without a jump (issue 11 item 3). Measured on the arm: the endpoint from forward kinematics
(test/nodes/reference.py, eqs 1-3 written out) of the measured joints.

The same run with the acceleration limit switched off (inf: the old step back to eq 37) is the
ablation, run here too, so the bound is shown to separate the two.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydroarm_control.experiments.inprocess import InProcessResult, InProcessRun, run_inprocess
from hydroarm_control.model import ArmModel
from test.nodes.reference import dh_tool_position, eq37

DT = 0.01
V = np.array([0.0, 0.0, -0.3])  # [m/s] teleop away from the circle
TELEOP_FROM, TELEOP_TO = 0.5, 2.0  # [s] a twist every step in between
BLEND = (2.0, 4.0)  # [s] the window after teleop
SMOOTH = 5  # steps each side of the moving average before differentiating (PID ripple)


def _run(arm: ArmModel, a_max: float) -> InProcessResult:
    cfg = arm.config
    chain_config = dataclasses.replace(
        cfg, planner=dataclasses.replace(cfg.planner, max_acceleration=a_max))
    return run_inprocess(InProcessRun(
        duration_s=5.0, method="pseudo_inverse", chain_config=chain_config,
        teleop=lambda t: V if TELEOP_FROM <= t < TELEOP_TO else None))


def _measured(arm: ArmModel, r: InProcessResult) -> tuple[np.ndarray, np.ndarray]:
    """Endpoint velocity (moving average) and acceleration norm from FK of the measured q."""
    x = np.array([dh_tool_position(arm.config, q) for q in r.q])
    v = np.diff(x, axis=0) / DT
    k = SMOOTH
    v = np.array([v[max(0, i - k):i + k + 1].mean(axis=0) for i in range(len(v))])
    return v, np.linalg.norm(np.diff(v, axis=0), axis=1) / DT


@pytest.fixture(scope="module")
def runs(arm: ArmModel) -> dict[str, InProcessResult]:
    return {"ramped": _run(arm, arm.config.planner.max_acceleration),
            "step": _run(arm, math.inf)}


def test_the_command_blends_back_to_eq37_within_the_acceleration_limit_and_the_cap(
        arm: ArmModel, runs: dict[str, InProcessResult]) -> None:
    r = runs["ramped"]
    cfg = arm.config.planner
    a_max, v_max = cfg.max_acceleration, cfg.max_speed
    cmd = r.ee_velocity_cmd
    after = r.t[1:] >= TELEOP_FROM
    assert np.linalg.norm(np.diff(cmd, axis=0), axis=1)[after].max() <= a_max * DT + 1e-9
    assert np.linalg.norm(cmd, axis=1).max() <= v_max + 1e-12
    # Back on the target stream: eq 37 at the measured joints, exactly, once caught up.
    ref = np.array([eq37(cfg.k_v, v_max, x_t, dh_tool_position(arm.config, q))
                    for x_t, q in zip(r.target, r.q, strict=True)])
    late = r.t >= BLEND[1]
    np.testing.assert_allclose(cmd[late], ref[late], atol=1e-9)
    # The step version jumps there (the old behaviour): the blend had something to smooth.
    jump = np.linalg.norm(np.diff(runs["step"].ee_velocity_cmd, axis=0), axis=1)
    assert jump[r.t[1:] >= TELEOP_TO].max() > 20 * a_max * DT


def test_the_measured_endpoint_does_not_jump_back_to_the_circle(
        arm: ArmModel, runs: dict[str, InProcessResult]) -> None:
    a_max = arm.config.planner.max_acceleration
    peaks = {}
    for name, r in runs.items():
        v, acc = _measured(arm, r)
        window = (r.t[1:-1] >= BLEND[0]) & (r.t[1:-1] < BLEND[1])
        speed = np.linalg.norm(v, axis=1)[(r.t[1:] >= BLEND[0]) & (r.t[1:] < BLEND[1])]
        commanded = np.linalg.norm(r.ee_velocity_cmd, axis=1)[
            (r.t >= BLEND[0]) & (r.t < BLEND[1])].max()
        peaks[name] = (float(acc[window].max()), float(speed.max()), float(commanded))
    acc, speed, commanded = peaks["ramped"]
    # Measured: 1.22 m/s^2 peak with the 1 m/s^2 limit, 13.5 m/s^2 with the step (and a
    # 0.71 m/s overshoot of the jump back against 0.38 m/s).
    assert acc <= 2.0 * a_max, peaks
    assert speed <= 1.1 * commanded, peaks
    assert peaks["step"][0] > 5.0 * a_max, peaks  # the ablation: without the limit it jumps


def test_the_hand_back_keeps_every_joint_within_its_acceleration_limit(
        arm: ArmModel, runs: dict[str, InProcessResult]) -> None:
    """Issue 12 item 6 (teleop hand-back): joint accelerations are finite differences of the
    measured joint positions, against arm.acceleration_limits_deg_s2. Measured: 0.38x of the
    limit while teleop starts and 0.25x over the hand-back with the ramp; 2.44x and 3.17x with
    the step (the ablation)."""
    ratios = {}
    for name, r in runs.items():
        v = np.diff(r.q, axis=0) / DT
        acc = np.diff(v, axis=0) / DT
        t = r.t[1:-1]
        ratios[name] = [float(np.max(np.abs(acc[(t >= a) & (t < b)]) / arm.acceleration_limits))
                        for a, b in ((TELEOP_FROM, TELEOP_TO), BLEND)]
    assert max(ratios["ramped"]) <= 1.0, ratios
    assert min(ratios["step"]) > 1.0, ratios
