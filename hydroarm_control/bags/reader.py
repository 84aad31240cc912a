"""Open a bag (rosbag2 directory or a lone .mcap file) and read raw or columnar data from it.

    with Bag("bags/circle_pinv") as bag:
        print(bag.topics)                     # name -> TopicSummary(msgtype, count)
        js = bag.joint_series("/hydroarm/joint_states")
        fe = bag.diagnostic_series("/hydroarm/flow_estimate")

Reading goes through rosbags' MCAP storage reader (chunk indexes, zstd/lz4, CRC checks); the
columns are decoded by `hydroarm_control.bags.decode`. A file without its MCAP summary raises
`TruncatedBagError` telling the user to run `hydroarm-bag recover`.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_control.bags.decode import (
    JointStateBatch,
    ValuesBatch,
    decode_diagnostic_array,
    stamp_ns,
)
from hydroarm_control.bags.errors import (
    BagError,
    BagNotFoundError,
    MissingTopicError,
    TruncatedBagError,
)
from hydroarm_control.bags.metadata import (
    METADATA_FILE,
    RUN_INFO_KEY,
    BagMetadata,
    decode_run_info,
    read_metadata,
)
from hydroarm_control.bags.types import BagTypes, Definition

ProgressFn = Callable[[int, int], None]  # (messages done, messages total)
SIM_TIME_LIMIT_NS = 10**17  # stamps below ~3 years are sim time counted from 0


@dataclass(frozen=True)
class TopicSummary:
    name: str
    msgtype: str
    count: int


_SPLIT = re.compile(r"^(?P<stem>.+)_(?P<index>\d+)\.mcap$")


def split_files(directory: Path) -> list[Path]:
    """The .mcap files of a directory without (usable) metadata.yaml, if they are one bag: a
    single file, or rosbag2's split files `<stem>_0.mcap`, `<stem>_1.mcap`, ... (one stem,
    indices 0..n-1, in index order). BagError naming the files otherwise: unrelated recordings
    in one directory are not one bag."""
    files = sorted(directory.glob("*.mcap"))
    if len(files) <= 1:
        return files
    parts = [_SPLIT.match(f.name) for f in files]
    if all(parts):
        stems = {m.group("stem") for m in parts if m}
        indices = sorted(int(m.group("index")) for m in parts if m)
        if len(stems) == 1 and indices == list(range(len(files))):
            stem = stems.pop()
            return [directory / f"{stem}_{i}.mcap" for i in indices]
    names = ", ".join(f.name for f in files)
    raise BagError(
        f"{directory}: {len(files)} .mcap files that are not one bag ({names}); a split "
        f"rosbag2 bag names them <name>_0.mcap, <name>_1.mcap, ... Open or recover one file at "
        f"a time (e.g. {files[0]})")


def find_mcap_files(path: Path) -> tuple[Path | None, list[Path]]:
    """(bag directory or None, its MCAP files in order) for a directory or an .mcap path."""
    if not path.exists():
        raise BagNotFoundError(f"{path}: no such bag (neither a directory nor a file)")
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagNotFoundError(f"{path}: not a bag (expected a directory or an .mcap file)")
        parent = path.parent if (path.parent / METADATA_FILE).is_file() else None
        return parent, [path]
    meta = path / METADATA_FILE
    if meta.is_file():
        md = read_metadata(path)
        files = [path / f for f in md.files]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{path}: metadata.yaml lists missing files: {', '.join(missing)}")
        if not files:
            files = split_files(path)
        return path, files
    files = split_files(path)
    if not files:
        raise BagNotFoundError(f"{path}: not a bag (no metadata.yaml and no .mcap file)")
    return path, files


def _open_storage(file: Path) -> Any:
    from rosbags.rosbag2.errors import ReaderError
    from rosbags.rosbag2.storage_mcap import McapReader

    reader = McapReader(file)
    try:
        reader.open()
    except ReaderError as err:
        text = str(err)
        if "end magic" in text or "footer" in text or "summary" in text or "Invalid" in text:
            raise TruncatedBagError(
                f"{file} is truncated (no MCAP summary: was the recorder killed?); "
                f"run `hydroarm-bag recover {file.parent}`") from err
        raise BagError(f"{file}: cannot read MCAP ({text})") from err
    except (OSError, EOFError, ValueError, IndexError) as err:
        raise TruncatedBagError(
            f"{file} is damaged or truncated ({type(err).__name__}: {err}); "
            f"run `hydroarm-bag recover {file.parent}`") from err
    return reader


@dataclass(frozen=True)
class McapRecords:
    """What an MCAP file's metadata records say about its bag (for a lone .mcap)."""

    run_info: str | None = None  # hydroarm's run-info record (JSON)
    rosbag2: dict[str, Any] | None = None  # the last "rosbag2" record's bag metadata


def mcap_records(file: Path) -> McapRecords:
    """The hydroarm_run_info and rosbag2 metadata records (best effort: a file without
    summary is scanned from the start; unreadable records are skipped)."""
    from mcap.reader import make_reader

    from hydroarm_control.bags.metadata import ROSBAG2_RECORD, parse_rosbag2_record
    from hydroarm_control.bags.writer import RUN_INFO_RECORD

    run_info: str | None = None
    rosbag2: dict[str, Any] | None = None
    try:
        with open(file, "rb") as fh:
            for rec in make_reader(fh).iter_metadata():
                if rec.name == RUN_INFO_RECORD:
                    run_info = rec.metadata.get("json", run_info)
                elif rec.name == ROSBAG2_RECORD:
                    rosbag2 = parse_rosbag2_record(rec.metadata) or rosbag2
    except Exception:  # noqa: BLE001 (best effort: these records are optional)
        pass
    return McapRecords(run_info, rosbag2)


class Bag:
    """A bag opened for reading. Use as a context manager (or call `close`)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.directory, self.files = find_mcap_files(self.path)
        self.metadata: BagMetadata | None = None
        if self.directory is not None and (self.directory / METADATA_FILE).is_file():
            self.metadata = read_metadata(self.directory)
        self._storages: list[Any] = []
        try:
            for f in self.files:
                self._storages.append(_open_storage(f))
        except BagError:
            self.close()
            raise
        self._types: BagTypes | None = None
        self._records: McapRecords | None = None
        self._topics: dict[str, TopicSummary] = {}
        self._connections: dict[str, list[tuple[Any, Any]]] = {}
        for storage in self._storages:
            for conn in storage.connections:
                prev = self._topics.get(conn.topic)
                if prev is not None and prev.msgtype != conn.msgtype:
                    raise BagError(f"{self.path}: topic {conn.topic} has two types "
                                   f"({prev.msgtype}, {conn.msgtype})")
                count = conn.msgcount + (prev.count if prev else 0)
                self._topics[conn.topic] = TopicSummary(conn.topic, conn.msgtype, count)
                self._connections.setdefault(conn.topic, []).append((storage, conn))
        starts = [s.metadata.start_time for s in self._storages if s.metadata.message_count]
        ends = [s.metadata.end_time - 1 for s in self._storages if s.metadata.message_count]
        self.start_ns = min(starts) if starts else 0
        self.end_ns = max(ends) if ends else 0

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        for s in self._storages:
            try:
                s.close()
            except Exception:  # noqa: BLE001
                pass
        self._storages = []

    @property
    def name(self) -> str:
        return (self.directory or self.path).name

    # ---- summary ------------------------------------------------------------------------

    @property
    def topics(self) -> Mapping[str, TopicSummary]:
        return dict(sorted(self._topics.items()))

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self._topics.values())

    @property
    def duration(self) -> float:
        """Log-time span of the bag [s]."""
        return max(0, self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0

    @property
    def records(self) -> McapRecords:
        """The first file's MCAP metadata records (read once)."""
        if self._records is None:
            self._records = mcap_records(self.files[0]) if self.files else McapRecords()
        return self._records

    @property
    def custom_data(self) -> dict[str, str]:
        """metadata.yaml's custom_data; for a lone .mcap the rosbag2 record's, else the
        hydroarm run-info record."""
        if self.metadata is not None and self.metadata.custom_data:
            return dict(self.metadata.custom_data)
        rec = self.records
        if rec.rosbag2 is not None and isinstance(rec.rosbag2.get("custom_data"), dict):
            return {str(k): str(v) for k, v in rec.rosbag2["custom_data"].items()}
        return {RUN_INFO_KEY: rec.run_info} if rec.run_info else {}

    @property
    def ros_distro(self) -> str:
        """The ROS distro that recorded the bag ("" when nothing says)."""
        if self.metadata is not None and self.metadata.ros_distro:
            return self.metadata.ros_distro
        rec = self.records.rosbag2
        return str(rec.get("ros_distro") or "") if rec else ""

    @property
    def run_info(self) -> dict[str, Any]:
        """The recorder's `run_info` JSON object (method, parameters, ...), {} when absent."""
        return decode_run_info(self.custom_data)

    def has(self, topic: str) -> bool:
        return self._topics.get(topic, TopicSummary(topic, "", 0)).count > 0

    def require(self, topic: str, msgtype: str | None = None) -> TopicSummary:
        summary = self._topics.get(topic)
        if summary is None or summary.count == 0:
            raise MissingTopicError(str(self.path), topic, sorted(self._topics))
        if msgtype is not None and summary.msgtype != msgtype:
            raise BagError(f"{self.path}: topic {topic} is {summary.msgtype}, expected {msgtype}")
        return summary

    # ---- raw access ---------------------------------------------------------------------

    def raw_messages(self, topics: Iterable[str] | None = None,
                     progress: ProgressFn | None = None) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time [ns], CDR bytes) in log-time order per file; all topics if None."""
        wanted = list(self._topics) if topics is None else list(topics)
        for t in wanted:
            if t not in self._topics:
                raise MissingTopicError(str(self.path), t, sorted(self._topics))
        total = sum(self._topics[t].count for t in wanted)
        done = 0
        for storage in self._storages:
            conns = [c for t in wanted for s, c in self._connections.get(t, []) if s is storage]
            if not conns:
                continue
            try:
                for conn, timestamp, data in storage.messages(conns):
                    yield conn.topic, timestamp, data
                    done += 1
                    if progress is not None and done % 20000 == 0:
                        progress(done, total)
            except BagError:
                raise
            except Exception as err:  # rosbags ReaderError, zstd errors, short reads
                raise TruncatedBagError(
                    f"{storage.path}: damaged data after {done} messages "
                    f"({type(err).__name__}: {err}); try `hydroarm-bag recover`") from err
        if progress is not None:
            progress(total, total)

    def collect(self, topics: Iterable[str],
                progress: ProgressFn | None = None) -> dict[str, tuple[list[int], list[bytes]]]:
        """One pass over the bag: per topic, the log times and raw messages."""
        out: dict[str, tuple[list[int], list[bytes]]] = {t: ([], []) for t in topics}
        for topic, ts, data in self.raw_messages(list(out), progress):
            times, raws = out[topic]
            times.append(ts)
            raws.append(data)
        return out

    @property
    def types(self) -> BagTypes:
        """The bag's message types, registered from its own schemas (`bags.types`)."""
        if self._types is None:
            defs = [Definition(conn.msgtype, conn.msgdef.format.name, conn.msgdef.data)
                    for conns in self._connections.values() for _, conn in conns]
            self._types = BagTypes(defs, str(self.path))
        return self._types

    def messages(self, topic: str) -> Iterator[tuple[int, Any]]:
        """(log time [ns], deserialised rosbags message) for one topic, decoded with the
        bag's own schema of its type."""
        msgtype = self.require(topic).msgtype
        types = self.types
        types.store(msgtype)  # fail before reading when the type cannot be decoded
        for _, ts, data in self.raw_messages([topic]):
            yield ts, types.deserialize(data, msgtype)

    # ---- columns ------------------------------------------------------------------------

    def joint_series(self, topic: str) -> JointSeries:
        self.require(topic, "sensor_msgs/msg/JointState")
        times, raws = self.collect([topic])[topic]
        return JointSeries.from_raw(times, raws)

    def diagnostic_series(self, topic: str) -> DiagnosticSeries:
        self.require(topic, "diagnostic_msgs/msg/DiagnosticArray")
        times, raws = self.collect([topic])[topic]
        return DiagnosticSeries.from_raw(times, raws)

    def values_series(self, topic: str) -> ValuesSeries:
        """A labelled std_msgs/Float64MultiArray topic (flow_values, hps_values) by name."""
        self.require(topic, VALUES_TYPE)
        times, raws = self.collect([topic])[topic]
        return ValuesSeries.from_raw(times, raws)


def _stamp_or_log(stamps: NDArray[np.int64], log_ns: list[int]) -> NDArray[np.int64]:
    """Header stamps when the publisher sets them, else the recorder's log time.

    A zero stamp is a valid time (step 0 of a sim-time run) as long as the topic's other
    messages carry stamps; only a topic whose stamps are all zero falls back to log time.
    """
    logs = np.asarray(log_ns, np.int64)
    if len(stamps) and np.any(stamps != 0):
        return stamps
    return logs


def _last_per_stamp(time_ns: NDArray[np.int64]) -> NDArray[np.intp]:
    """Indices keeping the last of each run of equal consecutive stamps.

    The lock-stepped sim plant re-sends step 0 until the chain is up; those copies share a
    stamp, and keeping them would give zero time steps to the analysis.
    """
    n = len(time_ns)
    if n == 0:
        return np.arange(0)
    keep = np.ones(n, dtype=bool)
    keep[:-1] = time_ns[1:] != time_ns[:-1]
    return np.flatnonzero(keep)


@dataclass(frozen=True)
class JointSeries:
    """sensor_msgs/JointState columns; `time_ns` is header.stamp (log time where unset)."""

    time_ns: NDArray[np.int64]
    names: tuple[str, ...]
    position: FloatArray  # (N, n) [rad]
    velocity: FloatArray  # (N, n) [rad/s]
    effort: FloatArray  # (N, n)

    @classmethod
    def from_raw(cls, log_ns: list[int], raws: list[bytes]) -> JointSeries:
        batch = JointStateBatch.decode(raws)
        return cls(_stamp_or_log(batch.stamp, log_ns), batch.names, batch.position,
                   batch.velocity, batch.effort)

    def __len__(self) -> int:
        return len(self.time_ns)

    def last_per_stamp(self) -> JointSeries:
        """Without repeated copies of one stamp (see `_last_per_stamp`)."""
        i = _last_per_stamp(self.time_ns)
        if len(i) == len(self.time_ns):
            return self
        return JointSeries(self.time_ns[i], self.names, self.position[i], self.velocity[i],
                           self.effort[i])

    def select(self, names: Iterable[str]) -> JointSeries:
        """Columns reordered to `names`; BagError naming the joints that are missing."""
        names = tuple(names)
        missing = [n for n in names if n not in self.names]
        if missing:
            raise BagError(f"joint states lack joints {missing} (have {list(self.names)})")
        idx = [self.names.index(n) for n in names]
        return JointSeries(self.time_ns, names, self.position[:, idx], self.velocity[:, idx],
                           self.effort[:, idx])


@dataclass(frozen=True)
class DiagnosticSeries:
    """diagnostic_msgs/DiagnosticArray values by key (bytes), with `time_ns` per message."""

    time_ns: NDArray[np.int64]
    columns: Mapping[str, list[bytes | None]]

    @classmethod
    def from_raw(cls, log_ns: list[int], raws: list[bytes]) -> DiagnosticSeries:
        n = len(raws)
        stamps = np.empty(n, np.int64)
        cols: dict[bytes, list[bytes | None]] = {}
        rows: list[tuple[bytes, ...]] = []
        row_keys: tuple[bytes, ...] | None = None
        row_start = 0

        def flush_rows(upto: int) -> None:
            # Rows [row_start, upto) share `row_keys`: transpose them in one go.
            if row_keys is None or not rows:
                return
            seen: set[bytes] = set()
            for j, values in enumerate(zip(*rows, strict=True)):
                key = row_keys[j]
                if key in seen:
                    continue  # the first status holding a key wins
                seen.add(key)
                col = cols.get(key)
                if col is None:
                    col = cols[key] = [None] * row_start
                col.extend(values)
            for col in cols.values():
                if len(col) < upto:
                    col.extend([None] * (upto - len(col)))

        for i, raw in enumerate(raws):
            msg = decode_diagnostic_array(raw)
            stamps[i] = msg.stamp
            if msg.keys != row_keys:
                flush_rows(i)
                rows = []
                row_keys = msg.keys
                row_start = i
            rows.append(msg.values)
        flush_rows(n)
        return cls(_stamp_or_log(stamps, log_ns),
                   {k.decode("utf-8", "replace"): v for k, v in cols.items()})

    def __len__(self) -> int:
        return len(self.time_ns)

    def last_per_stamp(self) -> DiagnosticSeries:
        """Without repeated copies of one stamp (see `_last_per_stamp`)."""
        i = _last_per_stamp(self.time_ns)
        if len(i) == len(self.time_ns):
            return self
        columns = {k: [v[j] for j in i] for k, v in self.columns.items()}
        return DiagnosticSeries(self.time_ns[i], columns)

    def has(self, key: str) -> bool:
        return key in self.columns

    def floats(self, key: str) -> FloatArray:
        """A column as float64 (NaN where missing or not a number; true/false as 1/0)."""
        col = self.columns.get(key)
        if col is None:
            return np.full(len(self), np.nan)
        try:
            return np.array([b"nan" if v is None else v for v in col],
                            dtype="S").astype(np.float64)
        except ValueError:
            out = np.full(len(col), np.nan)
            for i, v in enumerate(col):
                if v is None:
                    continue
                s = v.strip().lower()
                if s in (b"true", b"false"):
                    out[i] = 1.0 if s == b"true" else 0.0
                    continue
                try:
                    out[i] = float(s)
                except ValueError:
                    pass
            return out

    def bools(self, key: str) -> NDArray[np.bool_]:
        col = self.columns.get(key)
        if col is None:
            return np.zeros(len(self), bool)
        return np.array([v is not None and v.strip().lower() in (b"true", b"1") for v in col])

    def strings(self, key: str) -> list[str]:
        col = self.columns.get(key) or [None] * len(self)
        return ["" if v is None else v.decode("utf-8", "replace") for v in col]


VALUES_TYPE = "std_msgs/msg/Float64MultiArray"


@dataclass(frozen=True)
class ValuesSeries:
    """A labelled Float64MultiArray topic (the contract's *_VALUES_LAYOUT) as float columns.

    `time_ns` is stamp_sec * 1e9 + stamp_nanosec (the header stamp of the DiagnosticArray
    twin), the log time when the layout has no stamp. Same reading interface as
    `DiagnosticSeries` (`floats`, `bools`, `has`), so the analysis takes either.
    """

    time_ns: NDArray[np.int64]
    columns: Mapping[str, FloatArray]

    @classmethod
    def from_raw(cls, log_ns: list[int], raws: list[bytes]) -> ValuesSeries:
        batch = ValuesBatch.decode(raws)
        columns = {name: batch.data[:, i] for i, name in enumerate(batch.names)}
        sec, nsec = columns.get("stamp_sec"), columns.get("stamp_nanosec")
        stamps = np.zeros(len(raws), np.int64)
        if sec is not None and nsec is not None:
            ok = np.isfinite(sec) & np.isfinite(nsec) & (sec >= 0) & (nsec >= 0)
            stamps[ok] = sec[ok].astype(np.int64) * 1_000_000_000 + nsec[ok].astype(np.int64)
        return cls(_stamp_or_log(stamps, log_ns), columns)

    def __len__(self) -> int:
        return len(self.time_ns)

    def last_per_stamp(self) -> ValuesSeries:
        i = _last_per_stamp(self.time_ns)
        if len(i) == len(self.time_ns):
            return self
        return ValuesSeries(self.time_ns[i], {k: v[i] for k, v in self.columns.items()})

    def has(self, key: str) -> bool:
        return key in self.columns

    def floats(self, key: str) -> FloatArray:
        """A column (NaN when the layout lacks it)."""
        col = self.columns.get(key)
        return np.full(len(self), np.nan) if col is None else np.asarray(col, np.float64)

    def bools(self, key: str) -> NDArray[np.bool_]:
        col = self.columns.get(key)
        return np.zeros(len(self), bool) if col is None else np.asarray(col) > 0.5


def decode_stamped_doubles(log_ns: list[int], raws: list[bytes], count: int
                           ) -> tuple[NDArray[np.int64], FloatArray]:
    """Header stamp and the `count` float64 right after a std_msgs/Header (TwistStamped: 6,
    PointStamped: 3, Vector3Stamped: 3)."""
    out = np.full((len(raws), count), np.nan)
    stamps = np.empty(len(raws), np.int64)
    for i, raw in enumerate(raws):
        stamps[i] = stamp_ns(raw)
        (n,) = np.frombuffer(raw, "<u4", count=1, offset=12)
        pos = 16 + int(n)
        pos += -(pos - 4) % 8
        if pos + 8 * count <= len(raw):
            out[i] = np.frombuffer(raw, "<f8", count=count, offset=pos)
    return _stamp_or_log(stamps, log_ns), out
