"""The fast CDR decoders and encoders agree with rosbags' (de)serialiser on random messages."""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_control.bags import encode
from hydroarm_control.bags.decode import JointStateBatch, decode_diagnostic_array
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import DiagnosticSeries, decode_stamped_doubles
from hydroarm_control.bags.schemas import typestore
from test.bags import synthetic as syn

TS = typestore()


def _random_joint_state(rng: np.random.Generator, names: list[str], frame: str
                        ) -> tuple[object, bytes]:
    n = len(names)
    counts = [n if rng.random() < 0.8 else 0 for _ in range(3)]
    t_ns = int(rng.integers(0, 2**40))
    msg = syn.JointState(header=syn.header(t_ns, frame), name=names,
                         position=rng.normal(size=counts[0]), velocity=rng.normal(size=counts[1]),
                         effort=rng.normal(size=counts[2]))
    return msg, syn.ser(msg)


def test_joint_state_batch_matches_rosbags_on_mixed_layouts():
    rng = np.random.default_rng(1)
    names = [f"j{i}" for i in range(7)]
    msgs, raws = [], []
    for i in range(400):
        frame = "base_link" if i % 7 else "x" * (i % 5)  # frame_id lengths change the layout
        msg, raw = _random_joint_state(rng, names, frame)
        msgs.append(msg)
        raws.append(raw)
    batch = JointStateBatch.decode(raws)
    assert batch.names == tuple(names)
    for i in range(len(msgs)):
        ref = TS.deserialize_cdr(raws[i], "sensor_msgs/msg/JointState")
        assert batch.stamp[i] == ref.header.stamp.sec * 10**9 + ref.header.stamp.nanosec
        for field, got in (("position", batch.position), ("velocity", batch.velocity),
                           ("effort", batch.effort)):
            want = getattr(ref, field)
            if len(want):
                np.testing.assert_array_equal(got[i], want)
            else:
                assert np.all(np.isnan(got[i]))


def test_joint_state_batch_rejects_changed_names():
    a = syn.joint_state(0, np.zeros(7), np.zeros(7))
    b = syn.ser(syn.JointState(header=syn.header(1), name=["a"] * 7, position=np.zeros(7),
                               velocity=np.zeros(7), effort=np.zeros(0)))
    with pytest.raises(BagError, match="names changed"):
        JointStateBatch.decode([a, b])


def test_diagnostic_decoder_matches_rosbags_with_several_statuses():
    rng = np.random.default_rng(2)
    for _ in range(200):
        statuses = []
        for s in range(int(rng.integers(1, 4))):
            kvs = [syn.KeyValue(key="k" * int(rng.integers(1, 9)) + str(j),
                                value=repr(float(rng.normal())) * int(rng.integers(0, 3)))
                   for j in range(int(rng.integers(0, 6)))]
            statuses.append(syn.DiagnosticStatus(level=int(rng.integers(0, 4)), name="n" * s,
                                                 message="m" * int(rng.integers(0, 4)),
                                                 hardware_id="h", values=kvs))
        t_ns = int(rng.integers(0, 2**40))
        raw = syn.ser(syn.DiagnosticArray(header=syn.header(t_ns, "f" * int(rng.integers(0, 5))),
                                          status=statuses))
        got = decode_diagnostic_array(raw)
        assert got.stamp == t_ns
        want = [(kv.key.encode(), kv.value.encode()) for st in statuses for kv in st.values]
        assert list(zip(got.keys, got.values, strict=True)) == want


def test_diagnostic_series_columns_follow_keys_that_change_between_messages():
    raws = [syn.diagnostic(10, "a", {"x": 1.0, "flag": True}),
            syn.diagnostic(20, "a", {"y": 2.5}),
            syn.diagnostic(30, "a", {"x": 3.0, "y": 4.0, "flag": False})]
    s = DiagnosticSeries.from_raw([1, 2, 3], raws)
    np.testing.assert_array_equal(s.time_ns, [10, 20, 30])
    np.testing.assert_array_equal(s.floats("x"), [1.0, np.nan, 3.0])
    np.testing.assert_array_equal(s.floats("y"), [np.nan, 2.5, 4.0])
    assert s.bools("flag").tolist() == [True, False, False]
    assert np.all(np.isnan(s.floats("missing")))


def test_encoders_round_trip_through_rosbags():
    rng = np.random.default_rng(3)
    pos, vel = rng.normal(size=7), rng.normal(size=7)
    m = TS.deserialize_cdr(encode.joint_state(1_234_567_890_123, syn.JOINTS, pos, vel, (), "base"),
                           "sensor_msgs/msg/JointState")
    assert (m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id) == (
        1234, 567_890_123, "base")
    np.testing.assert_array_equal(m.position, pos)
    np.testing.assert_array_equal(m.velocity, vel)
    assert len(m.effort) == 0 and list(m.name) == list(syn.JOINTS)
    d = TS.deserialize_cdr(
        encode.diagnostic_array(5, [(2, "hps", "ok", "hw", [("pump_flow", "0.5")])]),
                           "diagnostic_msgs/msg/DiagnosticArray")
    assert d.status[0].level == 2 and d.status[0].values[0].value == "0.5"
    tw = TS.deserialize_cdr(encode.twist_stamped(7, [1, 2, 3], [4, 5, 6]),
                            "geometry_msgs/msg/TwistStamped")
    assert (tw.twist.linear.z, tw.twist.angular.x) == (3.0, 4.0)
    pt = TS.deserialize_cdr(encode.point_stamped(7, [1, 2, 3], "f"),
                            "geometry_msgs/msg/PointStamped")
    assert (pt.point.x, pt.point.z, pt.header.frame_id) == (1.0, 3.0, "f")
    assert TS.deserialize_cdr(encode.int8(-5), "std_msgs/msg/Int8").data == -5
    c = TS.deserialize_cdr(encode.clock(3_000_000_001), "rosgraph_msgs/msg/Clock")
    assert (c.clock.sec, c.clock.nanosec) == (3, 1)


def test_stamped_doubles_read_twist_linear_part():
    raws = [syn.twist(i * 10, [i, -i, 0.5]) for i in range(5)]
    t, v = decode_stamped_doubles([0] * 5, raws, 6)
    np.testing.assert_array_equal(t, [0, 10, 20, 30, 40])  # stamp 0 falls back to log time 0
    np.testing.assert_array_equal(v[:, :3], [[i, -i, 0.5] for i in range(5)])


def test_values_batch_matches_rosbags_for_labelled_float64_multiarrays() -> None:
    from hydroarm_control.bags.decode import ValuesBatch
    from test.bags import synthetic as syn

    rng = np.random.default_rng(11)
    layout = ("stamp_sec", "stamp_nanosec", "a", "b", "c")
    raws = [syn.values(int(t), layout, dict(zip("abc", rng.normal(size=3), strict=True)))
            for t in rng.integers(0, 2 * 10**18, 50)]
    # One message with data_offset 2 (two leading unused doubles): decoded on the slow path.
    store = syn._T
    msg = store.deserialize_cdr(raws[7], "std_msgs/msg/Float64MultiArray")
    msg.layout.data_offset = 2
    msg.data = np.concatenate([[99.0, 98.0], msg.data])
    raws[7] = syn.ser(msg)
    batch = ValuesBatch.decode(raws)
    assert batch.names == layout
    for i, raw in enumerate(raws):
        ref = store.deserialize_cdr(raw, "std_msgs/msg/Float64MultiArray")
        np.testing.assert_array_equal(batch.data[i], ref.data[ref.layout.data_offset:])
    other = syn.values(0, ("stamp_sec", "stamp_nanosec", "x"), {"x": 1.0})
    with pytest.raises(BagError, match="layout changed"):
        ValuesBatch.decode(raws[:3] + [other])
