"""Rebuild a bag whose recorder died (kill -9, power loss): MCAP summary and metadata.yaml.

The recorder's `BagWriter` flushes complete, CRC-checked chunks at least every 0.25 s, so after a
crash the .mcap holds a valid prefix of chunks followed by at most one partial record, and lacks
its summary section and footer. `recover(path)` streams the valid prefix (every record up to the
first incomplete or corrupt one), rewrites the file with a summary (chunk indexes, statistics) and
brings metadata.yaml up to date. The damaged original is kept next to it as `<file>.truncated`
unless `keep_backup=False`.

What it keeps, for bags of any recorder (rosbag2, rosbags, hydroarm):
- metadata.yaml as it is wherever it can be read: version, type_description_hash values, every
  offered QoS profile, custom_data, ros_distro, compression fields. Only what the MCAP files
  prove is updated: message counts, start and duration, the file list. Topics metadata.yaml
  does not know are added from the channel records (their `topic_type_hash` and
  `offered_qos_profiles`), and a hash or QoS metadata.yaml lacks is filled in from them.
- a complete bag whose metadata.yaml already agrees with the MCAP summaries is left untouched.
- without a usable metadata.yaml, one is built from the channel records and the MCAP's "rosbag2"
  record (custom_data, ros_distro), or hydroarm's run-info record.

It refuses to merge files that are not one bag: a directory is one bag if metadata.yaml lists its
files, or if its .mcap files are a single file or rosbag2's split files `<name>_0.mcap`,
`<name>_1.mcap`, ...; `recover DIR/file.mcap` recovers one file.
"""

from __future__ import annotations

import copy
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from hydroarm_control.bags.errors import BagError, BagNotFoundError, TruncatedBagError
from hydroarm_control.bags.metadata import (
    METADATA_FILE,
    METADATA_VERSION,
    ROS_DISTRO,
    ROSBAG2_RECORD,
    RUN_INFO_KEY,
    parse_rosbag2_record,
)
from hydroarm_control.bags.reader import ProgressFn, _open_storage, split_files
from hydroarm_control.bags.writer import LIBRARY, RUN_INFO_RECORD

INFO_KEY = "rosbag2_bagfile_information"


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
    metadata_changed: bool = True
    changed_fields: tuple[str, ...] = ()  # metadata.yaml fields updated (when it was readable)

    def summary(self) -> str:
        if self.was_complete:
            what = "nothing changed"
            if self.metadata_changed:
                fields = ", ".join(self.changed_fields[:6])
                more = f" and {len(self.changed_fields) - 6} more" \
                    if len(self.changed_fields) > 6 else ""
                what = f"metadata.yaml updated ({fields}{more})" if fields else \
                    "metadata.yaml rebuilt"
            return f"{self.bag}: already complete ({self.message_count} messages); {what}"
        span = (self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0
        return (f"{self.bag}: recovered {self.message_count} messages over {span:.3f} s "
                f"on {len(self.topic_counts)} topics; {self.dropped_bytes} trailing bytes dropped")


@dataclass
class _Topic:
    """A topic as the MCAP channels describe it."""

    name: str
    msgtype: str
    encoding: str
    rihs01: str
    qos: list[dict[str, Any]] | None  # parsed offered_qos_profiles, None when absent
    count: int = 0


@dataclass
class _FileStats:
    path: Path
    count: int = 0
    start: int = 2**63 - 1
    end: int = 0
    topics: dict[str, _Topic] = field(default_factory=dict)
    rosbag2: dict[str, Any] | None = None  # the file's "rosbag2" metadata record
    run_info: str | None = None
    complete: bool = True
    dropped: int = 0

    def add_time(self, t: int, n: int = 1) -> None:
        self.count += n
        self.start = min(self.start, t)
        self.end = max(self.end, t)


def _qos_list(meta: dict[str, str]) -> list[dict[str, Any]] | None:
    text = meta.get("offered_qos_profiles")
    if text is None:
        return None
    try:
        entries = yaml.safe_load(text) if text.strip() else []
    except yaml.YAMLError:
        return None
    if not isinstance(entries, list):
        return None
    return [e for e in entries if isinstance(e, dict)]


def _channel_topic(ch: Channel, schema: Schema | None) -> _Topic:
    meta = dict(ch.metadata)
    return _Topic(ch.topic, schema.name if schema else "", ch.message_encoding,
                  meta.get("topic_type_hash", ""), _qos_list(meta))


def _scan_complete(f: Path) -> _FileStats | None:
    """Stats of an intact file from its summary; None when it has none (needs a rewrite)."""
    try:
        storage = _open_storage(f)
    except TruncatedBagError:
        return None
    storage.close()
    from mcap.reader import make_reader

    stats = _FileStats(f)
    with open(f, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        st = summary.statistics
        counts = st.channel_message_counts
        for cid, ch in summary.channels.items():
            t = _channel_topic(ch, summary.schemas.get(ch.schema_id))
            t.count = counts.get(cid, 0)
            prev = stats.topics.get(t.name)
            if prev is not None:
                prev.count += t.count
            else:
                stats.topics[t.name] = t
        stats.count = st.message_count
        if st.message_count:
            stats.start, stats.end = st.message_start_time, st.message_end_time
        for rec in reader.iter_metadata():
            if rec.name == ROSBAG2_RECORD:
                stats.rosbag2 = parse_rosbag2_record(rec.metadata) or stats.rosbag2
            elif rec.name == RUN_INFO_RECORD:
                stats.run_info = rec.metadata.get("json", stats.run_info)
    return stats


def _rewrite(src: Path, dst: Path, progress: ProgressFn | None) -> _FileStats:
    """Copy every complete record of `src` into a fresh, summarised MCAP at `dst`."""
    size = src.stat().st_size
    stats = _FileStats(src, complete=False)
    schemas: dict[int, Schema] = {}
    new_schema: dict[int, int] = {}
    channels: dict[int, Channel] = {}
    new_channel: dict[int, int] = {}
    counts: Counter[int] = Counter()
    rosbag2_fields: dict[str, str] | None = None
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
                        new_schema[rec.id] = writer.register_schema(rec.name, rec.encoding,
                                                                    rec.data)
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
                    writer.add_message(cid, rec.log_time, rec.data, rec.publish_time,
                                       rec.sequence)
                    counts[rec.channel_id] += 1
                    stats.add_time(rec.log_time)
                    if progress is not None and stats.count % 20000 == 0:
                        progress(min(fin.tell(), size), size)
                elif isinstance(rec, Metadata):
                    if rec.name == ROSBAG2_RECORD:  # the last one wins, as rosbag2 reads it
                        rosbag2_fields = dict(rec.metadata)
                        continue
                    writer.add_metadata(rec.name, dict(rec.metadata))
                    if rec.name == RUN_INFO_RECORD and "json" in rec.metadata:
                        stats.run_info = rec.metadata["json"]
                good_end = fin.tell()
        except Exception:  # noqa: BLE001 (the first incomplete/corrupt record ends the data)
            pass
        if rosbag2_fields is not None:
            stats.rosbag2 = parse_rosbag2_record(rosbag2_fields)
            writer.add_metadata(ROSBAG2_RECORD, rosbag2_fields)
        writer.finish()
    for old_id, ch in channels.items():
        t = _channel_topic(ch, schemas.get(ch.schema_id))
        t.count = counts[old_id]
        prev = stats.topics.get(t.name)
        if prev is not None:
            prev.count += t.count
        else:
            stats.topics[t.name] = t
    stats.dropped = max(0, size - good_end)
    if progress is not None:
        progress(size, size)
    return stats


def _read_raw_metadata(bag_dir: Path) -> dict[str, Any] | None:
    """metadata.yaml as a dict (kept verbatim where possible); None when absent or unusable."""
    path = bag_dir / METADATA_FILE
    if not path.is_file():
        return None
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get(INFO_KEY), dict):
        return None
    info = data[INFO_KEY]
    if str(info.get("storage_identifier", "mcap")) != "mcap":
        raise BagError(f"{path}: storage {info.get('storage_identifier')!r} is not supported "
                       "(only mcap bags)")
    return data


def _bag_files(path: Path) -> tuple[Path, list[Path], dict[str, Any] | None, bool]:
    """(bag directory, files to recover, metadata.yaml dict or None, whether metadata.yaml
    belongs to these files)."""
    if not path.exists():
        raise BagNotFoundError(f"{path}: no such bag")
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagNotFoundError(f"{path}: not an .mcap file")
        bag_dir = path.parent
        raw = _read_raw_metadata(bag_dir)
        listed = list((raw or {}).get(INFO_KEY, {}).get("relative_file_paths") or [])
        if raw is not None and path.name in listed:
            return _bag_files(bag_dir)
        return bag_dir, [path], None, False  # a lone file: its own summary, no metadata.yaml
    bag_dir = path
    raw = _read_raw_metadata(bag_dir)
    if raw is not None:
        listed = [str(f) for f in raw[INFO_KEY].get("relative_file_paths") or []]
        files = [bag_dir / f for f in listed]
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{bag_dir}: metadata.yaml lists files that are not there: "
                           f"{', '.join(missing)}")
        # A split recording may have started files after the last metadata refresh.
        extra = [f for f in split_files_or_none(bag_dir) if f not in files]
        others = sorted(set(bag_dir.glob("*.mcap")) - set(files) - set(extra))
        if others:
            raise BagError(
                f"{bag_dir}: {', '.join(f.name for f in others)} not part of the bag "
                f"(metadata.yaml lists {', '.join(listed) or 'no files'}); move them away or "
                f"recover them one at a time (hydroarm-bag recover {others[0]})")
        files += extra
        if files:
            return bag_dir, files, raw, True
    files = split_files(bag_dir)
    if not files:
        raise BagNotFoundError(f"{bag_dir}: no .mcap file to recover")
    return bag_dir, files, raw, raw is not None


def split_files_or_none(bag_dir: Path) -> list[Path]:
    try:
        return split_files(bag_dir)
    except BagError:
        return []


def recover(path: str | os.PathLike[str], *, keep_backup: bool = True,
            progress: ProgressFn | None = None) -> RecoverReport:
    """Make the bag at `path` (a rosbag2 directory or one .mcap) readable again; see the module
    docstring."""
    bag_dir, files, raw, has_metadata = _bag_files(Path(path))
    stats: list[_FileStats] = []
    backups: list[str] = []
    for f in files:
        s = _scan_complete(f)
        if s is None:
            tmp = f.with_name(f.name + ".recovering")
            if tmp.exists():
                tmp.unlink()
            try:
                s = _rewrite(f, tmp, progress)
            except OSError as err:
                raise BagError(f"cannot recover {f}: {err.strerror or err}") from err
            s.path = f
            if keep_backup:
                backup = f.with_name(f.name + ".truncated")
                os.replace(f, backup)
                backups.append(str(backup))
            os.replace(tmp, f)
        stats.append(s)
    complete = all(s.complete for s in stats)
    lone_file = Path(path).is_file() and not has_metadata
    changed = False
    changed_fields: tuple[str, ...] = ()
    if not lone_file:
        new = _metadata(raw if has_metadata else None, stats)
        if has_metadata and raw is not None:
            changed_fields = _differences(raw[INFO_KEY], new[INFO_KEY])
        if not has_metadata or new != raw:
            target = bag_dir / METADATA_FILE
            if raw is None and target.is_file() and keep_backup:  # unreadable: keep it
                damaged = target.with_name(METADATA_FILE + ".damaged")
                os.replace(target, damaged)
                backups.append(str(damaged))
            _write_yaml(target, new)
            changed = True
    topics: Counter[str] = Counter()
    for s in stats:
        for t in s.topics.values():
            topics[t.name] += t.count
    total = sum(s.count for s in stats)
    start = min((s.start for s in stats if s.count), default=0)
    end = max((s.end for s in stats if s.count), default=0)
    return RecoverReport(
        bag=str(bag_dir if not lone_file else Path(path)), files=tuple(str(f) for f in files),
        was_complete=complete, message_count=total, topic_counts=dict(topics),
        start_ns=start, end_ns=end, dropped_bytes=sum(s.dropped for s in stats),
        backups=tuple(backups), metadata_changed=changed, changed_fields=changed_fields)


def _differences(old: Any, new: Any, where: str = "") -> tuple[str, ...]:
    """Paths of the metadata fields that differ (topics by name), for the report."""
    if isinstance(old, dict) and isinstance(new, dict):
        out: list[str] = []
        for k in dict.fromkeys([*old, *new]):
            out += _differences(old.get(k), new.get(k), f"{where}.{k}" if where else str(k))
        return tuple(out)
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        out = []
        for i, (a, b) in enumerate(zip(old, new, strict=True)):
            name = (a.get("topic_metadata") or {}).get("name") if isinstance(a, dict) else None
            out += _differences(a, b, f"{where}[{name or i}]")
        return tuple(out)
    return () if old == new else (where,)


def _write_yaml(target: Path, data: dict[str, Any]) -> None:
    tmp = target.with_name(target.name + ".tmp")
    try:
        tmp.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
        os.replace(tmp, target)
    except OSError as err:
        raise BagError(f"cannot write {target}: {err.strerror or err}") from err


def _metadata(raw: dict[str, Any] | None, stats: list[_FileStats]) -> dict[str, Any]:
    """metadata.yaml for the recovered files: `raw` with only the counts, times and files the
    MCAP proves changed, or a new version-9 one."""
    total = sum(s.count for s in stats)
    start = min((s.start for s in stats if s.count), default=0)
    end = max((s.end for s in stats if s.count), default=0)
    record = next((s.rosbag2 for s in reversed(stats) if s.rosbag2), None) or {}
    if raw is not None:
        data = copy.deepcopy(raw)
    else:
        custom_data = record.get("custom_data")
        custom = custom_data if isinstance(custom_data, dict) else {}
        run_info = next((s.run_info for s in stats if s.run_info), None)
        if run_info and RUN_INFO_KEY not in custom:
            custom = {**custom, RUN_INFO_KEY: run_info}
        data = {INFO_KEY: {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [],
            "duration": {"nanoseconds": 0},
            "starting_time": {"nanoseconds_since_epoch": 0},
            "message_count": 0,
            "topics_with_message_count": [],
            "compression_format": "",
            "compression_mode": "",
            "files": [],
            "custom_data": dict(custom) or None,
            "ros_distro": str(record.get("ros_distro") or ROS_DISTRO),
        }}
    info = data[INFO_KEY]
    version = int(info.get("version", METADATA_VERSION) or METADATA_VERSION)
    info["relative_file_paths"] = [s.path.name for s in stats]
    info["message_count"] = total
    info["starting_time"] = {"nanoseconds_since_epoch": start}
    info["duration"] = {"nanoseconds": max(0, end - start) if total else 0}
    if version >= 5 or "files" in info:
        old_files = {str(f.get("path")): f for f in info.get("files") or []
                     if isinstance(f, dict)}
        entries_out = []
        for s in stats:
            entry = old_files.get(s.path.name) or {"path": s.path.name}
            entry["starting_time"] = {"nanoseconds_since_epoch": s.start if s.count else 0}
            entry["duration"] = {"nanoseconds": max(0, s.end - s.start) if s.count else 0}
            entry["message_count"] = s.count
            entries_out.append(entry)  # an existing entry keeps its keys and their order
        info["files"] = entries_out
    counts: Counter[str] = Counter()
    seen: dict[str, _Topic] = {}
    for s in stats:
        for t in s.topics.values():
            counts[t.name] += t.count
            seen.setdefault(t.name, t)
    entries = info.get("topics_with_message_count") or []
    known = set()
    for entry in entries:
        tm = entry.get("topic_metadata") or {}
        name: Any = tm.get("name")  # JSON
        known.add(name)
        ch = seen.get(name)
        entry["message_count"] = counts.get(name, 0)
        if ch is None:
            continue
        if not tm.get("type_description_hash") and ch.rihs01 and version >= 9:
            tm["type_description_hash"] = ch.rihs01
        if not tm.get("offered_qos_profiles") and ch.qos:
            tm["offered_qos_profiles"] = _qos_for_version(ch.qos, version)
    for name, ch in seen.items():
        if name in known:
            continue
        tm = {"name": name, "type": ch.msgtype, "serialization_format": ch.encoding or "cdr",
              "offered_qos_profiles": _qos_for_version(ch.qos or [], version)}
        if version >= 9:
            tm["type_description_hash"] = ch.rihs01
        entries.append({"topic_metadata": tm, "message_count": counts[name]})
    info["topics_with_message_count"] = entries
    return data


def _qos_for_version(qos: list[dict[str, Any]], version: int) -> Any:
    """offered_qos_profiles as metadata of `version` stores it: a list (9), a YAML string
    (8 and older)."""
    if version >= 9:
        return qos
    return yaml.safe_dump(qos, sort_keys=False) if qos else ""
