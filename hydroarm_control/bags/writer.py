"""Crash-tolerant rosbag2 writer: MCAP written through the `mcap` library, small flushed chunks.

Why not rosbags' `Writer`: it buffers 1 MiB chunks and writes metadata.yaml only on close, so a
`kill -9` loses tens of seconds and leaves a bag no tool opens. `BagWriter` instead

- closes the current chunk and flushes it to the OS at least every `flush_period` (0.25 s by
  default; the file survives a killed process because the data is already in the page cache),
- writes metadata.yaml at open and refreshes it every `metadata_period` (1 s), atomically,
- writes run information as an MCAP metadata record at open (so `recover` finds it), and in
  metadata.yaml `custom_data` (rosbag2 metadata version 9),
- writes rosbag2's own "rosbag2" metadata record (serialized_metadata) at open and at close, as
  rosbag2_storage_mcap does, so a lone .mcap keeps custom_data and ros_distro,
- on close writes the MCAP summary (chunk indexes, statistics) and the final metadata.yaml.

After a crash the MCAP lacks its summary and footer; `hydroarm_control.bags.recover` rebuilds
them from the complete chunks. Every OSError (unwritable path, ENOSPC) becomes a `BagWriteError`
naming the bag and the cause; once failed the writer raises the same error on every call.
"""

from __future__ import annotations

import errno
import os
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Literal

import yaml
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from hydroarm_control.bags.chunk_index import compact_chunk_indices
from hydroarm_control.bags.errors import BagWriteError
from hydroarm_control.bags.metadata import (
    ROSBAG2_RECORD,
    RUN_INFO_KEY,
    BagMetadata,
    TopicRecord,
    encode_run_info,
    rosbag2_record,
    write_metadata,
)
from hydroarm_control.bags.schemas import RELIABLE, QosProfile, message_schema

Compression = Literal["zstd", "lz4", "none"]
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}
LIBRARY = "hydroarm-bags"
RUN_INFO_RECORD = "hydroarm_run_info"  # MCAP metadata record name (key "json")


def mcap_file_name(bag_dir: Path) -> str:
    """rosbag2's naming of the first storage file: `<bag directory name>_0.mcap`."""
    return f"{bag_dir.name}_0.mcap"


def _default_opener(path: Path) -> BinaryIO:
    return open(path, "xb")  # noqa: SIM115 (owned and closed by BagWriter)


class BagWriter:
    """Write one rosbag2 directory (metadata.yaml + one .mcap). Use as a context manager.

    `write()` takes CDR bytes as received from a raw subscription; times are in ns.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: Compression = "zstd",
        chunk_size: int = 512 * 1024,
        flush_period: float = 0.25,
        metadata_period: float = 1.0,
        run_info: Mapping[str, Any] | str | None = None,
        custom_data: Mapping[str, str] | None = None,
        min_free_bytes: int = 0,
        opener: Callable[[Path], BinaryIO] | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if compression not in _COMPRESSION:
            raise BagWriteError(f"unknown compression {compression!r}; use zstd, lz4 or none")
        if flush_period <= 0 or metadata_period <= 0:
            raise BagWriteError("flush_period and metadata_period must be > 0 s")
        self.path = Path(path)
        self.mcap_path = self.path / mcap_file_name(self.path)
        self.compression: Compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_period = float(flush_period)
        self.metadata_period = float(metadata_period)
        self.min_free_bytes = int(min_free_bytes)
        self.custom_data: dict[str, str] = dict(custom_data or {})
        if run_info is not None:
            self.custom_data[RUN_INFO_KEY] = encode_run_info(run_info)
        self._opener = opener or _default_opener
        self._monotonic = monotonic
        self._stream: BinaryIO | None = None
        self._mcap: McapWriter | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}  # topic -> channel id
        self._topics: dict[int, TopicRecord] = {}
        self._counts: dict[int, int] = {}
        self._start_ns = 2**63 - 1
        self._end_ns = 0
        self._last_flush = 0.0
        self._last_metadata = 0.0
        self._dirty = False
        self._error: BagWriteError | None = None
        self.closed = False

    # ---- lifecycle ----------------------------------------------------------------------

    def open(self) -> BagWriter:
        """Create the bag directory and file; BagWriteError if the path exists or is unusable."""
        if self.path.exists():
            raise BagWriteError(f"{self.path} exists already; not overwriting a bag")
        try:
            self.path.mkdir(parents=True)
        except OSError as err:
            raise BagWriteError(
                f"cannot create bag directory {self.path}: {err.strerror or err}") from err
        if self.min_free_bytes:
            free = shutil.disk_usage(self.path).free
            if free < self.min_free_bytes:
                raise BagWriteError(
                    f"only {free / 1e6:.1f} MB free on the disk of {self.path} "
                    f"(need at least {self.min_free_bytes / 1e6:.1f} MB)")
        try:
            self._stream = self._opener(self.mcap_path)
            self._mcap = McapWriter(self._stream, chunk_size=self.chunk_size,
                                    compression=_COMPRESSION[self.compression])
            # flat memory over long runs (chunk_index.py)
            compact_chunk_indices(self._mcap, self.mcap_path, self._stream)
            self._mcap.start(profile="ros2", library=LIBRARY)
            if RUN_INFO_KEY in self.custom_data:
                self._mcap.add_metadata(RUN_INFO_RECORD, {"json": self.custom_data[RUN_INFO_KEY]})
            self._write_rosbag2_record()  # custom_data and ros_distro survive a crash
            self._stream.flush()
        except OSError as err:
            raise self._fail("cannot create", err) from err
        self._write_metadata()
        now = self._monotonic()
        self._last_flush = self._last_metadata = now
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # ---- topics and messages ------------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicRecord]:
        return {t.name: t for t in self.topic_records()}

    def topic_records(self) -> tuple[TopicRecord, ...]:
        return tuple(
            TopicRecord(t.name, t.msgtype, t.rihs01, t.qos, self._counts[cid])
            for cid, t in self._topics.items()
        )

    def channel(self, topic: str) -> int | None:
        return self._channels.get(topic)

    def add_topic(self, topic: str, msgtype: str,
                  qos: QosProfile | Sequence[QosProfile] = RELIABLE) -> int:
        """Register a topic (once) and return its channel id for `write`. `qos`: the profile
        of each publisher (rosbag2's offered_qos_profiles: one entry per publisher)."""
        self._check_open()
        assert self._mcap is not None
        if topic in self._channels:
            cid = self._channels[topic]
            if self._topics[cid].msgtype != msgtype:
                raise BagWriteError(
                    f"topic {topic} already recorded as {self._topics[cid].msgtype}, "
                    f"not {msgtype}")
            return cid
        schema = message_schema(msgtype)
        try:
            if msgtype not in self._schemas:
                self._schemas[msgtype] = self._mcap.register_schema(
                    name=msgtype, encoding="ros2msg", data=schema.definition.encode())
            offered = (qos,) if isinstance(qos, QosProfile) else tuple(qos)
            qos_yaml = yaml.safe_dump([q.as_metadata() for q in offered],
                                      sort_keys=False).strip()
            cid = self._mcap.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[msgtype],
                metadata={"offered_qos_profiles": qos_yaml, "topic_type_hash": schema.rihs01})
        except OSError as err:
            raise self._fail("cannot write", err) from err
        self._channels[topic] = cid
        self._topics[cid] = TopicRecord(topic, msgtype, schema.rihs01, offered, 0)
        self._counts[cid] = 0
        self._dirty = True
        return cid

    def set_offered(self, topic: str, qos: Sequence[QosProfile]) -> None:
        """Publishers found after the channel was written: metadata.yaml lists them all (the
        MCAP channel keeps the profiles known when its first message came)."""
        cid = self._channels.get(topic)
        if cid is None or not qos:
            return
        t = self._topics[cid]
        if t.qos != tuple(qos):
            self._topics[cid] = TopicRecord(t.name, t.msgtype, t.rihs01, tuple(qos), t.count)
            self._dirty = True

    def write(self, channel: int, log_time_ns: int, data: bytes | memoryview,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message; flushes when `flush_period` has passed."""
        self._check_open()
        assert self._mcap is not None
        if channel not in self._counts:
            raise BagWriteError(f"{self.path}: unknown channel id {channel}")
        t = int(log_time_ns)
        count = self._counts[channel]
        try:
            publish = t if publish_time_ns is None else int(publish_time_ns)
            self._mcap.add_message(channel_id=channel, log_time=t, data=bytes(data),
                                   publish_time=publish,
                                   sequence=count)
        except OSError as err:
            raise self._fail("cannot write", err) from err
        self._counts[channel] = count + 1
        if t < self._start_ns:
            self._start_ns = t
        if t > self._end_ns:
            self._end_ns = t
        self._dirty = True
        self.tick()

    def tick(self) -> None:
        """Flush the open chunk and refresh metadata.yaml when their periods have passed.

        The recorder calls this from a wall-clock timer as well, so idle periods get flushed.
        """
        if self._mcap is None or self._error is not None:
            return
        now = self._monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()
            self._last_flush = now
        if self._dirty and now - self._last_metadata >= self.metadata_period:
            self._write_metadata()
            self._last_metadata = now

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS."""
        self._check_open()
        assert self._mcap is not None
        try:
            self._mcap.flush()
        except OSError as err:
            raise self._fail("cannot write", err) from err

    def close(self) -> None:
        """Write the MCAP summary and the final metadata.yaml. Safe to call twice."""
        if self.closed:
            return
        self.closed = True
        if self._mcap is None or self._stream is None:
            return
        try:
            if self._error is None:
                self._write_rosbag2_record()  # the final one: rosbag2 reads the last
                self._mcap.finish()
                self._stream.flush()
        except OSError as err:
            self._fail("cannot finish", err)
        finally:
            try:
                self._stream.close()
            except OSError as err:
                if self._error is None:
                    self._fail("cannot close", err)
        if self._error is not None:
            raise self._error
        self._write_metadata()

    # ---- internals ----------------------------------------------------------------------

    def metadata(self) -> BagMetadata:
        return BagMetadata(
            files=(self.mcap_path.name,), topics=self.topic_records(),
            start_ns=self._start_ns if self._end_ns else 0, end_ns=self._end_ns,
            compression="" if self.compression == "none" else self.compression,
            custom_data=dict(self.custom_data),
        )

    def _write_rosbag2_record(self) -> None:
        """rosbag2's MCAP storage record: Metadata "rosbag2", key "serialized_metadata", the
        bag's metadata as rosbag2 serialises it (so a lone .mcap keeps custom_data and
        ros_distro; rosbag2_storage_mcap reads the last such record)."""
        assert self._mcap is not None
        self._mcap.add_metadata(ROSBAG2_RECORD, rosbag2_record(self.metadata()))

    def _write_metadata(self) -> None:
        try:
            write_metadata(self.path, self.metadata())
        except BagWriteError as err:
            self._error = err
            raise
        self._dirty = False

    def _check_open(self) -> None:
        if self._error is not None:
            raise self._error
        if self._mcap is None or self.closed:
            raise BagWriteError(f"{self.path}: bag is not open")

    def _fail(self, what: str, err: OSError) -> BagWriteError:
        if err.errno == errno.ENOSPC:
            reason = "disk full (No space left on device)"
        else:
            reason = err.strerror or str(err)
        self._error = BagWriteError(f"{what} bag file {self.mcap_path}: {reason}")
        return self._error
