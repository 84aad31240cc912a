"""Valve pace (chain/pace.py, issue 11): time scaling to a valve at full opening."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.chain.pace import PaceSettings, ValvePace, paced_factor
from hydroarm_control.model import ArmModel
from hydroarm_control.valve_control import JointPid


def test_the_paced_factor_keeps_every_joint_within_its_acceleration_box() -> None:
    rng = np.random.default_rng(11)
    for _ in range(500):
        previous = rng.normal(0.0, 0.5, 7)
        step = rng.uniform(0.01, 0.1, 7)
        qdot = previous + rng.uniform(-1.0, 1.0, 7) * step  # within the box (the resolution's)
        pace = float(rng.uniform(0.0, 1.0))
        k = paced_factor(qdot, previous, pace, step)
        assert pace <= k <= 1.0
        assert np.all(np.abs(k * qdot - previous) <= step + 1e-12)
        # the least such factor: a smaller one leaves the box (unless the pace itself binds)
        if k > pace + 1e-9:
            assert np.any(np.abs((k - 1e-6) * qdot - previous) > step)


def test_the_pace_follows_a_saturated_valve_and_recovers_without_one(arm: ArmModel) -> None:
    pid = JointPid.from_config(arm.config, arm)
    pace = ValvePace(pid, PaceSettings(recovery=0.05, pump_hold_steps=3))
    q = np.array(arm.config.planner.start_joints)
    qdot_set = np.zeros(7)
    qdot_set[3] = -1.0  # joint 4 at -57 deg/s
    behind = q + np.sign(qdot_set) * np.radians(3.0)  # its setpoint 3 deg ahead: full valve
    # the controller's law, written out: P on 3 deg alone is 0.66 of full opening, plus the
    # eq 19 feed-forward of -57 deg/s
    u4 = pid.params.kp[3] * np.radians(-3.0) + pid.feedforward(behind, qdot_set)[3]
    assert u4 <= -1.0
    pace.after_step(behind, qdot_set, q, qdot_set)
    measured = 0.8 * qdot_set  # the joint achieved 80 % of its command
    assert pace.update(measured, pump_short=False) == 0.8
    pace.after_step(behind, 0.8 * qdot_set, q, 0.8 * qdot_set)
    assert pace.update(0.8 * qdot_set, pump_short=False) == 0.8  # keeps the pace it gets
    pace.after_step(q, 0.8 * qdot_set, q, 0.8 * qdot_set)  # caught up: no valve saturated
    assert pace.update(0.8 * qdot_set, pump_short=False) == pytest.approx(0.85)
    # the pump short (the method's demand above Q_max): no pace for pump_hold_steps steps
    pace.reset()
    for _ in range(3):
        pace.after_step(behind, qdot_set, q, qdot_set)
        assert pace.update(measured, pump_short=_ == 0) == 1.0
    pace.after_step(behind, qdot_set, q, qdot_set)
    assert pace.update(measured, pump_short=False) == 0.8
