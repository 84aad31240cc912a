"""Holds and tracking at limit and stretched poses are still (issue 11 item 2).

In-process lock-step chain (plant + flow optimizer core + valve controller core), the CI subset
of `hydroarm-stability`. Before the PID gain schedule (valve_control.schedule) every case but
the start pose held in an 8-11 Hz limit cycle of 22-42 mm (`hydroarm-stability --quick
--no-schedule`); the ablation test below checks that this is still so with the schedule off, so
the holds pass because of the schedule, not because the cases are easy.
"""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.experiments import stability as st
from hydroarm_control.model import load_config

HOLD_LIMIT_MM = 2.0  # issue 11: <= 2 mm peak-to-peak at every pose of the sweep
STEP_ERROR_DEG = 0.3  # a 1 deg setpoint step has converged to within this after 1.5 s


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def quick_results(config):
    return {r.case.name: r for r in st.sweep(config, st.quick_cases(config), st.SweepSettings())}


@pytest.mark.parametrize("name", st.QUICK)
def test_hold_is_still_at_limit_and_stretched_poses(quick_results, name) -> None:
    r = quick_results[name]
    assert r.ee_ptp_mm <= HOLD_LIMIT_MM, f"{name}: {r.ee_ptp_mm:.2f} mm at {r.freq_hz:.1f} Hz"
    # what is left is a slow settling (joint 4 at the stretched poses), not a ring
    assert r.freq_hz < st.DRIFT_HZ
    assert max(r.joint_ptp_deg) < 0.1


@pytest.mark.parametrize("name", st.QUICK)
def test_a_small_step_at_that_pose_converges_and_stays_still(quick_results, name) -> None:
    r = quick_results[name]
    assert r.step_error_deg <= STEP_ERROR_DEG
    assert r.step_ptp_mm <= HOLD_LIMIT_MM


def test_the_subset_reaches_limits_and_the_stretched_arm(quick_results, config) -> None:
    """The cases are the hard ones: joints at limits, joint 2's gain scheduled well down."""
    at_limit = [r for r in quick_results.values() if "joint2" in r.at_limit]
    assert len(at_limit) >= 5
    stretched = [r for r in quick_results.values() if r.q_deg[3] < 10.0]
    assert len(stretched) >= 4
    assert min(r.gain_factor[1] for r in quick_results.values()) < 0.25


def test_ablation_without_the_schedule_the_top_of_the_reach_oscillates(config) -> None:
    """Switch the fix off: the teleop +z hold rings again (the issue's 24-46 mm at ~8 Hz)."""
    case = next(c for c in st.quick_cases(config) if c.name == "teleop +z 3s")
    r = st.run_case(config, case, st.SweepSettings(schedule=False))
    assert r.ee_ptp_mm > 10.0
    assert 6.0 < r.freq_hz < 13.0


def test_slow_move_from_the_top_of_the_reach_tracks_and_stops_still(config) -> None:
    """Tracking at a stretched pose: after teleop into joint 2's limit, a slow endpoint move
    (0.05 m/s down for 2 s) follows its line and the hold after it is still."""
    loop = st.ChainLoop(config, "flow_optimization")
    st.reach(loop, st._teleop("+z", 3.0))
    for _ in range(150):
        loop.command(np.zeros(3))
    x0 = loop.endpoint()
    v = np.array([0.0, 0.0, -0.05])
    xs = []
    for _ in range(200):
        loop.command(v)
        xs.append(loop.endpoint())
    xs = np.array(xs)
    # distance from the commanded line through x0 along v: bounded, and shrinking at the end
    d = xs - x0
    u = v / np.linalg.norm(v)
    off_line = np.linalg.norm(d - np.outer(d @ u, u), axis=1)
    assert off_line.max() < 0.02
    assert off_line[-1] < 0.006
    assert -d[-1, 2] == pytest.approx(0.1, abs=0.02)  # 2 s at 5 cm/s
    # no ring on the move: the speed along the line over the last second stays near 5 cm/s
    speed = np.diff(xs[100:] @ u) / loop.period
    assert np.all(np.abs(speed - 0.05) < 0.02)
    hold_x = []
    for _ in range(300):
        loop.command(np.zeros(3))
        hold_x.append(loop.endpoint())
    ptp = np.linalg.norm(np.ptp(np.array(hold_x)[150:], axis=0)) * 1e3
    assert ptp <= HOLD_LIMIT_MM
