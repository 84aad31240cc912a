"""Message definitions for MCAP schemas and rosbag2 QoS metadata.

Schemas come from rosbags' typestore for ROS 2 Jazzy (`Stores.ROS2_JAZZY`): the same text
`ros2 bag record` writes (`ros2msg` encoding, dependencies separated by `===` lines) and the same
RIHS01 type hash, so Foxglove and `ros2 bag` decode our bags without the message packages.
"""

from __future__ import annotations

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


@dataclass(frozen=True)
class QosProfile:
    """The QoS a topic was recorded with (rosbag2 metadata version 9 `offered_qos_profiles`)."""

    reliability: Reliability = "reliable"
    durability: Durability = "volatile"
    depth: int = 100

    def as_metadata(self) -> dict[str, Any]:
        """One entry of metadata v9 `offered_qos_profiles` (durations 0 = unspecified)."""
        zero = {"sec": 0, "nsec": 0}
        return {
            "history": "keep_last",
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": dict(zero),
            "lifespan": dict(zero),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(zero),
            "avoid_ros_namespace_conventions": False,
        }

    @classmethod
    def from_metadata(cls, entry: dict[str, Any]) -> QosProfile:
        rel = str(entry.get("reliability", "reliable")).lower()
        dur = str(entry.get("durability", "volatile")).lower()
        return cls(
            reliability="best_effort" if rel in ("best_effort", "2") else "reliable",
            durability="transient_local" if dur in ("transient_local", "1") else "volatile",
            depth=int(entry.get("depth", 100) or 100),
        )


RELIABLE = QosProfile()
LATCHED = QosProfile(durability="transient_local", depth=1)
SENSOR = QosProfile(reliability="best_effort", depth=10)


def qos_for_class(qos_class: str) -> QosProfile:
    """The profile of a contract QoS class (hydroarm_msgs_py.topics: reliable, sensor, latched)."""
    return {"reliable": RELIABLE, "sensor": SENSOR, "latched": LATCHED}[qos_class]
