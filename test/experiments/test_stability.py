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
def test_a_slow_move_at_that_pose_tracks_and_stops_still(quick_results, name) -> None:
    r = quick_results[name]
    # 5 cm/s back the way the arm came: over the second half of the move the endpoint's ripple
    # about its 0.1 s moving mean is <= 2 mm p-p and it never stops or doubles its speed (a
    # ringing joint 2 swings it by 0.6-1 m/s), and the hold after the move is still
    assert r.track_ripple_mm <= HOLD_LIMIT_MM
    assert r.track_speed_error_mm_s < 1e3 * st.TRACK_SPEED
    assert r.track_ptp_mm <= HOLD_LIMIT_MM


def test_the_subset_reaches_limits_and_the_stretched_arm(quick_results, config) -> None:
    """The cases are the hard ones: joints at limits, joint 2's gain scheduled well down."""
    # (with saturation in the null space, issue 11 item 1, teleop +z stops at joint 5's limit
    # and the end of the reach instead of swerving on into joint 2's)
    at_limit = [r for r in quick_results.values() if r.at_limit]
    assert len(at_limit) >= 5
    assert sum("joint2" in r.at_limit for r in quick_results.values()) >= 3
    stretched = [r for r in quick_results.values() if r.q_deg[3] < 10.0]
    assert len(stretched) >= 5
    assert min(r.gain_factor[1] for r in quick_results.values()) < 0.25


def test_ablation_without_the_schedule_the_top_of_the_reach_oscillates(config) -> None:
    """Switch the fix off: the teleop +z hold rings again (the issue's 24-46 mm at ~8 Hz)."""
    case = next(c for c in st.quick_cases(config) if c.name == "teleop +z 3s")
    r = st.run_case(config, case, st.SweepSettings(schedule=False))
    assert r.ee_ptp_mm > 10.0
    assert 6.0 < r.freq_hz < 13.0


def test_slow_move_from_the_top_of_the_reach_follows_its_line(config) -> None:
    """Tracking at a stretched pose: after teleop into joint 2's limit, the slow move down stays
    on its line (the endpoint path of the run, measured against the commanded direction)."""
    case = next(c for c in st.quick_cases(config) if c.name == "teleop +z 3s")
    res, line = st.simulate(config, case, st.SweepSettings())
    during = (res.t >= line.track[0]) & (res.t < line.track[1])
    x = res.endpoint[during]
    u = line.back / np.linalg.norm(line.back)
    d = x - x[0]
    off_line = np.linalg.norm(d - np.outer(d @ u, u), axis=1)
    assert off_line.max() < 0.02
    assert d[-1] @ u == pytest.approx(st.TRACK_SPEED * st.TRACK_S, abs=0.02)
