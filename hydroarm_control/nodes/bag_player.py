"""bag_player: republish a bag with its recorded timing (the node behind `hydroarm-bag replay`).

    hydroarm-bag replay bags/run --rate 2 --topics /hydroarm/joint_states --clock

Publishes the raw CDR bytes of each message on its topic, with the QoS it was recorded with, at
(log time - first log time) / rate after the start. With `clock`, a rosgraph_msgs/Clock carrying
the recorded log time goes out on /clock before every message whose time advanced (unless the
bag's own /clock is replayed), so nodes with use_sim_time run on the recorded clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from hydroarm_control.bags.encode import clock as clock_cdr
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.replay import ReplayTopic, check_rate, open_for_replay, schedule
from hydroarm_control.nodes.bag_recorder import message_class, rclpy_qos
from hydroarm_control.nodes.common import lock_parameters
from hydroarm_msgs_py import topics as contract


class BagPlayer(Node):
    def __init__(self, topics: Sequence[ReplayTopic], clock: bool) -> None:
        super().__init__("bag_player", enable_rosout=False)
        lock_parameters(self)  # use_sim_time included: refused at run time with the reason
        self.pubs = {t.name: self.create_publisher(message_class(t.msgtype), t.name,
                                                   rclpy_qos(t.qos)) for t in topics}
        self.clock_pub = None
        if clock and contract.CLOCK.name not in self.pubs:
            from rosgraph_msgs.msg import Clock

            self.clock_pub = self.create_publisher(Clock, contract.CLOCK.name, 10)

    def subscribers_ready(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.pubs.values())


def play(path: str, *, rate: float = 1.0, topics: Sequence[str] | None = None,
         clock: bool = False, wait: float = 1.0, wait_for_subscribers: float = 0.0,
         progress: Callable[[int, int], None] | None = None) -> int:
    """Replay `path`; returns the number of messages published. Blocks until done."""
    check_rate(rate)
    bag, selected = open_for_replay(path, topics)
    missing = []
    for t in selected:  # raw publishing still needs the type's Python package
        try:
            message_class(t.msgtype)
        except (ImportError, AttributeError, ValueError):
            missing.append(f"{t.name} ({t.msgtype})")
    if missing:
        bag.close()
        raise BagError(f"cannot replay {', '.join(missing)}: no Python message package for "
                       "the type in this environment; choose other topics with --topics")
    total = sum(t.count for t in selected)
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init()
    node = BagPlayer(selected, clock)
    sent = 0
    try:
        t0 = time.monotonic()
        while True:  # discovery; optionally until every topic has a reader
            rclpy.spin_once(node, timeout_sec=0.05)
            elapsed = time.monotonic() - t0
            if elapsed >= wait and (not wait_for_subscribers or node.subscribers_ready()
                                    or elapsed >= wait_for_subscribers):
                break
        start = time.monotonic()
        last_clock = None
        for item in schedule(bag, [t.name for t in selected], rate):
            delay = start + item.due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if node.clock_pub is not None and item.log_time_ns != last_clock:
                node.clock_pub.publish(clock_cdr(item.log_time_ns))
                last_clock = item.log_time_ns
            node.pubs[item.topic].publish(item.data)
            sent += 1
            if progress is not None and sent % 500 == 0:
                progress(sent, total)
        # Let reliable writers deliver the tail before the node goes away.
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        if progress is not None:
            progress(total, total)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        bag.close()
        node.destroy_node()
        if own_context:
            rclpy.try_shutdown()
    return sent
