"""Issue 11 item 1 through the chain cores and the simulated plant, in lock-step (in-process).

Straight-line teleop at 0.5 m/s from the start pose into the joint limits, every method, the
same segments as test/resolution/test_joint_limits_sns.py, each until the end of the reach. What
the operator sees is measured on the simulated arm (endpoint of the measured joints); the
optimizer core's last-resort limit guard must never fire.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess

METHODS = ("pseudo_inverse", "anti_saturation", "flow_optimization",
           "anti_saturation_flow_optimization", "optimal")
ANTI_SATURATING = ("anti_saturation", "anti_saturation_flow_optimization", "optimal")
SPEED = 0.5  # [m/s]
T0 = 1.0  # teleop starts [s]
RAMP = 0.0  # a step on the stick: the planner ramps it (planner.max_acceleration_m_s2)
# direction: (unit vector, segment length [s]); the segment ends about where the kinematic loop
# reaches the end of the reach (test_joint_limits_sns), past the first joint limit.
SEGMENTS = {
    "+z": ((0.0, 0.0, 1.0), 2.4),   # joint 5, then the reach
    "-z": ((0.0, 0.0, -1.0), 2.0),  # joint 2
    "+y": ((0.0, 1.0, 0.0), 1.8),   # joint 5
    "-y": ((0.0, -1.0, 0.0), 3.2),  # joints 2 and 4
    "+x": ((1.0, 0.0, 0.0), 3.1),   # joints 1 and 5
    "+x+z": ((1.0, 0.0, 1.0), 2.7),  # joint 5
}
DEVIATION = 0.040  # [m] off the commanded line (reached: <= 35.3 mm, docs/resolution.md)
PEAK_RATIO = 1.1  # peak endpoint speed / command while commanded (reached: <= 1.08)


def segment(method: str, direction, length: float):
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    t1 = T0 + length

    def teleop(t: float):
        if T0 <= t < t1:
            return SPEED * d * (min(1.0, (t - T0) / RAMP) if RAMP > 0.0 else 1.0)
        return (0.0, 0.0, 0.0)

    run = run_inprocess(InProcessRun(duration_s=t1 + 0.3, method=method, no_target=True,
                                     teleop=teleop))
    return d, t1, run


@pytest.fixture(scope="module")
def runs():
    return {(m, name): segment(m, *SEGMENTS[name]) for m in METHODS for name in SEGMENTS}


@pytest.mark.parametrize("method", METHODS)
def test_teleop_into_the_limits_never_passes_a_limit_and_never_needs_the_guard(arm, runs,
                                                                               method) -> None:
    for name in SEGMENTS:
        d, t1, run = runs[(method, name)]
        counters = run.counters["flow_optimizer"]
        assert counters["limit_guard"] == 0, name  # the resolution held the limits itself
        assert counters["limit_active"] > 0, name  # the segment did run into a limit
        q_set = run.q_set[~np.isnan(run.q_set).any(axis=1)]
        assert np.all(q_set >= arm.lower - 1e-12) and np.all(q_set <= arm.upper + 1e-12), name
        # the measured joints stay within the limits (0.1 deg: the plant's tracking)
        tol = math.radians(0.1)
        assert np.all(run.q >= arm.lower - tol) and np.all(run.q <= arm.upper + tol), name


def figures(d, t1: float, run) -> tuple[float, float, float]:
    k0, k1 = int(round(T0 / 0.01)), int(round(t1 / 0.01))
    rel = run.endpoint[k0:] - run.endpoint[k0]
    deviation = float(np.max(np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)))
    # while commanded (after the release: `after_release`)
    speed = np.linalg.norm(np.diff(run.endpoint[k0:k1 + 1], axis=0), axis=1) / 0.01
    travel = float(rel[k1 - k0] @ d)
    return deviation, float(np.max(speed)) / SPEED, travel


def after_release(t1: float, run) -> float:
    """Peak endpoint speed over the command in the 0.3 s after the stick is released (the
    planner ramps the command to zero), by finite differences of the measured endpoint."""
    k1 = int(round(t1 / 0.01))
    speed = np.linalg.norm(np.diff(run.endpoint[k1:], axis=0), axis=1) / 0.01
    return float(np.max(speed)) / SPEED


@pytest.mark.parametrize("method", ANTI_SATURATING)
def test_teleop_into_the_limits_stays_on_the_line(runs, method) -> None:
    for name in SEGMENTS:
        d, t1, run = runs[(method, name)]
        deviation, ratio, travel = figures(d, t1, run)
        assert deviation <= DEVIATION, (name, deviation)
        assert ratio <= PEAK_RATIO, (name, ratio)
        assert ratio * SPEED <= 1.0  # never above the planner's cap
        assert travel > 0.4, name


@pytest.mark.parametrize("method", METHODS)
def test_after_a_release_the_endpoint_never_runs_faster_than_commanded(arm, runs,
                                                                       method) -> None:
    """Issue 11: after a stick release at -z the endpoint ran at 1.27-1.37x the command (joint
    4's valve at full opening, 3.4 deg behind its setpoint, caught up after the release). The
    optimizer's valve pace (chain/pace.py) slows the task to the saturated valve instead. Every
    method, every segment within PEAK_RATIO after the release, but where the method's own
    demand exceeded the pump (eq 14 and eq 34, as above)."""
    for name in SEGMENTS:
        d, t1, run = runs[(method, name)]
        ratio = after_release(t1, run)
        if ratio > PEAK_RATIO:
            assert method in ("pseudo_inverse", "flow_optimization") and name != "-z", \
                (name, ratio)
            assert float(np.max(run.demand_flow_before)) > arm.config.hydraulics.q_max, \
                (name, ratio)


@pytest.mark.parametrize("method", ("pseudo_inverse", "flow_optimization"))
def test_without_anti_saturation_only_the_pump_takes_the_arm_off_the_line(arm, runs,
                                                                          method) -> None:
    """eq 14 and eq 34 do not respect Q_max (Section 4.3): where they leave the line or exceed
    the speeds above, their own demand (before limit handling) exceeded the pump."""
    for name in SEGMENTS:
        d, t1, run = runs[(method, name)]
        deviation, ratio, _ = figures(d, t1, run)
        if deviation > DEVIATION or ratio > PEAK_RATIO:
            assert float(np.max(run.demand_flow_before)) > arm.config.hydraulics.q_max, \
                (name, deviation, ratio)
