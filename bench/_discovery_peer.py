"""One participant of bench_discovery: publishes or subscribes one topic and reports times.

    python -m bench._discovery_peer pub TOPIC LIFETIME_S
    python -m bench._discovery_peer sub TOPIC LIFETIME_S

Prints one line `ready <t>` when its endpoint exists and, as a subscriber, `first <t>` at the
first message (and then exits), both `time.monotonic()` (CLOCK_MONOTONIC: one clock for every
process of the machine). A publisher sends a small message every 5 ms (the project's RELIABLE
QoS) until LIFETIME_S is over or it is stopped.
"""

from __future__ import annotations

import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import UInt64

from hydroarm_msgs_py import qos


def main() -> int:
    role, topic, lifetime = sys.argv[1], sys.argv[2], float(sys.argv[3])
    rclpy.init()
    node = Node(f"discovery_{role}")
    end = time.monotonic() + lifetime
    executor = SingleThreadedExecutor()
    got: list[float] = []
    executor.add_node(node)
    try:
        if role == "pub":
            pub = node.create_publisher(UInt64, topic, qos.RELIABLE)
            print(f"ready {time.monotonic():.6f}", flush=True)
            node.create_timer(0.005, lambda: pub.publish(UInt64(data=time.monotonic_ns())))
        else:

            def first(_msg: UInt64) -> None:
                if not got:
                    got.append(time.monotonic())
                    print(f"first {got[0]:.6f}", flush=True)

            node.create_subscription(UInt64, topic, first, qos.RELIABLE)
            print(f"ready {time.monotonic():.6f}", flush=True)
        while time.monotonic() < end and not (role == "sub" and got):
            executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
