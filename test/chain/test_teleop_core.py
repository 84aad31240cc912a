"""Teleop in the planner core (ROS-free): zero stamp = now, the stamp window, the first rejection
said once, the hold that bridges a keyboard's auto-repeat delay, the acceleration-limited ramp to
zero and the blend back to the eq 37 target stream (issue 11 item 3).

Reference values are written out here (eq 36 circle, eq 37 with its cap, the ramp
v(t) = max(0, v0 - a t) of a straight-line stop), not taken from the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.chain.planner_core import PlannerCore, PlannerOutput, PlannerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.chain.teleop import TeleopWindow
from hydroarm_control.model import ArmModel
from hydroarm_msgs_py.convert import EndpointVelocity, JointSample, TargetPoint
from test.nodes.reference import dh_tool_position, eq36, eq37

MS = 1_000_000
S = 1000 * MS
T = 10 * MS
DT = T / S
K_V, V_MAX, A_MAX = 1.5, 0.8, 1.0
NOW = 100 * S  # a node clock well past the stamp age limit, so stamp 0 is "from the past"


def _core(arm: ArmModel, **changes: object) -> PlannerCore:
    settings = dict(k_v=K_V, max_speed=V_MAX, teleop_timeout_ns=750 * MS,
                    target_timeout_ns=30 * MS, stamps=StampPolicy(500 * MS, 1000 * MS),
                    teleop_stream_timeout_ns=200 * MS,
                    teleop_window=TeleopWindow(1000 * MS, 500 * MS), max_acceleration=A_MAX)
    settings.update(changes)
    return PlannerCore(arm, PlannerSettings(**settings))  # type: ignore[arg-type]


def _js(arm: ArmModel, stamp: int) -> JointSample:
    return JointSample(stamp, arm.joint_names, np.array(arm.config.planner.start_joints),
                       np.zeros(arm.n))


def _twist(stamp: int, v: np.ndarray | list[float]) -> EndpointVelocity:
    return EndpointVelocity(stamp, np.asarray(v, dtype=float))


def _steps(arm: ArmModel, core: PlannerCore, start: int, end: int,
           twists: dict[int, np.ndarray] | None = None, stamp_zero: bool = True
           ) -> list[PlannerOutput]:
    """Joint states every 10 ms from `start` to `end` (excl.); a twist sent just before the step
    of each key of `twists` (received at that step's clock)."""
    out = []
    for t in range(start, end, T):
        if twists and t in twists:
            core.on_teleop(_twist(0 if stamp_zero else t, twists[t]), t, stamped=True)
        o = core.on_joint_state(_js(arm, t), t)
        assert o is not None
        out.append(o)
    return out


def _velocities(outs: list[PlannerOutput]) -> np.ndarray:
    return np.array([o.command.linear for o in outs])


# ---- stamps --------------------------------------------------------------------------------


def test_a_zero_stamp_twist_is_taken_as_now_and_moves_the_endpoint(arm: ArmModel) -> None:
    core = _core(arm, max_acceleration=float("inf"))
    core.on_teleop(_twist(0, [0.0, 0.1, 0.0]), NOW, stamped=True, topic="cmd_twist")
    out = core.on_joint_state(_js(arm, NOW), NOW)
    assert out is not None and out.source == "teleop"
    np.testing.assert_array_equal(out.command.linear, [0.0, 0.1, 0.0])
    assert core.counters["rejected"] == 0


def test_the_stamp_window_is_a_parameter_with_past_and_future_limits(arm: ArmModel) -> None:
    core = _core(arm)  # window [-1, +0.5] s
    for offset, ok in ((-900 * MS, True), (-1100 * MS, False), (400 * MS, True),
                       (600 * MS, False)):
        before = core.counters["rejected"]
        core.on_teleop(_twist(NOW + offset, [0.1, 0.0, 0.0]), NOW, stamped=True)
        assert (core.counters["rejected"] == before) == ok, offset
    assert core.counters["rejected/cmd_twist/stamp_past"] == 1
    assert core.counters["rejected/cmd_twist/stamp_future"] == 1
    wide = _core(arm, teleop_window=TeleopWindow(3000 * MS, 2000 * MS))
    for offset in (-2500 * MS, 1500 * MS):
        wide.on_teleop(_twist(NOW + offset, [0.1, 0.0, 0.0]), NOW, stamped=True)
    assert wide.counters["rejected"] == 0
    # The joint-state stamp check is not the teleop window: it still refuses a 1.5 s old state.
    assert wide.on_joint_state(_js(arm, NOW - 1500 * MS), NOW) is None
    assert wide.counters["rejected/joint_states/stamp_past"] == 1


def test_the_first_rejection_of_each_topic_and_reason_is_said_once_with_a_hint(
        arm: ArmModel) -> None:
    core = _core(arm)
    for _ in range(5):
        core.on_teleop(_twist(NOW - 5 * S, [0.1, 0.0, 0.0]), NOW, stamped=True)
        core.on_teleop(_twist(NOW + 5 * S, [0.1, 0.0, 0.0]), NOW, stamped=True)
        core.on_teleop(_twist(NOW - 5 * S, [0.1, 0.0, 0.0]), NOW, stamped=True, topic="cmd_vel")
        core.on_joint_state(_js(arm, NOW + 50 * S), NOW)
    assert core.counters["rejected"] == 20
    assert core.counters["rejected/cmd_twist/stamp_past"] == 5
    # One line per (topic, reason): cmd_twist past, cmd_twist future, cmd_vel past, joint_states.
    assert len(core.warnings) == 4
    teleop = [w for w in core.warnings if "cmd_twist" in w or "cmd_vel" in w]
    assert len(teleop) == 3
    assert all("stamp 0 is accepted as now" in w and "[-1, +0.5] s" in w for w in teleop)


def test_a_stamped_twist_on_cmd_vel_is_accepted_like_cmd_twist(arm: ArmModel) -> None:
    core = _core(arm, max_acceleration=float("inf"))
    core.on_teleop(_twist(0, [0.0, 0.0, -0.2]), NOW, stamped=True, topic="cmd_vel")
    out = core.on_joint_state(_js(arm, NOW), NOW)
    assert out.source == "teleop"
    np.testing.assert_array_equal(out.command.linear, [0.0, 0.0, -0.2])
    core.on_teleop(_twist(NOW + T - 3 * MS, [0.0, 0.1, 0.0]), NOW + T, stamped=True,
                   topic="cmd_vel")
    np.testing.assert_array_equal(core.on_joint_state(_js(arm, NOW + T), NOW + T).command.linear,
                                  [0.0, 0.1, 0.0])
    assert core.counters["rejected"] == 0


# ---- the hold ------------------------------------------------------------------------------


def test_a_held_key_does_not_stutter_and_its_release_stops_after_the_stream_timeout(
        arm: ArmModel) -> None:
    """teleop_twist_keyboard on a held key: one twist at the press, auto-repeat after 660 ms (the
    longest common delay) at 25 Hz, release at 2 s."""
    core = _core(arm, max_acceleration=float("inf"))
    v = np.array([0.2, 0.0, 0.0])
    press = NOW
    keys = {press: v} | {t: v for t in range(press + 660 * MS, press + 2 * S + 1, 40 * MS)}
    outs = _steps(arm, core, press, press + 3 * S, keys)
    last_key = max(keys)
    moving = [o.command.stamp_ns for o in outs if o.source == "teleop"]
    # Every step from the press to the release is teleop, none in between dropped out.
    assert moving == list(range(press, last_key + 200 * MS + 1, T))
    assert core.counters["teleop_timeouts"] == 1
    # A single tap holds for the full 0.75 s.
    tap = _core(arm, max_acceleration=float("inf"))
    outs = _steps(arm, tap, NOW, NOW + S, {NOW: v})
    assert [o.command.stamp_ns for o in outs if o.source == "teleop"] == \
        list(range(NOW, NOW + 750 * MS + 1, T))


# ---- the ramps -----------------------------------------------------------------------------


def test_the_stop_is_ramped_within_the_acceleration_limit_and_reaches_zero(
        arm: ArmModel) -> None:
    core = _core(arm)
    v0 = np.array([0.3, -0.4, 0.0])  # 0.5 m/s
    stream = {t: v0 for t in range(NOW, NOW + S, 30 * MS)}  # a 33 Hz stream for 1 s
    last = max(stream)
    outs = _steps(arm, core, NOW, NOW + 3 * S, stream)
    v = _velocities(outs)
    steps = np.linalg.norm(np.diff(v, axis=0), axis=1)
    assert steps.max() <= A_MAX * DT + 1e-12  # never faster than a_max dt per step
    # The ramp up: 0.5 m/s reached after 0.5 s at 1 m/s^2, not in one step.
    speed = np.linalg.norm(v, axis=1)
    np.testing.assert_allclose(speed[:51], np.minimum(np.arange(51) * A_MAX * DT, 0.5),
                               atol=1e-12)
    # The stop: the hold ends 200 ms after the last twist, then v = max(0, v0 - a t) along v0.
    stop = (last + 200 * MS - NOW) // T + 1  # first step after the hold
    expected = np.maximum(0.5 - A_MAX * DT * np.arange(1, len(v) - stop + 1), 0.0)
    np.testing.assert_allclose(speed[stop:], expected, atol=1e-12)
    np.testing.assert_allclose(v[stop:] @ (v0 / 0.5), speed[stop:], atol=1e-12)  # no swerve
    assert np.all(v[-50:] == 0.0)  # it reaches exactly zero and stays there
    assert all(o.ramped for o in outs[stop:stop + 49])
    # Without the limit (inf) the same stop is one step, the old behaviour.
    step = _velocities(_steps(arm, _core(arm, max_acceleration=float("inf")), NOW, NOW + 3 * S,
                              stream))
    assert np.linalg.norm(np.diff(step, axis=0), axis=1).max() == pytest.approx(0.5)


def test_a_changed_twist_is_ramped_too(arm: ArmModel) -> None:
    core = _core(arm)
    a, b = np.array([0.0, 0.3, 0.0]), np.array([0.0, -0.3, 0.0])
    twists = {t: a for t in range(NOW, NOW + S, 20 * MS)} | \
        {t: b for t in range(NOW + S, NOW + 2 * S, 20 * MS)}
    v = _velocities(_steps(arm, core, NOW, NOW + 2 * S, twists))
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() <= A_MAX * DT + 1e-12
    np.testing.assert_allclose(v[99], a, atol=1e-12)
    np.testing.assert_allclose(v[-1], b, atol=1e-12)  # reversed within 0.6 s at 1 m/s^2


def test_ending_teleop_blends_back_to_the_eq37_target_stream_continuously_and_capped(
        arm: ArmModel) -> None:
    """Targets on the eq 36 circle every step; teleop drives away; at its end the output must
    not step: it moves towards eq 37 at <= a_max, stays under the eq 37 cap, and is exactly
    eq 37 once it has caught up."""
    cfg = arm.config
    circle = cfg.planner.circle
    x_c = dh_tool_position(cfg, np.array(cfg.planner.start_joints))
    core = _core(arm)
    twist = np.array([0.0, 0.0, 0.6])  # away from the circle, against eq 37's pull
    outs, targets = [], []
    for t in range(NOW, NOW + 4 * S, T):
        targets.append(eq36(circle.center, circle.radius, circle.omega, (t - NOW) / S))
        core.on_target(TargetPoint(t, targets[-1]), t)
        if t < NOW + S and (t - NOW) % (30 * MS) == 0:
            core.on_teleop(_twist(0, twist), t, stamped=True)
        outs.append(core.on_joint_state(_js(arm, t), t))
    v = _velocities(outs)
    ref = np.array([eq37(K_V, V_MAX, x_t, x_c) for x_t in targets])
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() <= A_MAX * DT + 1e-12
    assert np.linalg.norm(v, axis=1).max() <= V_MAX + 1e-12
    end = next(k for k, o in enumerate(outs) if o.source != "teleop")
    assert end == 120  # the last twist at 0.99 s holds 200 ms (a stream)
    # At the end eq 37 is far from the teleop velocity: the old code stepped there.
    assert np.linalg.norm(ref[end] - twist) > 20 * A_MAX * DT
    assert outs[end].source == "target" and outs[end].ramped
    # Caught up: from then on exactly eq 37, the paper's law, and the core says so once.
    caught = next(k for k in range(end, len(outs)) if not outs[k].ramped)
    assert caught < len(outs) - 100
    np.testing.assert_allclose(v[caught:], ref[caught:], atol=1e-12)
    assert not any(o.ramped for o in outs[caught:]) and not core.ramping
    assert sum("ramp finished" in e for e in core.events) == 1


@pytest.mark.parametrize("value", [0.0, -1.0, "fast", 1000.0])
def test_the_acceleration_limit_is_read_and_validated_once_from_the_config(
        tmp_path, value: object) -> None:
    import yaml

    from hydroarm_control.model import ConfigError, default_config_path, load_config

    data = yaml.safe_load(default_config_path().read_text(encoding="utf-8"))
    assert load_config().planner.max_acceleration == data["planner"]["max_acceleration_m_s2"]
    data["planner"]["max_acceleration_m_s2"] = value
    path = tmp_path / "hydroarm.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError, match="planner.max_acceleration_m_s2"):
        load_config(path)
