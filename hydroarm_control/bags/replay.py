"""The ROS-free half of `hydroarm-bag replay`: what to publish when.

`schedule()` turns a bag into (due time, topic, bytes) items: due = (log time - first log time)
/ rate seconds after the start. The node shell (`hydroarm_control.nodes.bag_player`) sleeps until
each item is due and publishes the raw bytes, optionally preceded by a /clock message carrying
the recorded time (so nodes with use_sim_time run on the recorded clock).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import Bag
from hydroarm_control.bags.schemas import QosProfile, playback_qos, qos_for_class
from hydroarm_msgs_py import topics as contract


@dataclass(frozen=True)
class ReplayItem:
    due: float  # seconds after the replay start (already divided by the rate)
    topic: str
    data: bytes
    log_time_ns: int


@dataclass(frozen=True)
class ReplayTopic:
    name: str
    msgtype: str
    qos: QosProfile
    count: int


def check_rate(rate: float) -> float:
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise BagError(f"replay rate must be a positive number, got {rate!r}")
    return float(rate)


def replay_topics(bag: Bag, topics: Iterable[str] | None = None) -> list[ReplayTopic]:
    """The topics to republish, with the QoS they were recorded with (reliable by default)."""
    names = list(topics) if topics else [t for t in bag.topics if bag.has(t)]
    recorded = {t.name: t for t in (bag.metadata.topics if bag.metadata else ())}
    by_name = {c.resolve(): c for c in contract.ALL_TOPICS}
    out = []
    for n in names:
        summary = bag.require(n)
        qos = qos_for_class(by_name[n].qos) if n in by_name else QosProfile()
        if n in recorded and recorded[n].qos:  # one entry per recorded publisher
            qos = playback_qos(recorded[n].qos, qos)
        out.append(ReplayTopic(n, summary.msgtype, qos, summary.count))
    return out


def schedule(bag: Bag, topics: Iterable[str], rate: float = 1.0) -> Iterator[ReplayItem]:
    """Items in log-time order with their due times at `rate` (2.0 = twice as fast)."""
    r = check_rate(rate)
    first: int | None = None
    for topic, log_ns, data in bag.raw_messages(list(topics)):
        if first is None:
            first = log_ns
        yield ReplayItem((log_ns - first) / 1e9 / r, topic, bytes(data), log_ns)


def open_for_replay(path: str | os.PathLike[str], topics: Iterable[str] | None = None
                    ) -> tuple[Bag, list[ReplayTopic]]:
    bag = Bag(path)
    try:
        return bag, replay_topics(bag, topics)
    except BagError:
        bag.close()
        raise
