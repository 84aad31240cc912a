"""The safety envelope's pieces and the valve controller core with it (issue 12, item 1).

Bounds are computed here from config/hydroarm.yaml (`safety:`, joint and velocity limits) and
compared with what the checks decide over many random inputs; the injections of the issue run
through the real PID: the valve commands are bit-identical to the run without them.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hydroarm_control.chain.controller_core import ControllerCore, ControllerSettings
from hydroarm_control.chain.errors import StampError
from hydroarm_control.chain.stamps import StampGuard, StampPolicy
from hydroarm_control.model import ArmModel, load_config
from hydroarm_control.safety import (
    EnvelopeLimits,
    EnvelopeViolation,
    SetpointCheck,
    StateCheck,
    ValveRateLimiter,
)
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py.convert import ConversionError, JointSample, JointSetpoint

MS = 1_000_000
T = 10 * MS
CFG = load_config()
LIM = EnvelopeLimits.from_config(CFG)
LO, HI = np.array(CFG.lower_limits), np.array(CFG.upper_limits)
V = np.array([j.velocity_limit for j in CFG.joints])


def test_the_envelope_is_the_config_section_in_si() -> None:
    s = CFG.safety
    assert s.state_position_margin == pytest.approx(np.radians(2.0))
    assert s.valve_rate == 80.0
    assert LIM.lower == CFG.lower_limits and LIM.velocity_limit == tuple(V)
    np.testing.assert_allclose(ArmModel(CFG).acceleration_limits,
                               np.radians([300, 300, 300, 300, 450, 450, 600]))


def test_state_check_accepts_exactly_what_the_written_out_bounds_allow() -> None:
    rng = np.random.default_rng(1)
    margin = LIM.state_position_margin
    vmax = LIM.state_velocity_scale * V
    for _ in range(2000):
        check = StateCheck(LIM, 5 * T)
        q0 = rng.uniform(LO, HI)
        check.check(0, q0, np.zeros(7))
        check.commit(0, q0)
        q = q0 + rng.normal(0, 0.03, 7) * rng.choice([0.1, 1.0, 10.0])
        qd = rng.normal(0, 1.0, 7) * rng.choice([0.3, 3.0])
        dt = rng.choice([1, 2, 5]) * T
        ok = (np.all(q >= LO - margin) and np.all(q <= HI + margin)
              and np.all(np.abs(qd) <= vmax)
              and np.all(np.abs(q - q0) <= vmax * dt * 1e-9 + LIM.state_jump_margin))
        try:
            check.check(dt, q, qd)
            accepted = True
        except EnvelopeViolation as err:
            accepted = False
            assert err.reason in ("state_position", "state_velocity", "state_jump")
        assert accepted == ok


def test_a_rejected_state_is_not_the_baseline_and_the_baseline_expires() -> None:
    check = StateCheck(LIM, 5 * T)
    q = (LO + HI) / 2
    check.check(0, q, np.zeros(7))
    check.commit(0, q)
    far = q + np.radians(20.0)
    with pytest.raises(EnvelopeViolation, match="state_jump"):
        check.check(T, far, np.zeros(7))
    check.check(T, q, np.zeros(7))  # the real one after the rejected one is fine
    check.commit(T, q)
    check.check(T + 6 * T, far, np.zeros(7))  # after the horizon: judged on the limits alone
    with pytest.raises(EnvelopeViolation, match="state_position"):
        check.check(2 * T, np.full(7, 1e300), np.zeros(7))
    with pytest.raises(EnvelopeViolation, match="state_position"):
        check.check(2 * T, np.full(7, np.nan), np.zeros(7))


def test_setpoints_must_be_reachable_from_the_previous_one_or_from_where_the_arm_is() -> None:
    check = SetpointCheck(LIM, 5 * T)
    q = (LO + HI) / 2
    check.check(0, q, np.zeros(7))
    check.commit(0, q)
    allowed = LIM.setpoint_rate_scale * V * 0.01 + LIM.setpoint_rate_margin
    check.check(T, q + 0.99 * allowed, np.zeros(7))
    with pytest.raises(EnvelopeViolation, match="setpoint_rate"):
        check.check(T, q + 1.01 * allowed, np.zeros(7))
    # The optimizer's resync: the setpoint jumps to where the arm is (measured) - accepted.
    measured = q + np.radians(12.0)
    check.check(T, measured + 0.5 * allowed, np.zeros(7), (T, measured), 0.01)
    with pytest.raises(EnvelopeViolation, match="setpoint_position"):
        check.check(T, np.full(7, 10.0), np.zeros(7), (T, measured), 0.01)
    with pytest.raises(EnvelopeViolation, match="setpoint_velocity"):
        check.check(T, q, 2.0 * V)


def test_the_valve_rate_limit_is_the_clip_of_the_step_and_null_passes_at_once() -> None:
    rng = np.random.default_rng(2)
    lim = ValveRateLimiter(7, 80.0)
    prev = np.zeros(7)
    for _ in range(3000):
        if rng.random() < 0.05:
            u = np.zeros(7)
        else:
            u = rng.uniform(-1, 1, 7)
        dt = rng.choice([0.001, 0.01, 0.05])
        out = lim.limit(u, dt)
        expected = u if not np.any(u) else np.clip(u, prev - 80.0 * dt, prev + 80.0 * dt)
        np.testing.assert_array_equal(out, expected)
        assert np.all(np.abs(out - prev) <= 80.0 * dt + 1e-12) or not np.any(u)
        prev = out


def _core(arm: ArmModel) -> ControllerCore:
    return ControllerCore(arm.joint_names, JointPid.from_config(arm.config, arm),
                          ControllerSettings(0.01, 0.05, 50 * MS, 100 * MS,
                                             StampPolicy(500 * MS, 1000 * MS), LIM))


def _holding_run(arm: ArmModel, inject: str | None) -> tuple[list[np.ndarray], ControllerCore]:
    """50 lock-step steps of an arm holding q0, the injection sent before each real message."""
    core = _core(arm)
    names = arm.joint_names
    q0 = np.array(CFG.planner.start_joints)
    out = []
    for k in range(1, 51):
        t = k * T
        if inject == "setpoint" and 10 <= k < 40:
            assert core.on_setpoint(JointSetpoint(t, names, np.full(7, 10.0), np.zeros(7)),
                                    t - T) is None
        if inject == "state" and 10 <= k < 40:
            assert core.on_joint_state(JointSample(t, names, np.full(7, 1e300), np.zeros(7)),
                                       t - T) is None
        if inject == "jump" and 10 <= k < 40:
            core.on_joint_state(JointSample(t, names, q0 + np.radians(15.0), np.zeros(7)), t - T)
        q = q0 + 1e-4 * np.sin(k)  # a little measured drift
        core.on_joint_state(JointSample(t, names, q, np.zeros(7)), t)
        res = core.on_setpoint(JointSetpoint(t, names, q0, np.zeros(7)), t)
        assert res is not None
        out.append(res.command.opening)
    return out, core


@pytest.mark.parametrize("inject, key", [
    ("setpoint", "rejected/joint_setpoint/setpoint_position"),
    ("state", "rejected/joint_states/state_position"),
    ("jump", "rejected/joint_states/state_jump"),
])
def test_injections_stamped_for_the_next_step_change_no_valve_command(
        arm: ArmModel, inject: str, key: str) -> None:
    clean, _ = _holding_run(arm, None)
    dirty, core = _holding_run(arm, inject)
    np.testing.assert_array_equal(np.array(dirty), np.array(clean))
    assert core.counters[key] == 30
    lines = [e for e in core.events if "rejected" in e]
    assert len(lines) == 1 and key.split("/")[-1] in lines[0]


def test_a_valve_command_never_moves_faster_than_the_rate_limit(arm: ArmModel) -> None:
    core = _core(arm)
    names = arm.joint_names
    q0 = np.array(CFG.planner.start_joints)
    core.on_joint_state(JointSample(T, names, q0, np.zeros(7)), T)
    # A 3 deg step in the setpoint (within the rate check's reach of the measured position is
    # not needed: the first setpoint has no baseline): the PID wants far more than 0.8 per step.
    target = q0 + np.radians(3.0) * np.sign(np.arange(7) % 2 - 0.5)
    first = core.on_setpoint(JointSetpoint(T, names, target, np.zeros(7)), T)
    assert np.max(np.abs(first.command.opening)) == pytest.approx(80.0 * 0.01)
    assert core.counters["valve_rate_limited"] == 1


def test_an_early_stamp_cannot_make_the_real_stream_look_old() -> None:
    policy = StampPolicy(500 * MS, 1000 * MS, max_lead_ns=50 * MS)
    guard = StampGuard(policy)
    for k in range(1, 10):
        assert guard.check(k * T, k * T) is False
    assert guard.check(9 * T + 400 * MS, 9 * T) is False  # accepted (wall time: skew allowed)
    for k in range(10, 60):  # ... but the real stream goes on at once: recovery in 0 periods
        assert guard.check(k * T, k * T) is False
    with pytest.raises(StampError, match="stamp_past"):
        guard.check(5 * T, 60 * T)
    sim = StampGuard(replace(policy, reject_ahead=True))
    sim.check(T, T)
    with pytest.raises(StampError, match="stamp_future"):
        sim.check(T + 400 * MS, T)  # on the step clock it is not a current message
    assert sim.check(2 * T, T) is False  # one period ahead of the clock is (lock-step race)
    # Without the lead bound (today's newest-wins) the real stream is refused for 0.4 s:
    old = StampGuard(StampPolicy(500 * MS, 1000 * MS, max_lead_ns=None))
    old.check(T, T)
    old.check(T + 400 * MS, T)
    with pytest.raises(StampError, match="stamp_past"):
        old.check(2 * T, 2 * T)


@pytest.mark.parametrize("value", [1e300, -1e300, 1e4])
def test_absurd_targets_and_twists_are_counted_rejections_not_a_silent_zero(
        arm: ArmModel, value: float) -> None:
    from geometry_msgs.msg import PointStamped, TwistStamped

    from hydroarm_control.chain.planner_core import PlannerCore, PlannerSettings
    from hydroarm_msgs_py.convert import EndpointVelocity, TargetPoint

    point = PointStamped()
    point.header.frame_id = "base_link"
    point.point.x = value
    twist = TwistStamped()
    twist.header.frame_id = "base_link"
    twist.twist.linear.y = value
    for make, msg in ((TargetPoint.from_msg, point), (EndpointVelocity.from_msg, twist)):
        with pytest.raises(ConversionError) as err:
            make(msg)
        assert err.value.reason == "out_of_range"
    # and the planner counts it and says so once (the node routes every ConversionError here)
    core = PlannerCore(arm, PlannerSettings(
        k_v=1.0, max_speed=1.0, teleop_timeout_ns=200 * MS, target_timeout_ns=30 * MS,
        stamps=StampPolicy(500 * MS, 1000 * MS)))
    for _ in range(3):
        with pytest.raises(ConversionError) as err:
            TargetPoint.from_msg(point)
        core.reject("target_point", err.value)
    assert core.counters["rejected/target_point/out_of_range"] == 3
    assert len([e for e in core.warnings if "out_of_range" in e]) == 1


def test_the_plant_input_applies_a_valve_step_no_faster_than_the_configured_rate() -> None:
    from hydroarm_msgs_py.convert import ValveCommand
    from hydroarm_sim.lockstep import LockstepSettings, PlantStepper
    from hydroarm_sim.plant import HydraulicArmPlant

    names = CFG.joint_names
    applied: list[np.ndarray] = []

    class Recording:  # the real plant, recording what it is given
        def __init__(self) -> None:
            self.plant = HydraulicArmPlant.from_config()

        def reset(self, q0=None):
            return self.plant.reset(q0)

        def step(self, u, dt):
            applied.append(np.array(u))
            return self.plant.step(u, dt)

    rate = CFG.safety.valve_rate
    stepper = PlantStepper(Recording(), names, LockstepSettings(T, None, valve_rate=rate),
                           CFG.planner.start_joints)
    wanted = [np.full(7, 1.0)] * 3 + [np.zeros(7)] + [np.full(7, -0.3)] * 2
    for k, u in enumerate(wanted):
        assert stepper.on_command(ValveCommand(k * T, names, u)) == "stepped"
    step = rate * 0.01
    expected, prev = [], np.zeros(7)
    for u in wanted:  # written out: the clip of the step, null at once
        prev = u.copy() if not np.any(u) else np.clip(u, prev - step, prev + step)
        expected.append(prev)
    np.testing.assert_allclose(np.array(applied), np.array(expected))
    assert stepper.counters["valve_rate_limited"] == 1 and len(stepper.events) == 1


def test_every_restart_and_resume_starts_from_the_measured_joint_velocity(arm: ArmModel) -> None:
    """Item 6: the resolver's `previous` (warm start, smoothing, the acceleration limit relative
    to it) after a start, a resume, a hold, a method change or a gap is the measured velocity."""
    from hydroarm_control.chain.optimizer_core import OptimizerCore, OptimizerSettings
    from hydroarm_control.resolution import ResolutionParams
    from hydroarm_control.resolution import registry as reg
    from hydroarm_msgs_py.convert import EndpointVelocity

    seen: list[np.ndarray | None] = []
    base = reg.get_method("pseudo_inverse")

    class Spy:
        name = "spy_previous"

        def solve(self, model, q, xdot, params, previous=None, *rest):
            seen.append(None if previous is None else np.array(previous))
            return base.solve(model, q, xdot, params, previous, *rest)

    if "spy_previous" not in reg.methods():
        reg.register(Spy())
    core = OptimizerCore(arm, "spy_previous", ResolutionParams.from_config(arm.config),
                         OptimizerSettings(period=0.01, resync_threshold=np.radians(10.0),
                                           limit_margin=np.radians(1.0), halt_manipulability=0.0,
                                           joint_state_timeout_ns=50 * MS,
                                           command_timeout_ns=200 * MS,
                                           stamps=StampPolicy(500 * MS, 1000 * MS)))
    q0 = np.array(CFG.planner.start_joints)
    rng = np.random.default_rng(4)
    measured: dict[int, np.ndarray] = {}

    def step(k: int) -> None:
        t = k * T
        measured[t] = rng.normal(0.0, 0.2, 7)
        core.on_joint_state(JointSample(t, arm.joint_names, q0, measured[t]), t)
        core.on_command(EndpointVelocity(t, np.array([0.0, 0.05, 0.0])), t)

    step(1)  # start
    np.testing.assert_array_equal(seen[-1], measured[T])
    step(2)  # running: the previous command
    assert not np.array_equal(seen[-1], measured[2 * T])
    core.pause(True)
    step(3)  # paused: no solve
    core.pause(False)
    step(4)
    np.testing.assert_array_equal(seen[-1], measured[4 * T])
    core.set_method("spy_previous")
    step(5)
    np.testing.assert_array_equal(seen[-1], measured[5 * T])
    step(20)  # a 150 ms gap in the command stream (the planner restarted)
    np.testing.assert_array_equal(seen[-1], measured[20 * T])
