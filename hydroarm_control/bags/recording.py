"""The ROS-free core of the `bag_recorder` node: which topics to record, and the writing.

The node (`hydroarm_control.nodes.bag_recorder`) only discovers topics, creates raw
subscriptions and hands every received CDR buffer to `Recording.record`. Everything that can be
decided without ROS is here and tested without ROS: the topic filter (prefix, extras,
exclusions, explicit list), QoS chosen from what the publishers offer, the offered QoS of every
publisher for the metadata (rosbag2's offered_qos_profiles), the run-info object,
counting, and turning a write failure (disk full, ...) into one clear fatal error.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hydroarm_control.bags.errors import BagError, BagWriteError
from hydroarm_control.bags.schemas import QosProfile, is_known_type
from hydroarm_control.bags.writer import BagWriter, Compression
from hydroarm_msgs_py import topics as contract

DEFAULT_EXTRA_TOPICS = (contract.CLOCK.name, contract.DIAGNOSTICS.name)


@dataclass(frozen=True)
class TopicFilter:
    """Which topics to record: an explicit list, or everything under `prefix` plus `extra`."""

    prefix: str = contract.DEFAULT_PREFIX
    extra: tuple[str, ...] = DEFAULT_EXTRA_TOPICS
    explicit: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in (*self.extra, *self.explicit, *self.exclude):
            if not name.startswith("/"):
                raise BagError(f"topic names must be absolute (start with '/'), got {name!r}")

    def wants(self, topic: str) -> bool:
        if topic in self.exclude:
            return False
        if self.explicit:
            return topic in self.explicit
        if topic in self.extra:
            return True
        root = self.prefix.rstrip("/")
        return bool(root) and topic.startswith(root + "/")

    def contract_topics(self) -> list[tuple[str, str, QosProfile]]:
        """The contract topics this filter wants (subscribed at start, before discovery)."""
        from hydroarm_control.bags.schemas import qos_for_class

        out = []
        for t in contract.ALL_TOPICS:
            name = t.resolve(self.prefix)
            if self.wants(name):
                out.append((name, t.msg_type, qos_for_class(t.qos)))
        return out


def subscription_qos(offered: Sequence[QosProfile], default: QosProfile, depth: int) -> QosProfile:
    """QoS to subscribe with, matched to the publishers (rosbag2's adaptive rule):

    reliable only if every publisher is reliable (a reliable reader cannot match a best-effort
    writer), transient_local only if every publisher is (to receive latched samples).
    """
    if not offered:
        return QosProfile(default.reliability, default.durability, depth)
    reliable = all(q.reliability == "reliable" for q in offered)
    latched = all(q.durability == "transient_local" for q in offered)
    return QosProfile("reliable" if reliable else "best_effort",
                      "transient_local" if latched else "volatile", depth)


def build_run_info(run_info: str | Mapping[str, Any] = "", **fields: Any) -> dict[str, Any]:
    """The run-info object: the `run_info` JSON plus non-empty named fields (method, ...)."""
    if isinstance(run_info, str):
        try:
            base = json.loads(run_info) if run_info.strip() else {}
        except json.JSONDecodeError as err:
            raise BagError(f"run_info is not valid JSON ({err}): {run_info!r}") from err
    else:
        base = dict(run_info)
    if not isinstance(base, dict):
        raise BagError(f"run_info must be a JSON object, got {run_info!r}")
    for k, v in fields.items():
        if v not in (None, "", [], {}):
            base.setdefault(k, v)
    return base


@dataclass
class RecordingStats:
    received: int = 0
    written: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)


class Recording:
    """Owns the `BagWriter`; `record()` writes one message, `tick()` flushes periodically.

    After the first write failure `failed` holds the error and nothing more is written; the node
    logs it and exits non-zero (never a silent stop).
    """

    def __init__(self, path: str | os.PathLike[str], *, filter: TopicFilter | None = None,
                 run_info: Mapping[str, Any] | None = None, compression: Compression = "zstd",
                 flush_period: float = 0.25, min_free_bytes: int = 0,
                 writer: BagWriter | None = None,
                 offered: Callable[[str], Sequence[QosProfile]] | None = None) -> None:
        self.filter = filter or TopicFilter()
        self.writer = writer or BagWriter(path, compression=compression,
                                          flush_period=flush_period, run_info=run_info or {},
                                          min_free_bytes=min_free_bytes)
        self.stats = RecordingStats()
        self.failed: BagWriteError | None = None
        self._channels: dict[str, int] = {}
        self._types: dict[str, str] = {}
        self._qos: dict[str, QosProfile] = {}
        # topic -> the QoS of each of its publishers now (the node asks the ROS graph): what
        # metadata.yaml's offered_qos_profiles lists, one entry per publisher, as rosbag2 does.
        self._offered = offered

    def open(self) -> Recording:
        self.writer.open()
        return self

    @property
    def path(self) -> str:
        return str(self.writer.path)

    def accepts(self, topic: str, msgtype: str) -> bool:
        return self.filter.wants(topic) and is_known_type(msgtype)

    def declare(self, topic: str, msgtype: str, qos: QosProfile) -> None:
        """Note a topic to record; its channel is written with the first message."""
        known = self._types.get(topic)
        if known is not None and known != msgtype:
            raise BagError(f"topic {topic} changed type from {known} to {msgtype}")
        self._types[topic] = msgtype
        self._qos[topic] = qos

    def record(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Write one received message (CDR bytes). Raises BagWriteError once, then is inert."""
        self.stats.received += 1
        if self.failed is not None:
            return
        try:
            cid = self._channels.get(topic)
            if cid is None:
                offered = tuple(self._offered(topic)) if self._offered is not None else ()
                cid = self.writer.add_topic(topic, self._types[topic],
                                            offered or (self._qos.get(topic, QosProfile()),))
                self._channels[topic] = cid
            self.writer.write(cid, log_time_ns, data)
        except BagWriteError as err:
            self.failed = err
            raise
        self.stats.written += 1
        self.stats.per_topic[topic] = self.stats.per_topic.get(topic, 0) + 1

    def update_offered(self, topic: str, offered: Sequence[QosProfile]) -> None:
        """Publishers that appeared after the topic's first message (metadata.yaml only)."""
        if topic in self._channels and offered:
            self.writer.set_offered(topic, offered)

    def tick(self) -> None:
        if self.failed is not None:
            return
        try:
            self.writer.tick()
        except BagWriteError as err:
            self.failed = err
            raise

    def close(self) -> None:
        try:
            self.writer.close()
        except BagWriteError as err:
            if self.failed is None:
                self.failed = err
            raise

    def topics(self) -> Iterable[str]:
        return tuple(self._types)
