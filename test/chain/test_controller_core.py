"""Valve controller core: PID pairing by stamp, dt from stamps, null rules, nothing non-finite."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hydroarm_control.chain.controller_core import ControllerCore, ControllerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.model import ArmModel, load_config
from hydroarm_control.safety import EnvelopeLimits
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py.convert import JointSample, JointSetpoint

MS = 1_000_000
T = 10 * MS
NAMES = tuple(f"joint{i}" for i in range(1, 8))


class RecordingPid:
    """A stand-in PID: u = 0.5 (q_set - q) + 0.1 qdot_set, recording every call's dt."""

    def __init__(self, output: np.ndarray | None = None) -> None:
        self.dts: list[float] = []
        self.resets = 0
        self.output = output

    def update(self, q_set, qdot_set, q, qdot, dt):
        self.dts.append(dt)
        if self.output is not None:
            return self.output
        return 0.5 * (np.asarray(q_set) - np.asarray(q)) + 0.1 * np.asarray(qdot_set)

    def reset(self) -> None:
        self.resets += 1


def _core(pid, **kw) -> ControllerCore:
    s = dict(period=0.01, max_gap=0.05, stale_timeout_ns=50 * MS, setpoint_timeout_ns=100 * MS,
             stamps=StampPolicy(500 * MS, 1000 * MS))
    s.update(kw)
    return ControllerCore(NAMES, pid, ControllerSettings(**s))


def _js(t: int, q: float = 0.0) -> JointSample:
    return JointSample(t, NAMES, np.full(7, q), np.zeros(7))


def _sp(t: int, q: float = 0.1, v: float = 0.2) -> JointSetpoint:
    return JointSetpoint(t, NAMES, np.full(7, q), np.full(7, v))


def test_the_valve_command_is_the_pid_of_the_pair_with_the_same_stamp() -> None:
    pid = RecordingPid()
    core = _core(pid)
    assert core.on_joint_state(_js(T, 0.05), T) is None
    out = core.on_setpoint(_sp(T), T)
    assert out is not None and out.reason == "pid" and out.command.stamp_ns == T
    np.testing.assert_allclose(out.command.opening, 0.5 * (0.1 - 0.05) + 0.1 * 0.2)
    # Setpoint first, state second works the same.
    assert core.on_setpoint(_sp(2 * T), 2 * T) is None
    out = core.on_joint_state(_js(2 * T, 0.05), 2 * T)
    assert out is not None and out.command.stamp_ns == 2 * T


def test_the_pid_dt_is_the_stamp_difference_and_a_gap_resets_it() -> None:
    pid = RecordingPid()
    core = _core(pid)
    for t in (T, 2 * T, 4 * T, 14 * T):  # 10 ms, 20 ms, then a 100 ms gap (> max_gap 50 ms)
        core.on_joint_state(_js(t), t)
        core.on_setpoint(_sp(t), t)
    assert pid.dts == pytest.approx([0.01, 0.01, 0.02, 0.01])
    assert pid.resets == 1


def test_commands_are_clipped_to_the_valve_range_and_non_finite_pid_output_nulls() -> None:
    # (the valve rate limit of the safety envelope is test/safety's subject: off here)
    fast = replace(EnvelopeLimits.from_config(load_config()), valve_rate=1e9)
    core = _core(RecordingPid(output=np.array([3.0, -2.0, 0.5, 0, 0, 0, 0])), envelope=fast)
    core.on_joint_state(_js(T), T)
    out = core.on_setpoint(_sp(T), T)
    np.testing.assert_array_equal(out.command.opening, [1.0, -1.0, 0.5, 0, 0, 0, 0])
    bad = RecordingPid(output=np.array([np.nan, 0, 0, 0, 0, 0, 0]))
    core = _core(bad)
    core.on_joint_state(_js(T), T)
    out = core.on_setpoint(_sp(T), T)
    assert out.reason == "non_finite" and bad.resets == 1
    np.testing.assert_array_equal(out.command.opening, np.zeros(7))
    assert core.counters["non_finite_outputs"] == 1


def test_a_hold_setpoint_nulls_the_valves_and_resets_the_pid() -> None:
    pid = RecordingPid()
    core = _core(pid)
    core.on_joint_state(_js(T), T)
    out = core.on_setpoint(JointSetpoint.hold_at(T, NAMES), T)
    assert out.reason == "hold" and pid.resets == 1 and not pid.dts
    np.testing.assert_array_equal(out.command.opening, np.zeros(7))


def test_stale_joint_states_null_the_valves_once_logged_and_counted() -> None:
    core = _core(RecordingPid())
    core.on_joint_state(_js(T), T)
    core.on_setpoint(_sp(T), T)
    assert core.check_stale(T + 40 * MS) is None
    out = core.check_stale(T + 60 * MS)
    assert out is not None and out.reason == "stale_joint_state"
    np.testing.assert_array_equal(out.command.opening, np.zeros(7))
    assert core.check_stale(T + 80 * MS).reason == "stale_joint_state"  # stays null
    assert core.counters["stale_joint_states"] == 1
    assert sum("valves to null" in e for e in core.events) == 1
    assert core.stale_reason == "stale_joint_state"
    # A paired step whose state is already old is nulled too.
    late = _core(RecordingPid())
    late.on_joint_state(_js(T), T + 70 * MS)
    assert late.on_setpoint(_sp(T), T + 70 * MS).reason == "stale_joint_state"


def test_setpoints_stopping_null_the_valves_but_never_before_the_first_one() -> None:
    core = _core(RecordingPid())
    core.on_joint_state(_js(T), T)
    assert core.check_stale(T + 30 * MS) is None  # no setpoint yet: wait, do not null
    core.on_setpoint(_sp(T), T)
    for k in range(2, 20):
        core.on_joint_state(_js(k * T), k * T)  # states keep coming, setpoints do not
    out = core.check_stale(19 * T)
    assert out is not None and out.reason == "stale_setpoint"


def test_the_real_pid_through_the_core_stays_in_range_over_random_inputs(arm: ArmModel) -> None:
    core = ControllerCore(arm.joint_names, JointPid.from_config(arm.config, arm),
                          ControllerSettings(0.01, 0.05, 50 * MS, 100 * MS,
                                             StampPolicy(500 * MS, 1000 * MS)))
    rng = np.random.default_rng(3)
    for k in range(1, 200):
        t = k * T
        q = arm.random_configuration(rng)
        core.on_joint_state(JointSample(t, arm.joint_names, q, rng.normal(0, 1, 7)), t)
        out = core.on_setpoint(JointSetpoint(t, arm.joint_names, q + rng.normal(0, 0.3, 7),
                                             rng.normal(0, 1, 7)), t)
        if out is None:  # a random jump the safety envelope refused: counted, never used
            assert core.counters["rejected"] > 0
            continue
        u = out.command.opening
        assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)


def test_setpoints_waiting_for_their_states_are_answered_and_orphans_counted() -> None:
    core = _core(RecordingPid())
    for k in (1, 2, 3):
        assert core.on_setpoint(_sp(k * T), k * T) is None
    assert core.on_joint_state(_js(2 * T), 3 * T).command.stamp_ns == 2 * T  # 1 never came
    assert core.on_joint_state(_js(3 * T), 3 * T).command.stamp_ns == 3 * T
    assert core.counters["unpaired_setpoints"] == 1


def test_after_a_fault_every_step_is_null_and_the_pid_is_never_asked_again() -> None:
    pid = RecordingPid()
    core = _core(pid)
    core.on_joint_state(_js(T, 0.05), T)
    assert np.any(core.on_setpoint(_sp(T), T).command.opening)
    calls = len(pid.dts)
    now = core.fault("a callback raised RuntimeError: bug", T + 3 * MS)
    assert now.reason == "fault" and now.command.stamp_ns == T + 3 * MS
    assert not np.any(now.command.opening)
    for k in range(2, 12):  # fresh, valid pairs: still null (latched), the PID untouched
        core.on_joint_state(_js(k * T, 0.05), k * T)
        out = core.on_setpoint(_sp(k * T), k * T)
        assert out is not None and out.reason == "fault" and out.command.stamp_ns == k * T
        assert not np.any(out.command.opening)
    assert len(pid.dts) == calls and pid.resets >= 1
    assert core.fault_reason is not None and "bug" in core.fault_reason
    assert sum("latched" in e for e in core.events) == 1  # said once
