"""The topic contract's converters: every record round-trips, and bad messages are rejected with
a countable reason (hydroarm_msgs_py.convert)."""

from __future__ import annotations

import array
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, Twist, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Int8

from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    REASONS,
    ChamberPressures,
    ConversionError,
    EndpointVelocity,
    FlowEstimate,
    HpsState,
    JointSample,
    JointSetpoint,
    TargetPoint,
    TargetSchedule,
    ValveCommand,
    chamber_names,
    clock_from_msg,
    clock_msg,
    health_msg,
    health_values,
    ns_to_stamp,
    seconds_to_ns,
    stamp_to_ns,
    status_from_msg,
    status_msg,
)
from hydroarm_msgs_py.status import Status

NAMES = tuple(f"joint{i}" for i in range(1, 8))
RNG = np.random.default_rng(4)


def _vec(n: int = 7, scale: float = 1.0) -> np.ndarray:
    return RNG.normal(0.0, scale, n)


def _stamp() -> int:
    return int(RNG.integers(0, 10**12))


def _reasons(excinfo: pytest.ExceptionInfo[ConversionError]) -> str:
    assert excinfo.value.reason in REASONS
    return excinfo.value.reason


# ---- time ---------------------------------------------------------------------------------


def test_stamps_round_trip_exactly_through_builtin_time_for_many_values() -> None:
    for ns in [0, 1, 999_999_999, 1_000_000_000, 10_000_000 * 4001, *RNG.integers(0, 2**40, 200)]:
        stamp = ns_to_stamp(int(ns))
        assert stamp.sec * 1_000_000_000 + stamp.nanosec == ns
        assert stamp_to_ns(stamp) == ns


def test_k_times_period_in_seconds_lands_on_exact_nanoseconds() -> None:
    # The lock-step clock is k * T; every node must compute the same integer from the seconds.
    for k in range(0, 5000, 7):
        assert seconds_to_ns(k * 0.01) == k * 10_000_000


def test_negative_or_malformed_stamps_are_bad_stamps() -> None:
    from builtin_interfaces.msg import Time

    with pytest.raises(ConversionError) as e:
        stamp_to_ns(Time(sec=-1, nanosec=0))
    assert _reasons(e) == "bad_stamp"
    with pytest.raises(ConversionError) as e:
        stamp_to_ns(Time(sec=1, nanosec=1_000_000_000))
    assert _reasons(e) == "bad_stamp"
    with pytest.raises(ConversionError):
        seconds_to_ns(math.nan)


# ---- JointState-based records -------------------------------------------------------------


def test_joint_sample_round_trips_with_and_without_effort() -> None:
    for _ in range(50):
        s = JointSample(_stamp(), NAMES, _vec(), _vec(), _vec(scale=100.0))
        assert JointSample.from_msg(s.to_msg(), NAMES) == s
        s2 = JointSample(_stamp(), NAMES, _vec(), _vec())
        back = JointSample.from_msg(s2.to_msg(), NAMES)
        assert back == s2 and back.effort is None


def test_joint_sample_reorders_a_permuted_message_by_name() -> None:
    q, v, e = _vec(), _vec(), _vec()
    perm = RNG.permutation(7)
    msg = JointState()
    msg.header.stamp = ns_to_stamp(5)
    msg.name = [NAMES[i] for i in perm]
    msg.position = array.array("d", q[perm])
    msg.velocity = array.array("d", v[perm])
    msg.effort = array.array("d", e[perm])
    s = JointSample.from_msg(msg, NAMES)
    np.testing.assert_array_equal(s.position, q)
    np.testing.assert_array_equal(s.velocity, v)
    np.testing.assert_array_equal(s.effort, e)
    assert s.names == NAMES and s.stamp_ns == 5


def _js(names: list[str],
        pos: list[float],
        vel: list[float],
        eff: list[float] | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(1)
    msg.name = names
    msg.position = array.array("d", pos)
    msg.velocity = array.array("d", vel)
    msg.effort = array.array("d", eff or [])
    return msg


@pytest.mark.parametrize(("names", "pos", "vel", "reason"), [
    (list(NAMES), [0.0] * 6, [0.0] * 7, "wrong_length"),
    (list(NAMES), [0.0] * 7, [0.0] * 8, "wrong_length"),
    (list(NAMES), [0.0] * 6 + [math.nan], [0.0] * 7, "non_finite"),
    (list(NAMES), [0.0] * 7, [math.inf] + [0.0] * 6, "non_finite"),
    (list(NAMES[:6]) + ["elbow"], [0.0] * 7, [0.0] * 7, "unknown_joint"),
    (list(NAMES[:6]), [0.0] * 6, [0.0] * 6, "missing_joint"),
    (list(NAMES[:6]) + ["joint1"], [0.0] * 7, [0.0] * 7, "duplicate_joint"),
])
def test_joint_sample_rejects_bad_messages_with_a_reason(
        names: list[str], pos: list[float], vel: list[float], reason: str) -> None:
    with pytest.raises(ConversionError) as e:
        JointSample.from_msg(_js(names, pos, vel), NAMES)
    assert _reasons(e) == reason


def test_joint_sample_rejects_effort_of_the_wrong_length() -> None:
    with pytest.raises(ConversionError) as e:
        JointSample.from_msg(_js(list(NAMES), [0.0] * 7, [0.0] * 7, [1.0] * 3), NAMES)
    assert _reasons(e) == "wrong_length"


def test_joint_setpoint_round_trips_and_a_hold_is_empty_position_zero_velocity() -> None:
    for _ in range(30):
        sp = JointSetpoint(_stamp(), NAMES, _vec(), _vec())
        assert JointSetpoint.from_msg(sp.to_msg(), NAMES) == sp
    hold = JointSetpoint.hold_at(7, NAMES)
    msg = hold.to_msg()
    assert len(msg.position) == 0 and list(msg.velocity) == [0.0] * 7
    back = JointSetpoint.from_msg(msg, NAMES)
    assert back.hold and back == hold
    with pytest.raises(ConversionError) as e:
        JointSetpoint(1, NAMES, None, np.ones(7))
    assert _reasons(e) == "bad_value"


def test_valve_command_round_trips_and_refuses_out_of_range_or_nan_openings() -> None:
    for _ in range(30):
        u = RNG.uniform(-1.0, 1.0, 7)
        cmd = ValveCommand(_stamp(), NAMES, u)
        msg = cmd.to_msg()
        assert list(msg.effort) == list(u)
        assert ValveCommand.from_msg(msg, NAMES) == cmd
    for bad, reason in (([1.5] + [0.0] * 6, "out_of_range"), ([math.nan] + [0.0] * 6,
                                                               "non_finite")):
        with pytest.raises(ConversionError) as e:
            ValveCommand(1, NAMES, bad)
        assert _reasons(e) == reason
        msg = JointState()
        msg.name = list(NAMES)
        msg.effort = array.array("d", bad)
        with pytest.raises(ConversionError) as e:
            ValveCommand.from_msg(msg, NAMES)
        assert _reasons(e) == reason
    np.testing.assert_array_equal(ValveCommand.null(3, NAMES).opening, np.zeros(7))


def test_chamber_pressures_round_trip_with_a_and_b_names() -> None:
    p = RNG.uniform(0.0, 12e6, (7, 2))
    cp = ChamberPressures(_stamp(), NAMES, p)
    msg = cp.to_msg()
    assert list(msg.name) == chamber_names(NAMES)
    assert msg.name[:2] == ["joint1/a", "joint1/b"]
    assert list(msg.effort)[:2] == [p[0, 0], p[0, 1]]
    assert ChamberPressures.from_msg(msg, NAMES) == cp
    msg.name = list(reversed(msg.name))
    msg.effort = array.array("d", list(reversed(msg.effort)))
    np.testing.assert_array_equal(ChamberPressures.from_msg(msg, NAMES).pressures, p)


# ---- geometry_msgs-based records ----------------------------------------------------------


def test_target_point_round_trips_and_checks_the_frame() -> None:
    for _ in range(30):
        tp = TargetPoint(_stamp(), _vec(3))
        assert TargetPoint.from_msg(tp.to_msg()) == tp
    msg = TargetPoint(1, [1.0, 2.0, 3.0]).to_msg()
    msg.header.frame_id = ""
    assert TargetPoint.from_msg(msg).frame_id == topics.BASE_FRAME  # empty means the base
    msg.header.frame_id = "tool0"
    with pytest.raises(ConversionError) as e:
        TargetPoint.from_msg(msg)
    assert _reasons(e) == "wrong_frame"
    bad = PointStamped()
    bad.point.y = math.inf
    with pytest.raises(ConversionError) as e:
        TargetPoint.from_msg(bad)
    assert _reasons(e) == "non_finite"


def test_endpoint_velocity_round_trips_and_plain_twists_take_the_given_stamp() -> None:
    for _ in range(30):
        ev = EndpointVelocity(_stamp(), _vec(3))
        assert EndpointVelocity.from_msg(ev.to_msg()) == ev
    tw = Twist()
    tw.linear.x, tw.linear.z = 0.1, -0.2
    ev = EndpointVelocity.from_twist(tw, 42)
    assert ev.stamp_ns == 42
    np.testing.assert_array_equal(ev.linear, [0.1, 0.0, -0.2])
    ts = TwistStamped()
    ts.twist.angular.z = math.nan  # NaN anywhere in the message is refused
    with pytest.raises(ConversionError) as e:
        EndpointVelocity.from_msg(ts)
    assert _reasons(e) == "non_finite"


# ---- DiagnosticArray-based records --------------------------------------------------------


def _flow_estimate(stamp: int) -> FlowEstimate:
    floats = dict(zip(("demand_flow_before", "demand_flow_after", "q_f", "q_max", "q_leak", "k_n",
                       "scale"), RNG.uniform(0, 1e-3, 7), strict=True))
    return FlowEstimate(stamp_ns=stamp, method="flow_optimization", **floats,
                        saturated=bool(RNG.integers(2)), compute_time=float(RNG.uniform(0, 1e-3)),
                        manipulability=float(RNG.uniform(0, 2)), fallback=bool(RNG.integers(2)),
                        joint_names=NAMES, joint_flows=RNG.uniform(0, 1e-4, 7))


def test_flow_estimate_round_trips_and_carries_every_contract_key() -> None:
    for _ in range(30):
        fe = _flow_estimate(_stamp())
        msg = fe.to_msg()
        assert len(msg.status) == 1
        keys = [kv.key for kv in msg.status[0].values]
        assert keys[:len(topics.FLOW_ESTIMATE_KEYS)] == list(topics.FLOW_ESTIMATE_KEYS)
        assert keys[len(topics.FLOW_ESTIMATE_KEYS):] == [f"joint_flow/{n}" for n in NAMES]
        values = {kv.key: kv.value for kv in msg.status[0].values}
        assert values["saturated"] in ("true", "false")
        assert float(values["k_n"]) == fe.k_n  # repr(float) is exact
        assert FlowEstimate.from_msg(msg, NAMES) == fe
        assert FlowEstimate.from_msg(msg) == fe  # joint names from the keys


def test_flow_estimate_parses_keys_in_any_order_and_is_keyword_only() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        fe = _flow_estimate(_stamp())
        msg = fe.to_msg()
        values = list(msg.status[0].values)
        msg.status[0].values = [values[i] for i in rng.permutation(len(values))]
        assert FlowEstimate.from_msg(msg, NAMES) == fe
    with pytest.raises(TypeError):
        FlowEstimate(1, "x", 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, False, 0.0, 0.0, False,  # type: ignore[misc]
                     NAMES, np.zeros(7))


def test_flow_estimate_from_a_resolution_carries_its_numbers_and_the_supply(arm) -> None:
    from hydroarm_control.resolution import resolve

    rng = np.random.default_rng(6)
    distinct = 0  # steps whose k_n and scale differ, so the test tells the two apart
    for method in ("anti_saturation_flow_optimization", "optimal", "pseudo_inverse") * 4:
        q = arm.random_configuration(rng)
        res = resolve(arm, q, rng.normal(0.0, 0.5, 3), method,
                      previous=rng.normal(0.0, 0.1, 7))  # the acceleration box: task_scale < 1
        distinct += res.flow_scale != res.scale
        fe = FlowEstimate.from_resolution(res, stamp_ns=7, q_f=2e-4, q_max=3e-4, q_leak=1e-5,
                                          joint_names=NAMES)
        assert (fe.stamp_ns, fe.method, fe.q_f, fe.q_max, fe.q_leak) == (7, method, 2e-4, 3e-4,
                                                                         1e-5)
        assert fe.k_n == res.flow_scale and fe.scale == res.scale
        assert fe.demand_flow_before == res.demand_flow_before
        assert fe.demand_flow_after == res.demand_flow_after
        assert (fe.saturated, fe.fallback) == (res.saturated, res.fallback)
        assert fe.compute_time == res.compute_time
        assert fe.manipulability == res.manipulability
        np.testing.assert_array_equal(fe.joint_flows, res.joint_flows)
        # a clipped command's own flows (eq 19) and demand (eq 17) replace the resolution's
        clipped = np.clip(res.qdot, -0.01, 0.01)
        flows = arm.joint_flows(q, clipped)
        fc = FlowEstimate.from_resolution(res, stamp_ns=7, q_f=2e-4, q_max=3e-4, q_leak=1e-5,
                                          joint_names=NAMES, joint_flows=flows,
                                          demand_flow_after=float(flows.sum()) + 1e-5)
        np.testing.assert_array_equal(fc.joint_flows, flows)
        assert fc.demand_flow_after == float(flows.sum()) + 1e-5
    assert distinct >= 4
    idle = FlowEstimate.idle(stamp_ns=9, method="optimal", q_f=2e-4, q_max=3e-4, q_leak=1e-5,
                             joint_names=NAMES)
    assert idle.demand_flow_before == idle.demand_flow_after == 1e-5  # eq 17 at rest: Q_l
    assert np.all(idle.joint_flows == 0.0) and idle.scale == 0.0 and idle.k_n == 1.0


def test_flow_estimate_with_a_missing_key_or_bad_value_is_rejected() -> None:
    msg = _flow_estimate(1).to_msg()
    msg.status[0].values = [kv for kv in msg.status[0].values if kv.key != "k_n"]
    with pytest.raises(ConversionError) as e:
        FlowEstimate.from_msg(msg, NAMES)
    assert _reasons(e) == "missing_key"
    msg = _flow_estimate(1).to_msg()
    for kv in msg.status[0].values:
        if kv.key == "q_f":
            kv.value = "nan"
    with pytest.raises(ConversionError) as e:
        FlowEstimate.from_msg(msg, NAMES)
    assert _reasons(e) == "non_finite"
    two = DiagnosticArray(status=[DiagnosticStatus(), DiagnosticStatus()])
    with pytest.raises(ConversionError) as e:
        FlowEstimate.from_msg(two, NAMES)
    assert _reasons(e) == "wrong_length"


def _hps(stamp: int, values) -> HpsState:
    return HpsState(stamp_ns=stamp, **dict(zip(topics.HPS_STATE_KEYS, map(float, values),
                                              strict=True)))


def test_hps_state_round_trips_with_the_contract_keys() -> None:
    for _ in range(30):
        h = _hps(_stamp(), RNG.uniform(0, 2e7, 6))
        msg = h.to_msg()
        assert [kv.key for kv in msg.status[0].values] == list(topics.HPS_STATE_KEYS)
        assert HpsState.from_msg(msg) == h
        msg.status[0].values = msg.status[0].values[::-1]  # the parser reads keys by name
        assert HpsState.from_msg(msg) == h
    bad = _hps(1, [1.0] * 6).to_msg()
    bad.status[0].values[0].value = "twelve"
    with pytest.raises(ConversionError) as e:
        HpsState.from_msg(bad)
    assert _reasons(e) == "bad_value"


def test_target_schedule_round_trips_with_and_without_an_end() -> None:
    for end in (None, 40_000_000_000):
        s = TargetSchedule(3, 10_000_000_000, end)
        assert TargetSchedule.from_msg(s.to_msg()) == s
    s = TargetSchedule(0, 10_000_000_000, 40_000_000_000)
    assert not s.contains(9_990_000_000) and s.contains(10_000_000_000)
    assert s.contains(40_000_000_000) and not s.contains(40_010_000_000)
    assert TargetSchedule(0, 5, None).contains(10**15)
    with pytest.raises(ConversionError):
        TargetSchedule(0, 10, 5)


def test_status_clock_and_health_messages_round_trip() -> None:
    for code in Status:
        assert status_from_msg(status_msg(code)) is code
    with pytest.raises(ConversionError) as e:
        status_from_msg(Int8(data=99))
    assert _reasons(e) == "bad_value"
    assert isinstance(clock_msg(5), Clock) and clock_from_msg(clock_msg(12_345)) == 12_345
    msg = health_msg(7, "planner", "warn", "2 rejected", {"rejected": 2, "ok": True, "x": 0.5})
    assert msg.status[0].level == DiagnosticStatus.WARN
    assert health_values(msg, "planner") == {"rejected": "2", "ok": "true", "x": "0.5"}
    assert health_values(msg, "other") is None


def test_duplicate_keys_in_a_diagnostic_status_are_refused() -> None:
    msg = _hps(1, [1.0] * 6).to_msg()
    msg.status[0].values.append(KeyValue(key="energy", value="2.0"))
    with pytest.raises(ConversionError) as e:
        HpsState.from_msg(msg)
    assert _reasons(e) == "bad_value"


def test_records_are_immutable() -> None:
    s = JointSample(1, NAMES, np.zeros(7), np.zeros(7))
    with pytest.raises(ValueError):
        s.position[0] = 1.0
    with pytest.raises(AttributeError):
        s.stamp_ns = 2  # type: ignore[misc]


# ---- numeric twins (flow_values, hps_values, joint_flows) --------------------------------


def test_flow_values_carry_every_number_of_flow_estimate_by_the_layout_label() -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray

    from hydroarm_msgs_py.convert import named_values, values_stamp_ns

    for _ in range(30):
        fe = _flow_estimate(_stamp())
        msg = deserialize_message(serialize_message(fe.to_values_msg()), Float64MultiArray)
        (dim,) = msg.layout.dim
        assert dim.label.split(",") == list(topics.FLOW_VALUES_LAYOUT)
        assert dim.size == dim.stride == len(msg.data) == len(topics.FLOW_VALUES_LAYOUT)
        values = named_values(msg)
        # Every number of the DiagnosticArray twin, parsed from its strings, is in the array.
        kv = {k.key: k.value for k in fe.to_msg().status[0].values}
        for key in topics.FLOW_VALUES_LAYOUT[2:]:
            expected = {"true": 1.0, "false": 0.0}.get(kv[key]) if key in (
                "saturated", "fallback") else float(kv[key])
            assert values[key] == expected, key
        assert values_stamp_ns(values) == fe.stamp_ns


def test_hps_values_round_trip_and_a_mislabelled_array_is_rejected() -> None:
    from std_msgs.msg import MultiArrayDimension

    for _ in range(30):
        h = _hps(int(RNG.integers(0, 2 * 10**18)), RNG.uniform(0, 2e7, 6))
        assert HpsState.from_values_msg(h.to_values_msg()) == h  # wall-clock stamps exactly
    msg = _hps(1, [1.0] * 6).to_values_msg()
    msg.layout.dim = [MultiArrayDimension(label="stamp_sec,stamp_nanosec,pump_flow", size=3,
                                          stride=3)]
    with pytest.raises(ConversionError) as e:
        HpsState.from_values_msg(msg)
    assert _reasons(e) == "wrong_length"
    msg.data = array.array("d", [0.0, 1.0, 2.0])
    with pytest.raises(ConversionError) as e:
        HpsState.from_values_msg(msg)
    assert _reasons(e) == "missing_key"


def test_joint_flows_put_the_flow_in_effort_and_the_commanded_velocity_in_velocity() -> None:
    fe = _flow_estimate(_stamp())
    qdot = _vec()
    msg = fe.to_joint_flows_msg(qdot)
    assert list(msg.name) == list(NAMES)
    np.testing.assert_array_equal(np.array(msg.effort), fe.joint_flows)
    np.testing.assert_array_equal(np.array(msg.velocity), qdot)
    assert len(msg.position) == 0
    assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == fe.stamp_ns
    with pytest.raises(ConversionError):
        fe.to_joint_flows_msg(qdot[:3])
