"""JointPid: Table 3 unit conversion, I term, anti-windup, feed-forward (eq 19), clamp, bad
input."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hydroarm_control.model import InputError, load_config
from hydroarm_control.valve_control import JointPid, PidParams

DT = 0.01
RNG = np.random.default_rng(1)


@pytest.fixture(scope="module")
def config():
    return load_config()


def unscheduled(pc):
    """The PID law without the pose gain schedule (test_schedule.py checks the schedule)."""
    return replace(pc, gains=tuple(replace(g, schedule_floor=0.0) for g in pc.gains))


@pytest.fixture()
def pid(config, arm):
    return JointPid(PidParams.from_config(unscheduled(config.pid)), arm)


def no_ff(config, arm, schedule=False, **pid_changes):
    pc = replace(config.pid, feedforward_gain=0.0, **pid_changes)
    return JointPid(PidParams.from_config(pc if schedule else unscheduled(pc)), arm)


def test_table3_gains_are_percent_of_opening_per_degree(config, arm) -> None:
    # at the start pose the shipped schedule keeps the gains exactly (valve_control.schedule)
    pid = no_ff(config, arm, schedule=True)
    q = np.array(config.planner.start_joints)
    q_set = q + np.radians([1.0] * 7)
    u = pid.update(q_set, np.zeros(7), q, np.zeros(7), DT)
    p = np.array([g.p for g in config.pid.gains])
    i = np.array([g.i for g in config.pid.gains])
    # 1 degree of error: P percent, plus the first I increment (I percent/(deg s) * 1 deg * dt)
    np.testing.assert_allclose(u, (p + i * DT) / 100.0, rtol=1e-12)
    assert u[1] == pytest.approx(0.42 + 1.07 * DT / 100.0)  # Table 3, joint 2


def test_per_radian_units_take_the_gains_as_si(config, arm) -> None:
    pid = JointPid(PidParams.from_config(unscheduled(replace(config.pid, units="per_radian",
                                                             feedforward_gain=0.0))), arm)
    u = pid.update(np.full(7, 0.01), np.zeros(7), np.zeros(7), np.zeros(7), DT)
    p = np.array([g.p for g in config.pid.gains])
    i = np.array([g.i for g in config.pid.gains])
    np.testing.assert_allclose(u, np.clip((p + i * DT) * 0.01, -1, 1), rtol=1e-12)


def test_integral_grows_linearly_with_a_constant_error(config, arm) -> None:
    pid = no_ff(config, arm, integral_limit=1.0)
    e = math.radians(0.1)
    for _ in range(1, 51):
        pid.update(np.full(7, e), np.zeros(7), np.zeros(7), np.zeros(7), DT)
    ki = pid.params.ki
    np.testing.assert_allclose(pid.last.i, ki * e * 50 * DT, rtol=1e-9)


def test_derivative_acts_on_the_velocity_error(config, arm) -> None:
    pid = no_ff(config, arm)
    qdot = RNG.uniform(-0.5, 0.5, 7)
    pid.update(np.zeros(7), np.zeros(7), np.zeros(7), qdot, DT)
    np.testing.assert_allclose(pid.last.d, -pid.params.kd * qdot, rtol=1e-12)
    assert pid.params.kd[4] == pytest.approx(0.2 / 100 * 180 / math.pi)  # Table 3, joint 5


def test_anti_windup_stops_the_integral_while_saturated(config, arm) -> None:
    pid = no_ff(config, arm, integral_limit=1.0)
    big = np.full(7, math.radians(30.0))  # P alone saturates every joint
    for _ in range(500):
        u = pid.update(big, np.zeros(7), np.zeros(7), np.zeros(7), DT)
    np.testing.assert_array_equal(u, np.ones(7))
    assert np.all(np.abs(pid.integral) < 1e-12)  # never integrated while saturated
    # When the error reverses, the command follows at once (no unwinding delay).
    u = pid.update(-big / 30.0, np.zeros(7), np.zeros(7), np.zeros(7), DT)
    assert np.all(u < 0.0)


def test_integral_term_is_bounded_by_the_integral_limit(config, arm) -> None:
    pid = no_ff(config, arm, integral_limit=0.2)
    small = np.full(7, math.radians(0.2))  # never saturates: P e < 0.09, I reaches 0.2
    for _ in range(20000):
        pid.update(small, np.zeros(7), np.zeros(7), np.zeros(7), DT)
    np.testing.assert_allclose(np.abs(pid.last.i), 0.2)


def test_feedforward_is_the_eq19_flow_over_the_valve_flow(pid, arm, config) -> None:
    for _ in range(50):
        q = arm.random_configuration(RNG, margin=0.05)
        qdot = RNG.uniform(-0.5, 0.5, 7)
        pid.reset()
        pid.update(q, qdot, q, qdot, DT)  # no error: only the feed-forward remains
        f = arm.velocity_ratios(q)  # eq 11
        area = np.where(qdot >= 0, arm.cylinders.area_extend, arm.cylinders.area_retract)
        flow = f * area * np.abs(qdot)  # eq 19
        ff = np.array([g.ff_flow for g in config.pid.gains])
        expected = np.clip(config.pid.feedforward_gain * np.sign(qdot) * flow / ff, -1, 1)
        np.testing.assert_allclose(pid.last.ff, np.sign(qdot) * flow / ff
                                   * config.pid.feedforward_gain, rtol=1e-12)
        np.testing.assert_allclose(pid.last.command, expected, rtol=1e-12, atol=1e-15)


def test_command_is_always_within_the_valve_range(pid, arm) -> None:
    for _ in range(300):
        args = [RNG.normal(0, 3, 7) for _ in range(4)]
        u = pid.update(*args, DT)
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)


def test_nan_input_closes_only_that_joints_valve_and_is_counted(pid) -> None:
    q_set = np.full(7, 0.01)
    q = np.zeros(7)
    q[2] = math.nan
    u = pid.update(q_set, np.zeros(7), q, np.zeros(7), DT)
    assert u[2] == 0.0 and np.all(u[[0, 1, 3, 4, 5, 6]] > 0.0)
    assert pid.rejected_inputs == 1
    assert np.all(np.isfinite(pid.integral))


@pytest.mark.parametrize("bad", [[0.0] * 6, "q", [[0.0] * 7]])
def test_wrong_shapes_raise_input_error(pid, bad) -> None:
    with pytest.raises(InputError, match="q_set"):
        pid.update(bad, np.zeros(7), np.zeros(7), np.zeros(7), DT)


@pytest.mark.parametrize("dt", [0.0, -1.0, math.nan])
def test_bad_period_raises(pid, dt) -> None:
    with pytest.raises(InputError, match="dt"):
        pid.update(np.zeros(7), np.zeros(7), np.zeros(7), np.zeros(7), dt)


def test_reset_clears_the_integrators(pid) -> None:
    pid.update(np.full(7, 0.001), np.zeros(7), np.zeros(7), np.zeros(7), DT)
    assert np.any(pid.integral != 0.0)
    pid.reset()
    assert np.all(pid.integral == 0.0)


def test_from_config_reads_the_shipped_pid_section() -> None:
    pid = JointPid.from_config()
    assert pid.params.kp[1] == pytest.approx(42 / 100 * 180 / math.pi)
    assert pid.params.ff_flow[1] > 0.0
