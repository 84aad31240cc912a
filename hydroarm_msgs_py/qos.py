"""rclpy QoS profiles for the QoS classes of the topic contract (`hydroarm_msgs_py.topics`).

    from hydroarm_msgs_py import qos, topics
    pub = node.create_publisher(JointState, topics.JOINT_STATES.resolve(prefix),
                                qos.profile(topics.JOINT_STATES))

Classes:
- "reliable": RELIABLE, KEEP_LAST depth 1000, VOLATILE. Commands, setpoints and states: nothing
  is dropped on a loaded machine, so the bag recorder sees every step and the lock-step chain
  (docs/lockstep.md) never waits on a lost message. A writer overwrites what a reader has not
  acknowledged once it is `depth` messages ahead: depth 1000 is ten seconds at 100 Hz and more
  than 3 s of a lock-step run at 3x real time (the composed chain), so a recorder starved of
  CPU that long still gets every step (a recorder stopped three times for 0.6 s of a 20 s
  composed run recorded 1852 of 2001 valve commands at depth 100, all of them at 1000:
  test/nodes/test_control_chain_observers.py).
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

from hydroarm_base.errors import InvalidArgument
from hydroarm_msgs_py.topics import QosClass, Topic

RELIABLE_DEPTH = 1000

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
        raise InvalidArgument(f"unknown QoS class {cls!r}; known: {', '.join(PROFILES)}") from None
