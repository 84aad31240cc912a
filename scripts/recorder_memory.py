"""The recorder's memory over a run (issue 12): bag_recorder under a steady 500 messages/s.

    .venv/bin/python scripts/recorder_memory.py DURATION_S OUTPUT_BAG [-p name:=value ...]

Publishes /clock and four JointState topics at 100 Hz on a fresh loopback domain, samples the
recorder's RSS every 5 s, and prints the samples and the growth from a quarter of the run to its
end in kB/s (x 3.6 = MB an hour). RSS moves in allocator steps: read a trend over >= 200 s.
"""

from __future__ import annotations

import array
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test.ros_env import fresh_domain_environment  # noqa: E402


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS"):
            return int(line.split()[1])
    raise RuntimeError("no VmRSS")


def main(argv: list[str]) -> int:
    duration, out, extra = float(argv[0]), argv[1], argv[2:]
    env = fresh_domain_environment()
    env["PYTHONUNBUFFERED"] = "1"
    os.environ.update(env)
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from hydroarm_msgs_py import qos, topics
    from hydroarm_msgs_py.convert import clock_msg, ns_to_stamp

    rec = subprocess.Popen([sys.executable, "-m", "hydroarm_control.nodes.bag_recorder",
                            "--ros-args", "-p", f"output:={out}", "-p", "use_sim_time:=true",
                            *extra], env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.STDOUT)
    rclpy.init()
    node = Node("recorder_memory_publisher")
    pubs = [node.create_publisher(JointState, t.resolve(), qos.profile(t))
            for t in (topics.JOINT_STATES, topics.VALVE_COMMAND, topics.JOINT_SETPOINT,
                      topics.CHAMBER_PRESSURES)]
    clock = node.create_publisher(Clock, topics.CLOCK.name, qos.profile(topics.CLOCK))
    time.sleep(3.0)
    names = [f"joint{i}" for i in range(1, 8)]
    t0 = time.monotonic()
    k = 0
    samples: list[tuple[float, int]] = []
    try:
        while time.monotonic() - t0 < duration:
            k += 1
            stamp = k * 10_000_000
            clock.publish(clock_msg(stamp))
            for pub in pubs:
                msg = JointState()
                msg.header.stamp = ns_to_stamp(stamp)
                msg.name = names
                msg.position = array.array("d", [0.001 * k] * 7)
                msg.velocity = array.array("d", [0.0] * 7)
                pub.publish(msg)
            if k % 500 == 0:
                samples.append((time.monotonic() - t0, rss_kb(rec.pid)))
            time.sleep(max(0.0, t0 + k * 0.01 - time.monotonic()))
    finally:
        rec.send_signal(2)
        rec.wait(30)
        node.destroy_node()
        rclpy.shutdown()
    for t, r in samples:
        print(f"{t:6.0f} s {r} kB")
    (a, ra), (b, rb) = samples[len(samples) // 4], samples[-1]
    rate = (rb - ra) / (b - a)
    print(f"growth {rate:.2f} kB/s ({rate * 3.6:.2f} MB/h) from {a:.0f} s to {b:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
