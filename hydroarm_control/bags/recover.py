"""Rebuild a bag whose recorder died (kill -9, power loss): MCAP summary and metadata.yaml.

The recorder's `BagWriter` flushes complete, CRC-checked chunks at least every 0.25 s, so after a
crash the .mcap holds a valid prefix of chunks followed by at most one partial record, and lacks
its summary section and footer. `recover(path)` streams the valid prefix (every record up to the
first incomplete or corrupt one), rewrites the file with a summary (chunk indexes, statistics) and
writes metadata.yaml from what it found, keeping `custom_data` (run info). The damaged original is
kept next to it as `<file>.truncated` unless `keep_backup=False`.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from hydroarm_control.bags.errors import BagError, BagNotFoundError, TruncatedBagError
from hydroarm_control.bags.metadata import (
    METADATA_FILE,
    RUN_INFO_KEY,
    BagMetadata,
    TopicRecord,
    read_metadata,
    write_metadata,
)
from hydroarm_control.bags.reader import ProgressFn, _open_storage
from hydroarm_control.bags.schemas import QosProfile
from hydroarm_control.bags.writer import LIBRARY, RUN_INFO_RECORD


@dataclass(frozen=True)
class RecoverReport:
    """What `recover` did. Times in ns."""

    bag: str
    files: tuple[str, ...]
    was_complete: bool
    message_count: int
    topic_counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    dropped_bytes: int = 0  # bytes after the last complete record (lost)
    backups: tuple[str, ...] = ()

    def summary(self) -> str:
        if self.was_complete:
            return f"{self.bag}: already complete ({self.message_count} messages); metadata.yaml rewritten"
        span = (self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0
        return (f"{self.bag}: recovered {self.message_count} messages over {span:.3f} s "
                f"on {len(self.topic_counts)} topics; {self.dropped_bytes} trailing bytes dropped")


def _qos_from_channel(meta: dict[str, str]) -> tuple[QosProfile, ...]:
    text = meta.get("offered_qos_profiles", "")
    try:
        entries = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return ()
    if not isinstance(entries, list):
        return ()
    return tuple(QosProfile.from_metadata(e) for e in entries if isinstance(e, dict))


def _rewrite(src: Path, dst: Path, progress: ProgressFn | None) -> tuple[
        list[TopicRecord], int, int, int, int, dict[str, str]]:
    """Copy every complete record of `src` into a fresh, summarised MCAP at `dst`."""
    size = src.stat().st_size
    schemas: dict[int, Schema] = {}
    new_schema: dict[int, int] = {}
    channels: dict[int, Channel] = {}
    new_channel: dict[int, int] = {}
    counts: Counter[int] = Counter()
    run_info: dict[str, str] = {}
    start, end, total = 2**63 - 1, 0, 0
    good_end = 0
    with open(src, "rb") as fin, open(dst, "xb") as fout:
        writer = McapWriter(fout, chunk_size=512 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=LIBRARY)
        reader = StreamReader(fin, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    if rec.id not in new_schema:
                        schemas[rec.id] = rec
                        new_schema[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    if rec.id not in new_channel:
                        channels[rec.id] = rec
                        new_channel[rec.id] = writer.register_channel(
                            rec.topic, rec.message_encoding, new_schema.get(rec.schema_id, 0),
                            dict(rec.metadata))
                elif isinstance(rec, Message):
                    cid = new_channel.get(rec.channel_id)
                    if cid is None:
                        continue  # a message whose channel was lost cannot be decoded
                    writer.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    counts[rec.channel_id] += 1
                    total += 1
                    start = min(start, rec.log_time)
                    end = max(end, rec.log_time)
                    if progress is not None and total % 20000 == 0:
                        progress(min(fin.tell(), size), size)
                elif isinstance(rec, Metadata):
                    writer.add_metadata(rec.name, dict(rec.metadata))
                    if rec.name == RUN_INFO_RECORD and "json" in rec.metadata:
                        run_info[RUN_INFO_KEY] = rec.metadata["json"]
                good_end = fin.tell()
        except Exception:  # noqa: BLE001 (the first incomplete/corrupt record ends the data)
            pass
        writer.finish()
    topics = []
    for old_id, ch in channels.items():
        schema = schemas.get(ch.schema_id)
        topics.append(TopicRecord(
            name=ch.topic, msgtype=schema.name if schema else "",
            rihs01=ch.metadata.get("topic_type_hash", ""), qos=_qos_from_channel(ch.metadata),
            count=counts[old_id]))
    dropped = max(0, size - good_end)
    if progress is not None:
        progress(size, size)
    return topics, total, start, end, dropped, run_info


def recover(path: str | os.PathLike[str], *, keep_backup: bool = True,
            progress: ProgressFn | None = None) -> RecoverReport:
    """Make the bag at `path` (a rosbag2 directory) readable again; see the module docstring."""
    bag_dir = Path(path)
    if not bag_dir.exists():
        raise BagNotFoundError(f"{bag_dir}: no such bag")
    if bag_dir.is_file():
        bag_dir = bag_dir.parent
    files = sorted(p for p in bag_dir.glob("*.mcap"))
    if not files:
        raise BagNotFoundError(f"{bag_dir}: no .mcap file to recover")
    old_custom: dict[str, str] = {}
    if (bag_dir / METADATA_FILE).is_file():
        try:
            old_custom = dict(read_metadata(bag_dir).custom_data)
        except BagError:
            old_custom = {}
    all_topics: dict[str, TopicRecord] = {}
    total, start, end, dropped = 0, 2**63 - 1, 0, 0
    complete = True
    backups = []
    custom = dict(old_custom)
    for f in files:
        try:
            storage = _open_storage(f)
        except TruncatedBagError:
            storage = None
        if storage is not None:  # intact file: take its summary as it is
            for conn in storage.connections:
                prev = all_topics.get(conn.topic)
                count = conn.msgcount + (prev.count if prev else 0)
                all_topics[conn.topic] = TopicRecord(conn.topic, conn.msgtype, conn.digest,
                                                     prev.qos if prev else (), count)
            meta = storage.metadata
            if meta.message_count:
                total += meta.message_count
                start, end = min(start, meta.start_time), max(end, meta.end_time - 1)
            storage.close()
            continue
        complete = False
        tmp = f.with_name(f.name + ".recovering")
        if tmp.exists():
            tmp.unlink()
        try:
            topics, n, s, e, d, run_info = _rewrite(f, tmp, progress)
        except OSError as err:
            raise BagError(f"cannot recover {f}: {err.strerror or err}") from err
        for key, value in run_info.items():
            custom.setdefault(key, value)
        for t in topics:
            prev = all_topics.get(t.name)
            all_topics[t.name] = TopicRecord(t.name, t.msgtype, t.rihs01, t.qos,
                                             t.count + (prev.count if prev else 0))
        total += n
        if n:
            start, end = min(start, s), max(end, e)
        dropped += d
        if keep_backup:
            backup = f.with_name(f.name + ".truncated")
            os.replace(f, backup)
            backups.append(str(backup))
        os.replace(tmp, f)
    if complete and (bag_dir / METADATA_FILE).is_file():
        # Intact bag: keep the recorder's metadata (QoS, custom data), only counts may be stale.
        prev_meta = read_metadata(bag_dir)
        qos = {t.name: t.qos for t in prev_meta.topics}
        all_topics = {k: TopicRecord(v.name, v.msgtype, v.rihs01, qos.get(k, v.qos), v.count)
                      for k, v in all_topics.items()}
    meta = BagMetadata(
        files=tuple(f.name for f in files), topics=tuple(all_topics.values()),
        start_ns=start if total else 0, end_ns=end if total else 0, compression="zstd",
        custom_data=custom)
    write_metadata(bag_dir, meta)
    return RecoverReport(
        bag=str(bag_dir), files=tuple(str(f) for f in files), was_complete=complete,
        message_count=total, topic_counts={t.name: t.count for t in all_topics.values()},
        start_ns=start if total else 0, end_ns=end if total else 0, dropped_bytes=dropped,
        backups=tuple(backups))

