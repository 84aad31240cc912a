"""rclpy QoS profiles for the QoS classes of the topic contract (`hydroarm_msgs_py.topics`).

    from hydroarm_msgs_py import qos, topics
    pub = node.create_publisher(JointState, topics.JOINT_STATES.resolve(prefix),
                                qos.profile(topics.JOINT_STATES))

Classes:
- "reliable": RELIABLE, KEEP_LAST depth 100, VOLATILE. Commands, setpoints and states: nothing
  is dropped on a loaded machine, so the bag recorder sees every step and the lock-step chain
  (docs/lockstep.md) never waits on a lost message. Depth 100 is one second at 100 Hz.
- "sensor": rclpy's sensor-data profile (BEST_EFFORT, depth 5); only where a dropped sample is
  harmless (none of hydroarm's own topics use it today; kept for display-only streams).
- "latched": RELIABLE, TRANSIENT_LOCAL, KEEP_LAST depth 1: a late subscriber still gets the last
  value (the target schedule).

A reliable subscription matches both reliable and best-effort publishers, so subscribers may always
use `profile(topic)`; `/clock` is published reliable and rclpy's own time source subscribes best
effort, which matches.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from hydroarm_msgs_py.topics import QosClass, Topic

RELIABLE_DEPTH = 100

RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=RELIABLE_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
SENSOR = qos_profile_sensor_data
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

PROFILES: dict[QosClass, QoSProfile] = {"reliable": RELIABLE, "sensor": SENSOR,
                                        "latched": LATCHED}


def profile(topic: Topic | QosClass) -> QoSProfile:
    """The rclpy profile of a contract topic (or of a QoS class name)."""
    cls = topic.qos if isinstance(topic, Topic) else topic
    try:
        return PROFILES[cls]
    except KeyError:
        raise ValueError(f"unknown QoS class {cls!r}; known: {', '.join(PROFILES)}") from None
