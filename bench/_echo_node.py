"""Baseline for bench_latency: a bare rclpy node that republishes every JointState it gets.

    python -m bench._echo_node IN_TOPIC OUT_TOPIC
"""

from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import JointState

from hydroarm_msgs_py import qos


def main() -> int:
    rclpy.init()
    node = Node("bench_echo")
    pub = node.create_publisher(JointState, sys.argv[2], qos.RELIABLE)
    node.create_subscription(JointState, sys.argv[1], pub.publish, qos.RELIABLE)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
