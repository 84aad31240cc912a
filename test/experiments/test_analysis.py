"""The experiment-level figures of a run, against values written out by hand."""

from __future__ import annotations

import math
from dataclasses import MISSING, fields, replace

import numpy as np
import pytest

from hydroarm_control.bags.analysis import RunData, Window
from hydroarm_control.experiments.analysis import filtered_speed, joint_extras, velocity_ripple


def _run(t: np.ndarray, q: np.ndarray, qdot: np.ndarray, qdot_cmd: np.ndarray) -> RunData:
    """A RunData with joint states and setpoints; every other series empty."""
    given = dict(path="x", name="x", method="m", run_info={},
                 joint_names=tuple(f"joint{i}" for i in range(1, 8)), t_state=t, q=q,
                 qdot=qdot, endpoint=np.zeros((len(t), 3)), t_setpoint=t, q_setpoint=q,
                 qdot_setpoint=qdot_cmd)
    for f in fields(RunData):
        if f.name not in given and f.default is MISSING and f.default_factory is MISSING:
            given[f.name] = np.zeros((0, 3)) if f.name in ("xdot_cmd", "target") else np.zeros(0)
    return RunData(**given)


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


def test_velocity_ripple_finds_the_oscillating_joint_its_size_and_frequency(arm) -> None:
    t = np.arange(0.0, 10.0, 0.01)
    q = np.tile(np.radians([0, -30, 0, 60, 0, 0, 0]), (len(t), 1))
    qdot = np.zeros((len(t), 7))
    qdot[:, 1] = 0.3 * np.sin(0.5 * t)  # slow motion: no ripple
    qdot[:, 3] = 0.3 * np.sin(0.5 * t) + 0.2 * np.sin(2 * math.pi * 13.0 * t)
    rms, joint, hz = velocity_ripple(_run(t, q, qdot, qdot), Window(1.0, 9.0))
    assert joint == "joint4"
    assert hz == pytest.approx(13.0, abs=0.2)
    # a 0.2 rad/s sine has rms 0.2 / sqrt(2); minus its 25-sample moving average, whose gain at
    # 13 Hz is sin(pi f N dt) / (N sin(pi f dt)) (negative here: the residue adds)
    f, n, dt = 13.0, 25, 0.01
    gain = math.sin(math.pi * f * n * dt) / (n * math.sin(math.pi * f * dt))
    assert rms == pytest.approx(0.2 / math.sqrt(2) * abs(1 - gain), rel=0.01)


def test_filtered_speed_of_a_uniform_circle_is_r_omega_and_ignores_repeated_stamps() -> None:
    t = np.concatenate([[0.0, 0.0, 0.0], np.arange(0.01, 10.0, 0.01)])
    r, w = 0.4, 1.27
    pos = np.stack([np.zeros_like(t), 1.4 + r * np.cos(w * t), 1.4 + r * np.sin(w * t)], 1)
    # a 20 Hz, 2 mm ripple along the path does not count after the 0.3 s filter
    pos[:, 2] += 0.002 * np.sin(2 * math.pi * 20 * t)
    run = replace(_run(t, np.zeros((len(t), 7)), np.zeros((len(t), 7)), np.zeros((len(t), 7))),
                  endpoint=pos)
    speed = filtered_speed(run, Window(1.0, 9.0), 0.3)
    # a centred 0.3 s mean of a circle's velocity: |v| = R w sinc(w T / 2) (a 0.6 % shrink)
    x = w * 0.3 / 2
    assert speed == pytest.approx(r * w * math.sin(x) / x, rel=2e-3)
