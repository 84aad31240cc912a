"""The PID's pose gain schedule (valve_control.schedule): index, factor, bumpless integral."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from hydroarm_control.model import InputError, load_config
from hydroarm_control.valve_control import HoldMarginSchedule, JointPid, PidParams

DT = 0.01
RNG = np.random.default_rng(11)


@pytest.fixture(scope="module")
def config():
    return load_config()


def rod_volume_by_hand(arm, q: np.ndarray, j: int, dead: float) -> float:
    """V_B of joint j: dead volume + A_2 (l(q_upper) - l(q)), l of eq 4 written out."""
    c = arm.config.cylinders[j]
    b, cc, phi = c.b, c.c, c.phi

    def length(angle: float) -> float:
        return math.sqrt(b * b + cc * cc - 2.0 * b * cc * math.cos(angle + phi))

    return dead + c.area_retract * (length(arm.upper[j]) - length(q[j]))


def test_index_is_rod_volume_over_inertia(arm) -> None:
    dead = np.full(7, 1e-4)
    sched = HoldMarginSchedule(arm, np.ones(7), dead, np.zeros(7))
    data = arm.pin_model.createData()
    for _ in range(20):
        q = arm.random_configuration(RNG)
        m = pin.crba(arm.pin_model, data, q)
        m = np.triu(m) + np.triu(m, 1).T
        rho = sched.index(q)
        for j in (1, 3, 4, 5):  # the linear cylinders
            assert rho[j] == pytest.approx(rod_volume_by_hand(arm, q, j, 1e-4) / m[j, j],
                                           rel=1e-9)
        for j in (0, 2, 6):  # swing cylinders: the dead volume only
            assert rho[j] == pytest.approx(1e-4 / m[j, j], rel=1e-9)


def test_factor_is_one_at_the_reference_pose_and_the_ratio_below_it(arm, config) -> None:
    pid = JointPid.from_config(config, arm)
    sched = pid.schedule
    q0 = np.array(config.planner.start_joints)
    np.testing.assert_array_equal(sched.factor(q0), np.ones(7))
    ref = sched.index(q0)[1] * config.pid.gains[1].schedule_floor
    for _ in range(50):
        q = arm.random_configuration(RNG)
        s = sched.factor(q)
        assert s[1] == pytest.approx(min(1.0, sched.index(q)[1] / ref), rel=1e-12)
        np.testing.assert_array_equal(np.delete(s, 1), np.ones(6))  # only joint 2 scheduled
        assert 0.0 < s[1] <= 1.0


def test_factor_falls_as_joint2_extends_and_the_arm_stretches(arm, config) -> None:
    sched = JointPid.from_config(config, arm).schedule
    q = np.array(config.planner.start_joints)
    s_prev = 1.0
    for q2 in np.radians(np.arange(-30.0, 40.0, 5.0)):  # towards joint 2's upper limit
        s = sched.factor(np.array([0, q2, 0, q[3], 0, 0, 0]))[1]
        assert s <= s_prev + 1e-12
        s_prev = s
    top = np.radians([0, 39.5, 0, 60, 0, 0, 0])
    stretched = np.radians([0, 39.5, 0, 0.5, 0, 0, 0])  # the inertia about joint 2 grows
    assert sched.factor(stretched)[1] < sched.factor(top)[1] < 0.5


def test_p_i_d_are_scaled_and_the_integral_is_bumpless(arm, config) -> None:
    pc = replace(config.pid, feedforward_gain=0.0, integral_limit=1.0)
    pid = JointPid(PidParams.from_config(pc), arm)
    p = pid.params
    e = np.radians(np.full(7, 0.05))  # small: never saturates
    qdot = np.full(7, 0.01)
    expected_integral = np.zeros(7)
    for k in range(200):  # the pose sweeps joint 2 from the start pose to its upper limit
        q = np.radians([0, -30.0 + 69.0 * k / 199, 0, 30, 0, 0, 0])
        s = pid.schedule.factor(q)
        u = pid.update(q + e, np.zeros(7), q, qdot, DT)
        expected_integral += s * e * DT
        np.testing.assert_allclose(pid.last.p, s * p.kp * e, rtol=1e-12)
        np.testing.assert_allclose(pid.last.d, -s * p.kd * qdot, rtol=1e-12)
        np.testing.assert_allclose(pid.last.i, p.ki * expected_integral, rtol=1e-9)
        np.testing.assert_allclose(u, pid.last.p + pid.last.i + pid.last.d, rtol=1e-12)
    assert s[1] < 0.5  # the sweep did reach the scheduled region


def test_floor_zero_turns_the_schedule_off(arm, config) -> None:
    pc = replace(config.pid, gains=tuple(replace(g, schedule_floor=0.0) for g in config.pid.gains))
    pid = JointPid(PidParams.from_config(pc), arm)
    assert not pid.schedule.active
    np.testing.assert_array_equal(pid.schedule.factor(np.radians([0, 39, 0, 1, 0, 0, 0])),
                                  np.ones(7))


@pytest.mark.parametrize(("floors", "dead"), [
    ([1.0] * 6, [1e-4] * 7), ([-1.0] + [0.0] * 6, [1e-4] * 7), ([0.0, 1.0] + [0.0] * 5, [0.0] * 7),
    ([math.nan] * 7, [1e-4] * 7)])
def test_bad_schedule_parameters_raise(arm, floors, dead) -> None:
    with pytest.raises(InputError):
        HoldMarginSchedule(arm, floors, dead, np.zeros(7))


def test_shipped_dead_volume_is_the_plants(config) -> None:
    """The controller's assumed rod-side dead volume is the simulated plant's (config/sim.yaml)."""
    from hydroarm_sim.config import load_sim_config

    sim = load_sim_config()
    for j, g in enumerate(config.pid.gains):
        if g.schedule_floor > 0.0:
            assert g.schedule_dead_volume == pytest.approx(sim.cylinders.dead_volume[j])
