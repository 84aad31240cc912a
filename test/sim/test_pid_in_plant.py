"""Table 3 joints (2, 4, 5) under the Table 3 PID gains follow a step and a sine in the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.valve_control import JointPid
from test.sim.conftest import DT

TABLE3_JOINTS = [1, 3, 4]  # joints 2, 4, 5 (0-based)


@pytest.fixture()
def pid(plant):
    return JointPid.from_config(model=plant.model)


@pytest.mark.parametrize("joint", TABLE3_JOINTS)
def test_table3_joint_follows_a_10_degree_step_without_overshoot_or_divergence(
        plant, pid, joint) -> None:
    state = plant.state
    q0 = state.q.copy()
    q_set = q0.copy()
    q_set[joint] += math.radians(10.0)
    path = []
    for _ in range(300):
        u = pid.update(q_set, np.zeros(7), state.measured.q, state.measured.qdot, DT)
        state = plant.step(u, DT)
        path.append(state.q.copy())
    moved = np.degrees(np.array(path)[:, joint] - q0[joint])
    assert np.all(np.isfinite(moved))
    assert moved.max() < 10.0 * 1.15  # bounded overshoot (< 15 %)
    assert np.argmax(moved > 9.0) * DT < 0.5  # 90 % within half a second
    assert abs(moved[-1] - 10.0) < 0.1  # settles on the setpoint (integral action)
    assert np.ptp(moved[-100:]) < 0.05  # no limit cycle
    others = [j for j in range(7) if j != joint]
    assert np.abs(np.degrees(np.array(path)[:, others] - q0[others])).max() < 0.5


@pytest.mark.parametrize("joint", TABLE3_JOINTS)
def test_table3_joint_tracks_a_sine_with_feedforward(plant, pid, joint) -> None:
    state = plant.state
    q0 = state.q.copy()
    amp, w = math.radians(10.0), 2.0 * math.pi * 0.25
    errors = []
    for k in range(800):
        t = (k + 1) * DT
        q_set = q0.copy()
        q_set[joint] += amp * math.sin(w * t)
        qdot_set = np.zeros(7)
        qdot_set[joint] = amp * w * math.cos(w * t)
        u = pid.update(q_set, qdot_set, state.measured.q, state.measured.qdot, DT)
        state = plant.step(u, DT)
        errors.append(q_set[joint] - state.q[joint])
    err = np.degrees(np.abs(errors[200:]))
    assert np.all(np.isfinite(err))
    assert err.max() < 0.6  # of a 10 degree, 0.25 Hz sine
    # The error does not grow: the last period is no worse than the first tracked one.
    assert err[-400:].max() < 1.5 * err[:400].max() + 0.05
