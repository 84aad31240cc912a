"""Message-by-message comparison of two lock-step bags (the node graph's, the composed
chain's, the in-process runner's).

Each topic's messages are keyed by their header stamp (the step they belong to); a stamp recorded
more than once (the plant re-sends step 0 while the chain starts) must hold identical bytes each
time and counts once. Unstamped topics (status: Int8) are compared in order. Every field must
be bit-identical (`canonical`), except flow_estimate's and flow_values' `compute_time` (the
wall time a solve took), which is checked to be a finite number only. flow_values and
hps_values (no header) are keyed by their stamp_sec/stamp_nanosec values. /diagnostics (1 Hz
wall-clock health) is not compared.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

from hydroarm_control.bags.decode import ValuesBatch, stamp_ns
from hydroarm_control.bags.reader import Bag
from hydroarm_control.bags.schemas import typestore

IGNORED = ("/diagnostics",)
UNSTAMPED = ("std_msgs/msg/Int8", "std_msgs/msg/Bool")
TIMING_KEYS = ("compute_time",)
VALUES = "std_msgs/msg/Float64MultiArray"  # flow_values, hps_values


def canonical(raw: bytes, msgtype: str) -> bytes:
    """The message re-serialised by rosbags: every field's bits, padding bytes zero (the
    middleware leaves CDR padding bytes uninitialised, so raw bytes are not comparable), and
    flow_estimate's wall-time keys blanked after checking they hold finite numbers."""
    store = typestore()
    msg = store.deserialize_cdr(raw, msgtype)
    if msgtype == VALUES:  # flow_values: its compute_time is wall time too
        names = msg.layout.dim[0].label.split(",")
        data = msg.data.copy()
        for key in TIMING_KEYS:
            if key in names:
                i = msg.layout.data_offset + names.index(key)
                assert math.isfinite(data[i])
                data[i] = 0.0
        msg = replace(msg, data=data)
    if msgtype == "diagnostic_msgs/msg/DiagnosticArray":
        for st in msg.status:
            for i, kv in enumerate(st.values):
                if st.name == "flow_estimate" and kv.key in TIMING_KEYS:
                    assert math.isfinite(float(kv.value)), kv
                    st.values[i] = replace(kv, value="")
    return bytes(store.serialize_cdr(msg, msgtype))


def bag_steps(path: Path) -> dict[str, dict[int, bytes]]:
    """topic -> {stamp (or index): canonical bytes}."""
    per: dict[str, dict[int, bytes]] = defaultdict(dict)
    with Bag(path) as bag:
        types = {name: s.msgtype for name, s in bag.topics.items()}
        counters: dict[str, int] = defaultdict(int)
        for topic, _, raw in bag.raw_messages():
            if topic in IGNORED:
                continue
            msgtype = types[topic]
            if msgtype in UNSTAMPED:
                key = counters[topic]
                counters[topic] += 1
            elif msgtype == VALUES:  # no header: the layout's stamp_sec, stamp_nanosec
                values = ValuesBatch.decode([raw])
                row = dict(zip(values.names, values.data[0], strict=True))
                key = int(row["stamp_sec"]) * 1_000_000_000 + int(row["stamp_nanosec"])
            else:
                key = stamp_ns(raw)  # header.stamp, or Clock.clock: both come first
            value = canonical(raw, msgtype)
            if key in per[topic]:
                assert per[topic][key] == value, f"{path}: {topic} at {key} recorded twice, " \
                                                 "differently"
                continue
            per[topic][key] = value
    return dict(per)


def assert_same_bags(a: Path, b: Path, *, topics: tuple[str, ...] | None = None) -> int:
    """Assert that bags a and b hold the same messages (module docstring); returns how many
    messages were compared."""
    sa, sb = bag_steps(a), bag_steps(b)
    names = tuple(topics) if topics is not None else tuple(sorted(set(sa) | set(sb)))
    compared = 0
    for topic in names:
        ma, mb = sa.get(topic, {}), sb.get(topic, {})
        if topic.endswith("/status"):
            # One status per step goes with its flow_estimate; flow_optimizer's 10 Hz wall-clock
            # timer may add STALE_COMMAND / PAUSED after the run (not lock-step content, like
            # /diagnostics): only the per-step ones are compared.
            steps = len(sa.get(topic.rsplit("/", 1)[0] + "/flow_estimate", {}))
            ma = {k: v for k, v in ma.items() if k < steps}
            mb = {k: v for k, v in mb.items() if k < steps}
        assert sorted(ma) == sorted(mb), (
            f"{topic}: stamps differ; only in {a}: {sorted(set(ma) - set(mb))[:5]}, only in {b}:"
            f" {sorted(set(mb) - set(ma))[:5]} ({len(ma)} vs {len(mb)} messages)")
        for key in ma:
            assert ma[key] == mb[key], f"{topic}: message {key} differs between {a} and {b}"
            compared += 1
    return compared
