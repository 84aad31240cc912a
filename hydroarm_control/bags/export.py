"""`export BAG --csv DIR`: one CSV file per topic, for people who analyse elsewhere.

Columns: `log_time_ns` (recorder time), then for stamped messages `stamp_ns`, then the fields.
JointState gets `position/<joint>`, `velocity/<joint>`, `effort/<joint>` columns; DiagnosticArray
one column per key (values as published: SI numbers as text, true/false); other types are
flattened field by field (`twist.linear.x`), arrays by index (`data[3]`).
File names are the topic with '/' replaced by '__' (`hydroarm__joint_states.csv`).
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import Bag, DiagnosticSeries, JointSeries, ProgressFn
from hydroarm_control.bags.schemas import typestore


@dataclass(frozen=True)
class ExportedFile:
    topic: str
    path: str
    rows: int


def csv_name(topic: str) -> str:
    return topic.strip("/").replace("/", "__") + ".csv"


def _flatten(prefix: str, value: Any) -> Iterator[tuple[str, Any]]:
    if hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            if name == "__msgtype__":
                continue
            yield from _flatten(f"{prefix}.{name}" if prefix else name, getattr(value, name))
    elif isinstance(value, np.ndarray):
        for i, x in enumerate(value.tolist()):
            yield f"{prefix}[{i}]", x
    elif isinstance(value, (list, tuple)):
        if all(isinstance(x, (int, float, str, bool)) for x in value):
            for i, x in enumerate(value):
                yield f"{prefix}[{i}]", x
        else:
            yield prefix, json.dumps([_plain(x) for x in value])
    else:
        yield prefix, value


def _plain(value: Any) -> Any:
    if hasattr(value, "__dataclass_fields__"):
        return {k: _plain(getattr(value, k)) for k in value.__dataclass_fields__
                if k != "__msgtype__"}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(x) for x in value]
    return value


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
               progress: ProgressFn | None = None) -> list[ExportedFile]:
    """Write one CSV per topic of the bag (or of `topics`) into `out_dir` (created)."""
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
        raw = bag.collect(wanted, progress)
        for topic in wanted:
            msgtype = bag.topics[topic].msgtype
            logs, raws = raw[topic]
            path = out / csv_name(topic)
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
                store = typestore()
                msgs = [store.deserialize_cdr(r, msgtype) for r in raws]
                flat = [dict(_flatten("", msg)) for msg in msgs]
                keys = list(dict.fromkeys(k for f in flat for k in f))
                header = ["log_time_ns"] + keys
                rows = ([logs[i]] + [flat[i].get(k, "") for k in keys] for i in range(len(flat)))
            results.append(ExportedFile(topic, str(path), _write(path, header, rows)))
    return results
