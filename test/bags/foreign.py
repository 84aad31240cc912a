"""Small rosbag2 bags hydroarm did not write: rosbags' own rosbag2 writer (MCAP storage,
metadata version 9) with a custom message type that no typestore knows, plus
rcl_interfaces/msg/Log (constants) and QoS as `ros2 bag record` stores it.

Made here, not fetched: the custom definition exercises what rosbag2's test bags do
(test_msgs/msg/Arrays: fixed arrays, bounded and unbounded sequences, nested messages,
constants, empty lists).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

ARRAYS_TYPE = "hydroarm_test_msgs/msg/Arrays"
INNER_TYPE = "hydroarm_test_msgs/msg/Inner"
INNER_MSG = "float32 x\nstring label\n"
ARRAYS_MSG = """\
uint8 MODE_A=1
uint8 MODE_B=2
string GREETING="hello"
bool flag
uint8 mode
float64[3] fixed
int32[] values
string[] names
float32[<=4] bounded
hydroarm_test_msgs/Inner inner
hydroarm_test_msgs/Inner[2] pair
hydroarm_test_msgs/Inner[] inners
"""
ARRAYS_COLUMNS = [  # what a CSV of ARRAYS_TYPE must have: from the definition, no constants
    "flag", "mode", "fixed[0]", "fixed[1]", "fixed[2]", "values", "names", "bounded",
    "inner.x", "inner.label", "pair[0].x", "pair[0].label", "pair[1].x", "pair[1].label",
    "inners",
]


def custom_typestore():  # type: ignore[no-untyped-def]
    """Jazzy plus the custom types (what the recording machine had; the reader does not)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(INNER_MSG, INNER_TYPE))
    store.register(get_types_from_msg(ARRAYS_MSG, ARRAYS_TYPE))
    return store


@dataclass(frozen=True)
class ForeignBag:
    path: Path
    arrays: list[object]  # the messages written on /arrays, in order
    logs: list[object]
    times: list[int]


def arrays_message(store, i: int) -> object:  # type: ignore[no-untyped-def]
    Arrays = store.types[ARRAYS_TYPE]
    Inner = store.types[INNER_TYPE]
    n = i % 3  # 0, 1 or 2 elements: the first message has every list empty
    return Arrays(
        flag=bool(i % 2), mode=1 + i % 2, fixed=np.array([i, i + 0.5, -i], float),
        values=np.arange(n, dtype=np.int32) * (i + 1), names=[f"n{i}_{k}" for k in range(n)],
        bounded=np.full(n, 0.25 * i, np.float32), inner=Inner(x=np.float32(i), label=f"in{i}"),
        pair=[Inner(x=np.float32(-i), label="a"), Inner(x=np.float32(2 * i), label="b")],
        inners=[Inner(x=np.float32(k), label=f"k{k}") for k in range(n)])


def write_foreign_bag(path: Path, count: int = 6, custom_data: dict[str, str] | None = None
                      ) -> ForeignBag:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys.stores.ros2_jazzy import (
        builtin_interfaces__msg__Time as Time,
    )
    from rosbags.typesys.stores.ros2_jazzy import (
        rcl_interfaces__msg__Log as Log,
    )

    store = custom_typestore()
    qos = _qos()
    arrays, logs, times = [], [], []
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)  # as ros2 bag record
    with w:
        for k, v in (custom_data or {}).items():
            w.set_custom_data(k, v)
        c_arr = w.add_connection("/arrays", ARRAYS_TYPE, typestore=store,
                                 offered_qos_profiles=qos)
        c_log = w.add_connection("/rosout", "rcl_interfaces/msg/Log", typestore=store,
                                 offered_qos_profiles=qos[:1])
        for i in range(count):
            t = 1_700_000_000_000_000_000 + i * 100_000_000
            msg = arrays_message(store, i)
            w.write(c_arr, t, store.serialize_cdr(msg, ARRAYS_TYPE))
            log = Log(stamp=Time(sec=t // 10**9, nanosec=t % 10**9), level=Log.INFO,
                      name="talker", msg=f"hello {i}", file="talker.cpp", function="main",
                      line=10 + i)
            w.write(c_log, t + 1, store.serialize_cdr(log, "rcl_interfaces/msg/Log"))
            arrays.append(msg)
            logs.append(log)
            times.append(t)
    return ForeignBag(path, arrays, logs, times)


def _qos():  # type: ignore[no-untyped-def]
    """Two publishers' offered QoS, as `ros2 bag record` stores them (deadline, lifespan...)."""
    from rosbags.rosbag2.metadata import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    inf = QosTime(sec=9223372036, nsec=854775807)
    return [
        Qos(history=QosHistory.KEEP_LAST, depth=7, reliability=QosReliability.RELIABLE,
            durability=QosDurability.TRANSIENT_LOCAL, deadline=QosTime(sec=1, nsec=5),
            lifespan=inf, liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=inf, avoid_ros_namespace_conventions=False),
        Qos(history=QosHistory.KEEP_LAST, depth=3, reliability=QosReliability.BEST_EFFORT,
            durability=QosDurability.VOLATILE, deadline=inf, lifespan=QosTime(sec=0, nsec=7),
            liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=inf,
            avoid_ros_namespace_conventions=False),
    ]


# ---- what rosbag2 itself writes differently: service events, empty and ROS 1 style types --

ECHO_SRV = "string text\nint32 times\n---\nstring[] echoes\n"  # hydroarm_test_msgs/srv/Echo
EVENT_TYPE = "hydroarm_test_msgs/srv/Echo_Event"


def _event_typestore():  # type: ignore[no-untyped-def]
    """The service event as rosidl generates it, spelled as plain messages (names do not
    reach the CDR bytes, so this serialises what rosbag2 records)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("string text\nint32 times\n", "hydroarm_test_msgs/msg/Req"))
    store.register(get_types_from_msg("string[] echoes\n", "hydroarm_test_msgs/msg/Resp"))
    store.register(get_types_from_msg(
        "service_msgs/ServiceEventInfo info\nhydroarm_test_msgs/Req[<=1] request\n"
        "hydroarm_test_msgs/Resp[<=1] response\n", "hydroarm_test_msgs/msg/EchoEvent"))
    store.register(get_types_from_msg("int32 a\n", "hydroarm_test_msgs/msg/Plain"))
    return store


def write_rosbag2_quirks_bag(path: Path) -> dict[str, list[object]]:
    """/echo/_service_event (schema = the .srv text), /nothing (an empty definition) and
    /plain (ROS 1 style type name `hydroarm_test_msgs/Plain`, as older bags have)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _event_typestore()
    T = store.types
    sent: dict[str, list[object]] = {"/echo/_service_event": [], "/nothing": [], "/plain": []}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c_ev = w.add_connection("/echo/_service_event", EVENT_TYPE, msgdef=ECHO_SRV,
                                rihs01="RIHS01_" + "1" * 64)
        c_no = w.add_connection("/nothing", "hydroarm_test_msgs/msg/Nothing", msgdef="",
                                rihs01="RIHS01_" + "2" * 64)
        c_pl = w.add_connection("/plain", "hydroarm_test_msgs/Plain", msgdef="int32 a\n",
                                rihs01="RIHS01_" + "3" * 64)
        Info = T["service_msgs/msg/ServiceEventInfo"]
        Time = T["builtin_interfaces/msg/Time"]
        for i in range(4):
            t = 10**9 * (i + 1)
            req = [T["hydroarm_test_msgs/msg/Req"](text=f"hi{i}", times=i)] if i % 2 == 0 \
                else []
            resp = [] if i % 2 == 0 else [T["hydroarm_test_msgs/msg/Resp"](
                echoes=[f"hi{i}"] * i)]
            ev = T["hydroarm_test_msgs/msg/EchoEvent"](
                info=Info(event_type=0 if i % 2 == 0 else 3, stamp=Time(sec=i + 1, nanosec=0),
                          client_gid=np.arange(16, dtype=np.uint8), sequence_number=i),
                request=req, response=resp)
            w.write(c_ev, t, store.serialize_cdr(ev, "hydroarm_test_msgs/msg/EchoEvent"))
            w.write(c_no, t + 1, b"\x00\x01\x00\x00\x00")  # an empty struct: one padding octet
            plain = T["hydroarm_test_msgs/msg/Plain"](a=100 + i)
            w.write(c_pl, t + 2, store.serialize_cdr(plain, "hydroarm_test_msgs/msg/Plain"))
            sent["/echo/_service_event"].append(ev)
            sent["/nothing"].append(None)
            sent["/plain"].append(plain)
    return sent
