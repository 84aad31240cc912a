"""A compact in-memory list of the MCAP summary's chunk indexes, for long recordings.

The `mcap` writer keeps one `ChunkIndex` object per chunk until `finish()` writes the summary:
with its per-channel `message_index_offsets` dict that is about 1 KB per chunk, and the recorder
closes a chunk every `flush_period` (0.25 s) so a crash loses little: 4.3 kB/s, 15 MB an hour,
the recorder's whole memory growth (issue 12; measured with scripts/recorder_memory.py). Here each
chunk costs 41 bytes in flat arrays (about 46 with the arrays' spare room: 0.18 kB/s, 0.7 MB an
hour at 4 chunks/s; test/safety/test_recorder.py measures it). The per-channel
`message_index_offsets` (which rosbags' reader needs to pick chunks by topic) are not kept: at
`finish()` they are read back from the file, where the message index records follow each chunk
(a few kB per chunk, read once at close).
"""

from __future__ import annotations

import struct
from array import array
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from mcap.records import ChunkIndex

# (name, array type): times and file offsets int64; a chunk and its indexes are < 4 GiB.
_FIELDS = (("message_start_time", "q"), ("message_end_time", "q"), ("chunk_start_offset", "q"),
           ("chunk_length", "I"), ("message_index_length", "I"), ("compressed_size", "I"),
           ("uncompressed_size", "I"))


class CompactChunkIndices:
    """List-like (`append`, `len`, iteration) stand-in for the writer's list of ChunkIndex."""

    def __init__(self, path: Path, stream: Any) -> None:
        self._path = path
        self._stream = stream  # flushed before the file is read back
        self._columns = [array(code) for _name, code in _FIELDS]
        self._compression: list[str] = []  # one value per distinct compression (a few)
        self._which = array("B")

    def append(self, index: ChunkIndex) -> None:
        for column, (name, _code) in zip(self._columns, _FIELDS, strict=True):
            column.append(getattr(index, name))
        if index.compression not in self._compression:
            self._compression.append(index.compression)
        self._which.append(self._compression.index(index.compression))

    def __len__(self) -> int:
        return len(self._which)

    def __iter__(self) -> Iterator[ChunkIndex]:
        self._stream.flush()
        with open(self._path, "rb") as f:
            for i, which in enumerate(self._which):
                v = {name: column[i] for column, (name, _c) in zip(self._columns, _FIELDS,
                                                                   strict=True)}
                # the chunk's message index records follow it in the file
                start = v["chunk_start_offset"] + v["chunk_length"]
                f.seek(start)
                offsets = _message_index_offsets(f.read(v["message_index_length"]), start)
                yield ChunkIndex(message_index_offsets=offsets,
                                 compression=self._compression[which], **v)

    @property
    def nbytes(self) -> int:
        return sum(c.itemsize * len(c) for c in self._columns) + len(self._which)


_RECORD = struct.Struct("<BQ")
_CHANNEL = struct.Struct("<H")


def _message_index_offsets(block: bytes, start: int) -> dict[int, int]:
    """channel id -> file offset of its MessageIndex record, in the records after a chunk."""
    out: dict[int, int] = {}
    p = 0
    while p + _RECORD.size <= len(block):
        opcode, length = _RECORD.unpack_from(block, p)
        if opcode == Opcode.MESSAGE_INDEX:
            out[_CHANNEL.unpack_from(block, p + _RECORD.size)[0]] = start + p
        p += _RECORD.size + length
    return out


def compact_chunk_indices(writer: object, path: Path, stream: Any) -> CompactChunkIndices:
    """Give an `mcap.writer.Writer` (mcap 1.6) writing `stream` (the file `path`) the compact
    list; call before the first chunk."""
    attr = "_Writer__chunk_indices"
    if not isinstance(getattr(writer, attr, None), list):
        raise RuntimeError("mcap.writer.Writer has no chunk index list (mcap version changed?)")
    compact = CompactChunkIndices(path, stream)
    setattr(writer, attr, compact)
    return compact
