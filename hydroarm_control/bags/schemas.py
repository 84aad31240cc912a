"""Message definitions for MCAP schemas and rosbag2 QoS metadata.

Schemas come from rosbags' typestore for ROS 2 Jazzy (`Stores.ROS2_JAZZY`): the same text
`ros2 bag record` writes (`ros2msg` encoding, dependencies separated by `===` lines) and the same
RIHS01 type hash, so Foxglove and `ros2 bag` decode our bags without the message packages.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

from hydroarm_control.bags.errors import BagError

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile", "transient_local"]


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ROS 2 Jazzy typestore of rosbags (built once; read-only afterwards)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class MessageSchema:
    """What an MCAP schema record and a rosbag2 topic entry need for one message type."""

    msgtype: str  # e.g. "sensor_msgs/msg/JointState"
    definition: str  # ros2msg text including dependencies
    rihs01: str  # type description hash


@lru_cache(maxsize=256)
def message_schema(msgtype: str) -> MessageSchema:
    """Schema of a standard ROS 2 message type; BagError for a type the typestore lacks."""
    store = typestore()
    if msgtype not in store.types:
        raise BagError(f"message type {msgtype!r} is not a standard ROS 2 Jazzy type "
                       "(not in rosbags' typestore), cannot write its schema")
    definition, _ = store.generate_msgdef(msgtype, ros_version=2)
    return MessageSchema(msgtype, definition, store.hash_rihs01(msgtype))


def is_known_type(msgtype: str) -> bool:
    return msgtype in typestore().types


Duration = tuple[int, int]  # (sec, nsec) as rosbag2 stores QoS durations; (0, 0) = unspecified

# rmw enum values of rosbag2 metadata version <= 8 (integers) -> version 9 names (strings).
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
               4: "unknown", 5: "best_available"}


def _policy(value: Any, names: dict[int, str], default: str) -> str:
    if value is None:
        return default
    if isinstance(value, bool):
        return default
    if isinstance(value, int):
        return names.get(value, "unknown")
    text = str(value).strip().lower()
    if text.isdigit():
        return names.get(int(text), "unknown")
    return text or default


def _duration(value: Any) -> Duration:
    if isinstance(value, dict):
        return int(value.get("sec", 0) or 0), int(value.get("nsec", 0) or 0)
    return 0, 0


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile (rosbag2 metadata version 9 `offered_qos_profiles` entry).

    Every field rosbag2 stores is kept, so a bag's QoS survives a read and a rewrite; policies
    are rosbag2's names ("reliable", "best_effort", "system_default", "best_available", ...).
    """

    reliability: Reliability | str = "reliable"
    durability: Durability | str = "volatile"
    depth: int = 100
    history: str = "keep_last"
    deadline: Duration = (0, 0)
    lifespan: Duration = (0, 0)
    liveliness: str = "automatic"
    liveliness_lease_duration: Duration = (0, 0)
    avoid_ros_namespace_conventions: bool = False

    def as_metadata(self) -> dict[str, Any]:
        """One entry of metadata v9 `offered_qos_profiles`, in rosbag2's key order."""
        def dur(d: Duration) -> dict[str, int]:
            return {"sec": int(d[0]), "nsec": int(d[1])}

        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": dur(self.deadline),
            "lifespan": dur(self.lifespan),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": dur(self.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(self.avoid_ros_namespace_conventions),
        }

    @classmethod
    def from_metadata(cls, entry: dict[str, Any]) -> QosProfile:
        """From a v9 entry (policy names) or a v8-and-older one (rmw enum integers)."""
        return cls(
            reliability=_policy(entry.get("reliability"), _RELIABILITY, "reliable"),
            durability=_policy(entry.get("durability"), _DURABILITY, "volatile"),
            depth=int(entry.get("depth", 0) or 0),
            history=_policy(entry.get("history"), _HISTORY, "keep_last"),
            deadline=_duration(entry.get("deadline")),
            lifespan=_duration(entry.get("lifespan")),
            liveliness=_policy(entry.get("liveliness"), _LIVELINESS, "automatic"),
            liveliness_lease_duration=_duration(entry.get("liveliness_lease_duration")),
            avoid_ros_namespace_conventions=bool(entry.get("avoid_ros_namespace_conventions",
                                                           False)),
        )


def playback_qos(offered: Sequence[QosProfile], default: QosProfile) -> QosProfile:
    """One profile to republish a topic recorded from several publishers (rosbag2 play's
    rule): reliable only if every publisher was, transient_local only if every one was."""
    if not offered:
        return default
    if len(set(offered)) == 1:
        return offered[0]
    reliable = all(q.reliability == "reliable" for q in offered)
    latched = all(q.durability == "transient_local" for q in offered)
    return QosProfile("reliable" if reliable else "best_effort",
                      "transient_local" if latched else "volatile",
                      max(max(q.depth for q in offered), 1))


RELIABLE = QosProfile()
LATCHED = QosProfile(durability="transient_local", depth=1)
SENSOR = QosProfile(reliability="best_effort", depth=10)


def qos_for_class(qos_class: str) -> QosProfile:
    """The profile of a contract QoS class (hydroarm_msgs_py.topics: reliable, sensor, latched)."""
    return {"reliable": RELIABLE, "sensor": SENSOR, "latched": LATCHED}[qos_class]
