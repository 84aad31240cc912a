"""The optimal method's smoothing weight on fast-turning paths (turn_scaled_smoothness)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydroarm_control.experiments.tasks import CirclePath
from hydroarm_control.kinematic_loop import run_circle
from hydroarm_control.model.config import LPM
from hydroarm_control.resolution import ResolutionParams
from hydroarm_control.resolution.optimal import turn_scaled_smoothness


def test_rho_holds_below_the_rate_and_falls_as_its_inverse_square_above() -> None:
    jac = np.hstack([np.eye(3), np.zeros((3, 4))])
    prev = np.zeros(7)
    prev[0] = 0.3  # the previous command moved the endpoint along x at 0.3 m/s
    dt, w0 = 0.01, 1.27
    for turn in (0.5, 1.27, 2.54, 5.0, 100.0):
        a = turn * dt  # xdot turned by this angle in one step, at the same speed
        xdot = 0.3 * np.array([math.cos(a), math.sin(a), 0.0])
        rate = 2.0 * math.sin(a / 2.0) / dt  # the chord |xdot - J prev| / |xdot| per dt
        assert rate == pytest.approx(turn, rel=2e-4 if turn < 10 else 0.05)
        want = 118.0 if rate <= w0 + 1e-9 else 118.0 * max((w0 / rate) ** 2, 0.01)
        assert turn_scaled_smoothness(118.0, xdot, jac, prev, dt, w0) == \
            pytest.approx(want, rel=1e-6)
    # off (rate 0) or no previous command: rho as given
    assert turn_scaled_smoothness(118.0, np.array([0, 0.3, 0]), jac, prev, dt, 0.0) == 118.0
    assert turn_scaled_smoothness(118.0, np.array([0, 0.3, 0]), jac, None, dt, w0) == 118.0


def test_a_growing_speed_counts_like_a_turn() -> None:
    """Issue 13 item 6: after a start from rest the acceleration limits make J q_dot_prev lag
    xdot in magnitude, not in direction; the relative change |xdot - J prev| / |xdot| per dt
    counts it (an angle alone gave 0 and kept rho at full)."""
    jac = np.hstack([np.eye(3), np.zeros((3, 4))])
    dt, w0 = 0.01, 1.27
    for achieved in (0.0, 0.05, 0.3, 0.6, 0.9999):  # share of |xdot| the previous command made
        prev = np.zeros(7)
        prev[1] = 0.4 * achieved
        xdot = np.array([0.0, 0.4, 0.0])
        rate = (1.0 - achieved) / dt
        want = 118.0 if rate <= w0 else 118.0 * max((w0 / rate) ** 2, 0.01)
        assert turn_scaled_smoothness(118.0, xdot, jac, prev, dt, w0) == \
            pytest.approx(want, rel=1e-9)
    # a slowing of 1 %/s (k_v's eq 37 decay is 1/s) stays below the paper circle's 1.27 rad/s
    prev = np.zeros(7)
    prev[1] = 0.4 / (1.0 - 0.01 * dt)
    assert turn_scaled_smoothness(118.0, np.array([0.0, 0.4, 0.0]), jac, prev, dt, w0) == 118.0


def test_on_a_fast_circle_optimal_beats_flow_optimization_only_with_the_scaling(arm) -> None:
    """The issue's fast-path failure, kinematically: at w = 2.5 rad/s a constant rho = 118 uses
    more flow than flow_optimization; scaled by the turning rate it uses less (ablation: the
    same run with smoothness_turn_rate 0)."""
    cfg = arm.config.with_hydraulics(q_max=26.5 * LPM, q_f=25.0 * LPM)
    base = ResolutionParams.from_config(cfg)
    path = CirclePath((0.0, 1.4, 1.4), 0.25, 2.5)
    start = np.radians([0, -30, 0, 60, 0, 0, 0])

    def flow(method: str, params: ResolutionParams) -> float:
        r = run_circle(arm, method, params=params, duration=8.0, config=cfg, target=path,
                       start_joints=start)
        return float(np.mean(r.demand_flow[300:]))

    fo = flow("flow_optimization", base)
    scaled = flow("optimal", base)
    assert base.optimal is not None and base.optimal.smoothness_turn_rate > 0
    constant = flow("optimal", dataclasses.replace(
        base, optimal=dataclasses.replace(base.optimal, smoothness_turn_rate=0.0)))
    assert scaled < 0.9 * fo < constant
