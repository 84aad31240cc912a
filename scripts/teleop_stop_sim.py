"""A teleop stop on the simulated arm (nodes in one process, sim_plant in lock-step at real time):
a 50 Hz stream of zero-stamp twists for `--push` s, then nothing. Reports, from forward kinematics
of the measured joint states, how far the endpoint travels after the last twist and its peak
deceleration, for each endpoint acceleration limit given (inf: the old step to zero).

    .venv/bin/python scripts/teleop_stop_sim.py --speed 0.4 --limits inf 1 2

Uses its own ROS_DOMAIN_ID if set (loopback only: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import threading
import time

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from geometry_msgs.msg import TwistStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from hydroarm_control.model import ArmModel  # noqa: E402
from hydroarm_control.nodes.common import make_executor  # noqa: E402
from hydroarm_control.nodes.flow_optimizer import FlowOptimizerNode  # noqa: E402
from hydroarm_control.nodes.planner import PlannerNode  # noqa: E402
from hydroarm_control.nodes.sim_plant import SimPlantNode  # noqa: E402
from hydroarm_control.nodes.valve_controller import ValveControllerNode  # noqa: E402
from hydroarm_msgs_py import qos, topics  # noqa: E402
from hydroarm_msgs_py.convert import JointSample, clock_from_msg  # noqa: E402

S = 1e9


class Session:
    """rclpy on a private context, spun in a background thread (like test/nodes/harness.py)."""

    def __init__(self, domain: int) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.executor = make_executor(self.context)
        self.nodes: list[Node] = []
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # noqa: BLE001  (shutdown races end the thread)
            pass

    def kwargs(self, **params: object) -> dict[str, object]:
        return {"context": self.context,
                "parameter_overrides": [Parameter(k, value=v) for k, v in params.items()]}

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def close(self) -> None:
        self.context.try_shutdown()
        self.thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()


def run(arm: ArmModel, speed: float, a_max: float, push: float, direction: np.ndarray
        ) -> dict[str, float]:
    sim = {"use_sim_time": True}
    domain = int(os.environ.get("ROS_DOMAIN_ID", "154"))
    ros = Session(domain)
    try:
        planner = ros.add(PlannerNode(**ros.kwargs(**sim)))
        planner.core.settings = dataclasses.replace(planner.core.settings, max_acceleration=a_max)
        ros.add(FlowOptimizerNode(**ros.kwargs(**sim, method="pseudo_inverse")))
        ros.add(ValveControllerNode(**ros.kwargs(**sim)))
        probe = ros.add(Node("probe", context=ros.context))
        samples: list[JointSample] = []
        clock: list[int] = [-1]
        probe.create_subscription(
            JointState, topics.JOINT_STATES.resolve(),
            lambda m: samples.append(JointSample.from_msg(m, arm.joint_names)),
            qos.profile(topics.JOINT_STATES))
        probe.create_subscription(Clock, topics.CLOCK.resolve(),
                                  lambda m: clock.__setitem__(0, clock_from_msg(m)),
                                  qos.profile(topics.CLOCK))
        pub = probe.create_publisher(TwistStamped, topics.CMD_TWIST.resolve(),
                                     qos.profile(topics.CMD_TWIST))
        ros.add(SimPlantNode(**ros.kwargs(**sim, wait_for_subscribers=4, real_time_factor=1.0)))

        def now() -> int:
            return clock[0]

        deadline = time.monotonic() + 30.0
        while not (pub.get_subscription_count() >= 1 and now() > 0.5 * S):
            if time.monotonic() > deadline:
                raise RuntimeError("the chain did not start")
            time.sleep(0.01)
        v = direction / np.linalg.norm(direction) * speed
        end = time.monotonic() + push
        while time.monotonic() < end:
            msg = TwistStamped()
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.linear.z = (float(x) for x in v)
            pub.publish(msg)
            last = now()
            time.sleep(0.02)
        time.sleep(2.0)
        states = sorted({s.stamp_ns: arm.tool_position(s.position) for s in samples}.items(),
                        key=lambda kv: kv[0])
    finally:
        ros.close()
    t = np.array([s[0] for s in states]) / S
    x = np.array([s[1] for s in states])
    vel = np.gradient(x, t, axis=0)
    k = 3  # 30 ms moving average before differentiating again (the PID's ripple)
    smooth = np.array([vel[max(0, i - k):i + k + 1].mean(axis=0) for i in range(len(vel))])
    along = smooth @ (v / speed)
    acc = np.gradient(along, t)
    after = t >= last / S
    i0 = int(np.argmax(after))
    return {"travel_after_mm": 1000 * float((x[-1] - x[i0]) @ (v / speed)),
            "peak_decel": float(-acc[after].min()),
            "peak_speed": float(np.linalg.norm(smooth, axis=1).max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=0.4)
    ap.add_argument("--push", type=float, default=1.0)
    ap.add_argument("--limits", type=float, nargs="+", default=[float("inf"), 1.0, 2.0])
    ap.add_argument("--direction", type=float, nargs=3, default=[0.0, -1.0, 1.0])
    args = ap.parse_args()
    arm = ArmModel.from_config()
    for a_max in args.limits:
        r = run(arm, args.speed, a_max, args.push, np.array(args.direction))
        print(f"a_max {a_max:>4} m/s^2: {r['travel_after_mm']:6.1f} mm after the last twist "
              f"(measured), peak deceleration {r['peak_decel']:.2f} m/s^2, peak speed "
              f"{r['peak_speed']:.3f} m/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
