"""The experiment-level figures of a run, against values written out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.bags.analysis import RunData, Window
from hydroarm_control.experiments.analysis import joint_extras


def _run(t: np.ndarray, q: np.ndarray, qdot: np.ndarray, qdot_cmd: np.ndarray) -> RunData:
    z = np.zeros(0)
    return RunData(
        path="x", name="x", method="m", run_info={}, joint_names=tuple(f"joint{i}" for i in
                                                                       range(1, 8)),
        t_state=t, q=q, qdot=qdot, endpoint=np.zeros((len(t), 3)), t_setpoint=t,
        q_setpoint=q, qdot_setpoint=qdot_cmd, t_hps=z, pump_flow=z, supply_pressure=z,
        hps_q_max=z, hps_energy=z, t_flow=z, demand_before=z, demand_after=z, q_f=z, q_max=z,
        saturated=np.zeros(0, bool), compute_time=z, fallback=np.zeros(0, bool), t_cmd=z,
        xdot_cmd=np.zeros((0, 3)), t_target=z, target=np.zeros((0, 3)))


def test_joint_speeds_steps_and_limit_excursions(arm) -> None:
    t = np.arange(0.0, 3.0, 0.01)
    n = len(t)
    q = np.tile(np.radians([0, -30, 0, 60, 0, 0, 0]), (n, 1))
    # joint 4 sweeps sinusoidally: |qdot| averages 2A w / pi over whole periods
    amp, w = 0.2, 2 * math.pi
    qdot = np.zeros((n, 7))
    qdot[:, 3] = amp * w * np.cos(w * t)
    cmd = np.zeros((n, 7))
    cmd[150:, 4] = 0.3  # one step of 0.3 rad/s at t = 1.5 s (inside the window)
    cmd[30:, 5] = 0.9   # a bigger one at t = 0.3 s, outside the window
    # joint 2 goes 0.02 rad below its lower limit once, outside the window: still counted
    q[10, 1] = arm.lower[1] - 0.02
    out = joint_extras(_run(t, q, qdot, cmd), arm, Window(1.0, 2.0))
    assert out["mean_joint_speeds"][3] == pytest.approx(2 * amp * w / math.pi, rel=2e-3)
    assert out["mean_joint_speeds"][0] == 0.0
    assert out["max_velocity_step"] == pytest.approx(0.3)
    assert out["limit_violation"] == pytest.approx(0.02)
    assert out["min_limit_margin"] == pytest.approx(-0.02)


def test_a_run_inside_its_limits_has_no_excursion_and_the_true_margin(arm) -> None:
    t = np.arange(0.0, 1.0, 0.01)
    q = np.tile(np.radians([0, -30, 0, 60, 0, 0, 0]), (len(t), 1))
    out = joint_extras(_run(t, q, np.zeros_like(q), np.zeros_like(q)), arm, Window())
    assert out["limit_violation"] == 0.0
    # nearest limit: joint 2 at -30 deg, limits [-60, 40] -> 30 deg; joint 4 at 60 in [0, 120]
    # -> 60; joint 5 at 0 in [-40, 40] -> 40; joint 1/3 at 0 in [-45, 45] -> 45
    assert out["min_limit_margin"] == pytest.approx(math.radians(30.0))
    assert out["max_velocity_step"] == 0.0
