"""bag_recorder: record the hydroarm topics into a rosbag2 directory (MCAP), crash-tolerant.

    ros2 run hydroarm bag_recorder --ros-args -p output:=bags/my_run -p use_sim_time:=true \
        -p "run_info:='{\"method\": \"flow_optimization\", \"q_max_lpm\": 26.5}'"

(ROS parameter values are YAML: the JSON must be quoted inside the argument to stay a string.)

Subscribes at start to every contract topic (`hydroarm_msgs_py.topics.ALL_TOPICS`) in the
namespace `prefix` (empty, the default: the recorder's own namespace, /hydroarm unless
`-r __ns:=/arm2`), then every `discovery_period_s` looks for more topics under the prefix (plus
`extra_topics`, default /clock and /diagnostics). Subscriptions are raw: the CDR bytes go straight
to the file. QoS: reliable (depth `qos_depth`) unless a publisher offers only best effort.
Messages are stamped with the node clock (sim time with use_sim_time). Under use_sim_time the
messages that arrive before the first /clock are held (up to `early_limit`, counted) and written
at the first clock time, not at time 0 (which made a 10.5 s bag claim 48.4 s).

Parameters (config/parameters.yaml, `bag_recorder`; docs/nodes.md has the table): output,
prefix, topics (explicit list; empty = discover), extra_topics, exclude_topics, run_info (JSON
object), method, protocol, run (merged into run_info), compression (zstd | lz4 | none),
flush_period_s, discovery_period_s, qos_depth, min_free_mb. All are read once at start-up and
refused at run time, use_sim_time included.

SIGINT/SIGTERM close the bag cleanly (summary + metadata.yaml). A failure to write (unwritable
path, disk full) is logged as FATAL and the node exits with status 1. After kill -9 run
`hydroarm-bag recover BAG`: at most the last flush period of data is lost (docs/bags.md).
"""

from __future__ import annotations

import functools
import importlib
import signal
import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from hydroarm_control.bags.errors import BagError, BagWriteError
from hydroarm_control.bags.recording import (
    Recording,
    TopicFilter,
    build_run_info,
    subscription_qos,
)
from hydroarm_control.bags.schemas import QosProfile
from hydroarm_control.nodes.common import declare_parameters, in_default_namespace, make_executor
from hydroarm_control.nodes.parameters import ParameterError, ParamSpec, node_specs


def message_class(msgtype: str) -> Any:
    """The Python class of a ROS 2 type name such as 'sensor_msgs/msg/JointState'."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def rclpy_qos(q: QosProfile) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=max(1, q.depth),
        reliability=(ReliabilityPolicy.RELIABLE if q.reliability == "reliable"
                     else ReliabilityPolicy.BEST_EFFORT),
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if q.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE))


def _offered(info: Any) -> QosProfile:
    """A publisher's offered QoS, every field rosbag2 records (policies by rmw's names)."""
    p = info.qos_profile

    def dur(d: Any) -> tuple[int, int]:
        return divmod(int(d.nanoseconds), 1_000_000_000)

    return QosProfile(
        p.reliability.name.lower(), p.durability.name.lower(), int(p.depth or 0),
        history=p.history.name.lower(), deadline=dur(p.deadline), lifespan=dur(p.lifespan),
        liveliness=p.liveliness.name.lower(),
        liveliness_lease_duration=dur(p.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(p.avoid_ros_namespace_conventions))




def parameter_specs() -> list[ParamSpec]:
    """The node's parameters (config/parameters.yaml, `bag_recorder`)."""
    return node_specs("bag_recorder", None)

EARLY_LIMIT = 10_000  # messages held while waiting for the first /clock (use_sim_time)


class BagRecorder(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        # No /rosout: the recorder logs after shutdown when it closes the bag.
        super().__init__("bag_recorder",
                         **in_default_namespace({"enable_rosout": False, **node_kwargs}))
        p = declare_parameters(self, parameter_specs())  # validated; all read-only
        output = p["output"] or time.strftime("bags/run_%Y%m%d_%H%M%S")
        # the namespace whose topics are recorded; empty: the recorder's own (default /hydroarm)
        prefix = p["prefix"] or self.get_namespace()
        explicit: list[str] = p["topics"]
        extra: list[str] = p["extra_topics"]
        exclude: list[str] = p["exclude_topics"]
        run_info = p["run_info"]
        fields = {k: p[k] for k in ("method", "protocol", "run")}
        compression = p["compression"]
        flush_period = float(p["flush_period_s"])
        discovery = float(p["discovery_period_s"])
        self.depth = int(p["qos_depth"])
        min_free_mb = float(p["min_free_mb"])
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._early: list[tuple[str, bytes]] = []
        self._early_dropped = 0
        info = build_run_info(run_info, **fields, prefix=prefix)
        self.filter = TopicFilter(prefix=prefix, extra=tuple(extra), explicit=tuple(explicit),
                                  exclude=tuple(exclude))
        self.recording = Recording(output, filter=self.filter, run_info=info,
                                   compression=compression, flush_period=flush_period,
                                   min_free_bytes=int(min_free_mb * 1e6),
                                   offered=self._offered_profiles).open()
        self._subs: dict[str, Any] = {}
        self.failure: BagWriteError | None = None
        for name, msgtype, qos in self.filter.contract_topics():
            self._subscribe(name, msgtype, qos)
        for name in explicit:
            if name not in self._subs:
                self.get_logger().info(f"waiting for {name} to appear (type unknown yet)")
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(discovery, self._discover, clock=steady)
        self.create_timer(flush_period, self._tick, clock=steady)
        self.create_timer(10.0, self._report, clock=steady)
        self.get_logger().info(f"recording to {self.recording.path} ({len(self._subs)} topics "
                               f"so far; run_info {info})")

    def _subscribe(self, topic: str, msgtype: str, qos: QosProfile) -> None:
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError) as err:
            self.get_logger().warning(f"not recording {topic}: no Python type {msgtype} ({err})")
            return
        offered = self._offered_profiles(topic)
        chosen = subscription_qos(offered, qos, self.depth)
        self.recording.declare(topic, msgtype, qos if not offered else chosen)
        self._subs[topic] = self.create_subscription(
            cls, topic, functools.partial(self._on_message, topic), rclpy_qos(chosen), raw=True)

    def _offered_profiles(self, topic: str) -> list[QosProfile]:
        return [_offered(i) for i in self.get_publishers_info_by_topic(topic)]

    def _discover(self) -> None:
        for topic, sub in self._subs.items():  # publishers that came later: one entry each
            if sub is not None:
                self.recording.update_offered(topic, self._offered_profiles(topic))
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or not self.filter.wants(topic):
                continue
            if len(types) != 1:
                self.get_logger().warning(f"not recording {topic}: several types {types}")
                self._subs[topic] = None
                continue
            if not self.recording.accepts(topic, types[0]):
                self.get_logger().warning(f"not recording {topic}: type {types[0]} unknown")
                self._subs[topic] = None
                continue
            self._subscribe(topic, types[0], QosProfile(depth=self.depth))
            self.get_logger().info(f"recording {topic} ({types[0]})")

    def _on_message(self, topic: str, data: bytes) -> None:
        if self.failure is not None:
            return
        now = self.get_clock().now().nanoseconds
        if now <= 0 and self._sim_time:
            if len(self._early) < EARLY_LIMIT:  # no /clock yet: hold, write at the first one
                self._early.append((topic, data))
            else:
                self._early_dropped += 1
                if self._early_dropped == 1:
                    self.get_logger().warning(
                        f"no /clock after {EARLY_LIMIT} messages: later ones are dropped until "
                        "it comes (is the simulator running?)")
            return
        try:
            if self._early:
                self._flush_early(now)
            self.recording.record(topic, data, now)
        except BagWriteError as err:
            self._fail(err)

    def _flush_early(self, stamp_ns: int) -> None:
        early, self._early = self._early, []
        for topic, data in early:
            self.recording.record(topic, data, stamp_ns)
        self.get_logger().info(f"{len(early)} messages received before the first /clock "
                               f"written at its time {stamp_ns * 1e-9:.3f} s")

    def _tick(self) -> None:
        if self.failure is not None:
            return
        try:
            self.recording.tick()
        except BagWriteError as err:
            self._fail(err)

    def _fail(self, err: BagWriteError) -> None:
        """Stop recording loudly: FATAL log now, exit status 1 from main()."""
        self.failure = err
        self.get_logger().fatal(f"recording stopped: {err}")

    def _report(self) -> None:
        s = self.recording.stats
        self.get_logger().debug(f"{s.written} messages written on {len(s.per_topic)} topics")

    def close(self) -> int:
        """Close the bag; 0 on success, 1 if writing failed at any point."""
        try:
            if self._early and self.failure is None:  # the clock never came: keep them at 0
                self._flush_early(0)
            self.recording.close()
        except BagWriteError as err:
            self.get_logger().fatal(f"bag not closed cleanly: {err}")
            return 1
        s = self.recording.stats
        self.get_logger().info(f"closed {self.recording.path}: {s.written} messages on "
                               f"{len(s.per_topic)} topics")
        return 0 if self.recording.failed is None else 1


def main(args: list[str] | None = None) -> int:
    # SIGINT/SIGTERM only set a flag; the loop below ends within one spin. rclpy's own handler
    # raises KeyboardInterrupt at whatever Python line runs, and inside the MCAP writer's
    # add_message that leaves a half-written record in the open chunk, which close() then
    # writes with a valid summary: a bag that opens but fails mid-read ("damaged data").
    stop = threading.Event()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node: BagRecorder | None = None
    # The C++ EventsExecutor: a fraction of the Python executor's cost per message, so the
    # recorder keeps up with a faster-than-real-time run on a loaded 2-core machine.
    executor = make_executor()
    code = 0
    try:
        node = BagRecorder()
        executor.add_node(node)
        while rclpy.ok() and node.failure is None and not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (BagError, ParameterError) as err:
        print(f"ERROR: {err}", file=sys.stderr)
        code = 1
    finally:
        executor.shutdown(timeout_sec=1.0)
        if node is not None:
            code = node.close() or code
            if node.failure is not None:
                code = 1
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
