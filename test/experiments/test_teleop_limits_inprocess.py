"""Issue 11 item 1 through the chain cores and the simulated plant, in lock-step (in-process).

Straight-line teleop at 0.5 m/s from the start pose into the joint limits, every method, the
same segments as test/resolution/test_joint_limits_sns.py, each until the end of the reach. What
the operator sees is measured on the simulated arm (endpoint of the measured joints); the
optimizer core's last-resort limit guard must never fire.

Every method stays on the line: the anti-saturating ones by their own flow limit, eq 14 and
eq 34 by the optimizer's teleop pump pace (chain/pace.py). Its ablation, the same segments with
`pump_pace=False`, shows eq 14 and eq 34 leaving the line where they ask the pump for more than
Q_max, as the paper's Section 4.3 shows for eq 14.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.chain.composed import ChainParameters
from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess
from test.nodes.reference import dh_tool_position

METHODS = ("pseudo_inverse", "anti_saturation", "flow_optimization",
           "anti_saturation_flow_optimization", "optimal")
ANTI_SATURATING = ("anti_saturation", "anti_saturation_flow_optimization", "optimal")
SATURATING = ("pseudo_inverse", "flow_optimization")  # eq 14 and eq 34: no flow limit of their own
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
DEVIATION = 0.040  # [m] off the commanded line (reached: <= 20.8 mm, docs/resolution.md)
PEAK_RATIO = 1.1  # peak endpoint speed / command while commanded (reached: <= 1.08)


def segment(method: str, direction, length: float, chain: ChainParameters | None = None):
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    t1 = T0 + length

    def teleop(t: float):
        if T0 <= t < t1:
            return SPEED * d * (min(1.0, (t - T0) / RAMP) if RAMP > 0.0 else 1.0)
        return (0.0, 0.0, 0.0)

    run = run_inprocess(InProcessRun(duration_s=t1 + 0.3, method=method, no_target=True,
                                     teleop=teleop, chain=chain or ChainParameters()))
    return d, t1, run


@pytest.fixture(scope="module")
def runs():
    return {(m, name): segment(m, *SEGMENTS[name]) for m in METHODS for name in SEGMENTS}


@pytest.fixture(scope="module")
def unpaced():
    """The ablation: eq 14 and eq 34 without the teleop pump pace."""
    return {(m, name): segment(m, *SEGMENTS[name], ChainParameters(pump_pace=False))
            for m in SATURATING for name in SEGMENTS}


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


def endpoint(cfg, run) -> np.ndarray:
    """The measured endpoint path: eqs 1-3 written out (test/nodes/reference.py) on the
    plant's measured joints, independent of the model's Pinocchio kinematics."""
    return np.array([dh_tool_position(cfg, q) for q in run.q])


def figures(d, t1: float, run, cfg) -> tuple[float, float, float]:
    """Largest distance from the commanded line (the start point along d) to 0.3 s after the
    release, peak speed (finite differences) over the command while commanded, travel [m]."""
    k0, k1 = int(round(T0 / 0.01)), int(round(t1 / 0.01))
    x = endpoint(cfg, run)
    rel = x[k0:] - x[k0]
    deviation = float(np.max(np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)))
    # while commanded (after the release: `after_release`)
    speed = np.linalg.norm(np.diff(x[k0:k1 + 1], axis=0), axis=1) / 0.01
    travel = float(rel[k1 - k0] @ d)
    return deviation, float(np.max(speed)) / SPEED, travel


def after_release(t1: float, run, cfg) -> float:
    """Peak endpoint speed over the command in the 0.3 s after the stick is released (the
    planner ramps the command to zero), by finite differences of the measured endpoint."""
    k1 = int(round(t1 / 0.01))
    speed = np.linalg.norm(np.diff(endpoint(cfg, run)[k1:], axis=0), axis=1) / 0.01
    return float(np.max(speed)) / SPEED


@pytest.mark.parametrize("method", METHODS)
def test_teleop_into_the_limits_stays_on_the_line(arm, runs, method) -> None:
    for name in SEGMENTS:
        d, t1, run = runs[(method, name)]
        deviation, ratio, travel = figures(d, t1, run, arm.config)
        assert deviation <= DEVIATION, (name, deviation)
        assert ratio <= PEAK_RATIO, (name, ratio)
        assert ratio * SPEED <= 1.0  # never above the planner's cap
        assert travel > 0.4, name


@pytest.mark.parametrize("method", METHODS)
def test_after_a_release_the_endpoint_never_runs_faster_than_commanded(arm, runs,
                                                                       method) -> None:
    """Issue 11: after a stick release at -z the endpoint ran at 1.27-1.37x the command (joint
    4's valve at full opening, 3.4 deg behind its setpoint, caught up after the release). The
    optimizer's valve pace (chain/pace.py) slows the task to the saturated valve instead, and
    the pump pace keeps eq 14 and eq 34 within the pump: every method, every segment."""
    for name in SEGMENTS:
        d, t1, run = runs[(method, name)]
        assert after_release(t1, run, arm.config) <= PEAK_RATIO, name


@pytest.mark.parametrize("method", SATURATING)
def test_the_pump_pace_is_what_keeps_eq_14_and_eq_34_on_the_line(arm, runs, unpaced,
                                                                  method) -> None:
    """The ablation: without the pump pace eq 14 and eq 34 leave the line (or exceed the
    speed band) exactly where their own demand (before limit handling) exceeded the pump
    (Section 4.3), in most segments; with it they stay in the band (above) and the optimizer
    scaled their steps."""
    left = 0
    for name in SEGMENTS:
        d, t1, run = unpaced[(method, name)]
        assert run.counters["flow_optimizer"]["pump_paced_steps"] == 0
        deviation, ratio, _ = figures(d, t1, run, arm.config)
        if deviation > DEVIATION or ratio > PEAK_RATIO:
            left += 1
            assert float(np.max(run.demand_flow_before)) > arm.config.hydraulics.q_max, \
                (name, deviation, ratio)
        paced = runs[(method, name)][2].counters["flow_optimizer"]["pump_paced_steps"]
        if float(np.max(run.demand_flow_before)) > arm.config.hydraulics.q_max:
            assert paced > 0, name
    assert left >= 4, left


@pytest.mark.parametrize("method", SATURATING)
def test_the_target_stream_is_never_paced(method) -> None:
    """The Section 4.3 circle (Q_max 17, Q_f 15 L/min), where eq 14 and eq 34 saturate the pump
    by design: with the pump pace switched on (the shipped default) the run is bit-identical to
    one without it, because it acts only in teleop (the experiments switch it off as well)."""
    def circle(pump_pace: bool):
        return run_inprocess(InProcessRun(
            duration_s=5.0, method=method, q_max_lpm=17.0, q_f_lpm=15.0, target_start_s=1.0,
            chain=ChainParameters(pump_pace=pump_pace)))

    on, off = circle(True), circle(False)
    assert float(np.max(on.demand_flow_before)) > 17.0 * 1e-3 / 60.0  # saturating
    assert on.counters["flow_optimizer"]["pump_paced_steps"] == 0
    for name in ("q", "q_set", "valve", "pump_flow"):
        np.testing.assert_array_equal(getattr(on, name), getattr(off, name), err_msg=name)
