"""`export BAG --csv DIR`: one CSV file per topic, for people who analyse elsewhere.

Columns: `log_time_ns` (recorder time), then for stamped messages `stamp_ns`, then the fields.
JointState gets `position/<joint>`, `velocity/<joint>`, `effort/<joint>` columns; DiagnosticArray
one column per key (values as published: SI numbers as text, true/false); other types are
flattened field by field from the type's definition in the bag's own schema (`twist.linear.x`):
constants are no columns, fixed-size arrays one column per element (`covariance[3]`),
variable-length sequences one column holding the list as JSON (so empty lists keep their
column and every row has the same columns).
File names are the topic with '/' replaced by '__' (`hydroarm__joint_states.csv`).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import Bag, DiagnosticSeries, JointSeries, ProgressFn
from hydroarm_control.bags.types import BagTypes


@dataclass(frozen=True)
class ExportedFile:
    topic: str
    path: str
    rows: int


def csv_name(topic: str) -> str:
    return topic.strip("/").replace("/", "__") + ".csv"


def _rows(logs: list[int], raws: list[bytes], msgtype: str, types: BagTypes,
          columns: list[tuple[str, Callable[[Any], Any]]]) -> Iterator[list[Any]]:
    for log, raw in zip(logs, raws, strict=True):
        msg = types.deserialize(raw, msgtype)
        yield [log] + [get(msg) for _, get in columns]


def _write(path: Path, header: list[str], rows: Iterable[list[Any]]) -> int:
    n = 0
    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            for row in rows:
                w.writerow(row)
                n += 1
    except OSError as err:
        raise BagError(f"cannot write {path}: {err.strerror or err}") from err
    return n


def export_csv(bag_path: str | os.PathLike[str], out_dir: str | os.PathLike[str], *,
               topics: Iterable[str] | None = None,
               progress: ProgressFn | None = None,
               on_skip: Callable[[str, str], None] | None = None) -> list[ExportedFile]:
    """Write one CSV per topic of the bag (or of `topics`) into `out_dir` (created).

    Without `topics`, a topic whose type the bag's schemas cannot define is skipped and
    reported through `on_skip(topic, reason)`; a topic asked for by name is a BagError."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BagError(f"cannot create {out}: {err.strerror or err}") from err
    results = []
    with Bag(bag_path) as bag:
        wanted = list(topics) if topics else [t for t in bag.topics if bag.has(t)]
        for t in wanted:
            bag.require(t)
        fast = ("sensor_msgs/msg/JointState", "diagnostic_msgs/msg/DiagnosticArray")
        for t in list(wanted):
            msgtype = bag.topics[t].msgtype
            if msgtype in fast:
                continue
            try:
                bag.types.store(msgtype)
            except BagError as err:
                if topics:
                    raise
                wanted.remove(t)
                if on_skip is not None:
                    on_skip(t, str(err))
        raw = bag.collect(wanted, progress)
        for topic in wanted:
            msgtype = bag.topics[topic].msgtype
            logs, raws = raw[topic]
            path = out / csv_name(topic)
            rows: Iterable[list[Any]]
            if msgtype == "sensor_msgs/msg/JointState":
                js = JointSeries.from_raw(logs, raws)
                header = ["log_time_ns", "stamp_ns"] + [
                    f"{field}/{n}" for field in ("position", "velocity", "effort")
                    for n in js.names]
                rows = ([logs[i], int(js.time_ns[i])] + js.position[i].tolist()
                        + js.velocity[i].tolist() + js.effort[i].tolist()
                        for i in range(len(js)))
            elif msgtype == "diagnostic_msgs/msg/DiagnosticArray":
                ds = DiagnosticSeries.from_raw(logs, raws)
                keys = list(ds.columns)
                cols = [ds.strings(k) for k in keys]
                header = ["log_time_ns", "stamp_ns"] + keys
                rows = ([logs[i], int(ds.time_ns[i])] + [c[i] for c in cols]
                        for i in range(len(ds)))
            else:
                types = bag.types
                columns = types.columns(msgtype)
                header = ["log_time_ns"] + [name for name, _ in columns]
                rows = _rows(logs, raws, msgtype, types, columns)
            results.append(ExportedFile(topic, str(path), _write(path, header, rows)))
    return results
