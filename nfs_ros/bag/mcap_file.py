"""MCAP files read through Foxglove's ``mcap`` library, as per-chunk batches of messages.

A complete file is read through its summary (``SeekingReader.get_summary``: schemas, channels,
statistics, chunk and metadata indexes), one chunk record at a time. A file without footer or
summary (a killed recording) is read from the start with mcap's ``StreamReader`` up to its last
whole record, and says so. mcap parses every record and decompresses and CRC-checks every chunk
(``get_chunk_data_stream``); we only locate the message records inside a decompressed chunk (one
pass over their 9-byte record headers) and hand them on per channel as index arrays into the
chunk's bytes, so the north finder's fields decode vectorised (``cdr``) without a Python object
per message: mcap's own per-message path (``breakup_chunk``) is ~10× slower at 1 kHz.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import (
    MAGIC_SIZE,
    CRCValidationError,
    StreamReader,
    get_chunk_data_stream,
    read_magic,
)
from mcap.summary import Summary
from numpy.typing import NDArray

from nfs_ros.errors import BagError

_RECORD_HEADER = 9  # opcode (uint8) + length (uint64)
_MESSAGE_PREFIX = 2 + 4 + 8 + 8  # channel id, sequence, log time, publish time
_MESSAGE, _SCHEMA, _CHANNEL = int(Opcode.MESSAGE), int(Opcode.SCHEMA), int(Opcode.CHANNEL)
# What a cut or garbled record raises inside mcap's parsers.
_PARSE_ERRORS = (McapError, struct.error, UnicodeDecodeError, ValueError, KeyError, OSError)


@dataclass(frozen=True)
class Channel:
    """An MCAP channel: one topic with its schema name (the ROS type) and metadata."""

    id: int
    topic: str
    msgtype: str
    encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True, eq=False)
class Batch:
    """Messages of one channel from one chunk, in file order.

    ``buf[starts[i]:ends[i]]`` is message i's serialized data; ``log_times`` in ns.
    """

    channel: Channel
    buf: bytes
    starts: NDArray[np.int64]
    ends: NDArray[np.int64]
    log_times: NDArray[np.int64]


@dataclass
class FileState:
    """What reading one MCAP file learnt; final once its batches are exhausted.

    Attributes:
        path: the file.
        channels: by id.
        metadata: the file's metadata records, name -> key/value map.
        counts: message count per channel id from the file's statistics (None: no summary).
        chunks: chunks read.
        footer: the file ended with its footer.
        truncated_at: byte offset where an incomplete record starts (None: none).
        dropped_bytes: bytes of that incomplete record.
    """

    path: Path
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    counts: dict[int, int] | None = None
    chunks: int = 0
    footer: bool = False
    truncated_at: int | None = None
    dropped_bytes: int = 0
    _schemas: dict[int, str] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """True when the file ended with its footer and nothing was cut."""
        return self.footer and self.truncated_at is None

    def problem(self) -> str:
        """One line saying what is wrong with an incomplete file ("" when complete)."""
        if self.truncated_at is not None:
            return (
                f"{self.path}: truncated at byte {self.truncated_at} "
                f"({self.dropped_bytes} bytes of an incomplete record dropped); "
                f"{self.chunks} complete chunks read"
            )
        if not self.footer:
            return (
                f"{self.path}: no MCAP footer or summary (recording killed?); "
                f"{self.chunks} complete chunks read"
            )
        return ""

    def add_schema(self, schema: Schema) -> None:
        self._schemas[schema.id] = schema.name

    def add_channel(self, channel: McapChannel) -> None:
        msgtype = self._schemas.get(channel.schema_id, "")
        self.channels[channel.id] = Channel(
            channel.id, channel.topic, msgtype, channel.message_encoding, dict(channel.metadata)
        )


def read_batches(path: Path, state: FileState) -> Iterator[Batch]:
    """Every message of an MCAP file as per-chunk, per-channel batches, in file order.

    ``state`` is filled as reading proceeds; check ``state.complete`` when iteration ends.

    Raises:
        BagError: not an MCAP file, not the ros2 profile, a chunk failing its CRC, or a corrupt
            (not merely cut) record.
    """
    try:
        f = path.open("rb")
    except OSError as exc:
        raise BagError(f"{path}: cannot open ({exc.strerror})") from exc
    with f:
        header = _header(f, path)
        if header.profile != "ros2":
            raise BagError(f"{path}: MCAP profile {header.profile!r}, not 'ros2'")
        summary = _summary(f)
        if summary is None:
            yield from _stream(f, path, state)
        else:
            yield from _indexed(f, path, state, *summary)


def _header(f: BinaryIO, path: Path) -> Header:
    try:
        record = next(StreamReader(f).records)
    except (StopIteration, *_PARSE_ERRORS) as exc:
        raise BagError(f"{path}: not an MCAP file, or cut before its header ({exc})") from exc
    if not isinstance(record, Header):
        raise BagError(f"{path}: MCAP file without a header record")
    return record


def _summary(f: BinaryIO) -> tuple[Summary, list[Metadata]] | None:
    """The file's summary and metadata records, or None when it has no (readable) summary."""
    try:
        f.seek(-MAGIC_SIZE, io.SEEK_END)
        read_magic(ReadDataStream(f))  # a killed recording ends in the middle of its data
        f.seek(0)
        reader = SeekingReader(f)
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            return None  # unchunked, or no index: read as a stream
        metadata = list(reader.iter_metadata())
    except _PARSE_ERRORS:
        return None  # no footer where it belongs: a killed or cut recording
    return summary, metadata


def _indexed(
    f: BinaryIO, path: Path, state: FileState, summary: Summary, metadata: list[Metadata]
) -> Iterator[Batch]:
    for schema in summary.schemas.values():
        state.add_schema(schema)
    for channel in summary.channels.values():
        state.add_channel(channel)
    for record in metadata:
        state.metadata[record.name] = dict(record.metadata)
    stats: Statistics | None = summary.statistics
    if stats is not None:
        state.counts = dict(stats.channel_message_counts)
    for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        offset = index.chunk_start_offset
        f.seek(offset)
        try:
            chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
        except (StopIteration, *_PARSE_ERRORS) as exc:
            raise BagError(f"{path}: chunk at byte {offset} cannot be read ({exc})") from exc
        if not isinstance(chunk, Chunk):
            raise BagError(f"{path}: chunk index points at a {type(chunk).__name__} record")
        yield from _chunk_batches(chunk, offset, path, state)
    state.footer = True


def _stream(f: BinaryIO, path: Path, state: FileState) -> Iterator[Batch]:
    """Read from the start, up to the last whole record."""
    size = f.seek(0, io.SEEK_END)
    f.seek(0)
    records = StreamReader(f, emit_chunks=True).records
    end = f.tell()
    loose: list[Message] = []
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except _PARSE_ERRORS as exc:
            if f.tell() < size:  # not at the end of the file: damage, not a cut
                raise BagError(f"{path}: corrupt MCAP record at byte {end} ({exc})") from exc
            if end < size:
                state.truncated_at, state.dropped_bytes = end, size - end
            break
        offset, end = end, f.tell()
        if isinstance(record, Chunk):
            if loose:
                yield from _loose_batches(loose, state)
                loose = []
            yield from _chunk_batches(record, offset, path, state)
        elif isinstance(record, Message):
            loose.append(record)
        elif isinstance(record, Schema):
            state.add_schema(record)
        elif isinstance(record, McapChannel):
            state.add_channel(record)
        elif isinstance(record, Metadata):
            state.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Statistics):
            state.counts = dict(record.channel_message_counts)
        elif isinstance(record, Footer):
            state.footer = True
    if loose:
        yield from _loose_batches(loose, state)


def _chunk_batches(chunk: Chunk, offset: int, path: Path, state: FileState) -> Iterator[Batch]:
    """The chunk's messages per channel; its schema and channel records go into ``state``."""
    try:
        stream, size = get_chunk_data_stream(chunk, validate_crc=True)
        data = stream.read(size)
    except CRCValidationError as exc:
        raise BagError(f"{path}: chunk at byte {offset} fails its CRC check") from exc
    except Exception as exc:  # unsupported compression; zstandard and lz4 have own errors
        raise BagError(f"{path}: chunk at byte {offset} cannot be decompressed ({exc})") from exc
    if size != chunk.uncompressed_size:
        raise BagError(f"{path}: chunk at byte {offset} has the wrong uncompressed size")
    unpack = struct.unpack_from
    starts: list[int] = []
    pos = 0
    while pos < size:
        if pos + _RECORD_HEADER > size:
            raise BagError(f"{path}: chunk at byte {offset} ends in a cut record")
        opcode, length = unpack("<BQ", data, pos)
        stop = pos + _RECORD_HEADER + length
        if stop > size:
            raise BagError(f"{path}: chunk at byte {offset} ends in a cut record")
        if opcode == _MESSAGE:
            starts.append(pos)
        elif opcode in (_SCHEMA, _CHANNEL):
            _register(data[pos:stop], state, path, offset)
        pos = stop
    state.chunks += 1
    if not starts:
        return
    arr = np.frombuffer(data, dtype=np.uint8)
    at = np.asarray(starts, dtype=np.int64)
    length = _gather(arr, at + 1, 8).view("<u8").ravel().astype(np.int64)
    if np.any(length < _MESSAGE_PREFIX):
        raise BagError(f"{path}: chunk at byte {offset} holds a bad message record")
    body = at + _RECORD_HEADER
    cids = _gather(arr, body, 2).view("<u2").ravel()
    logs = _gather(arr, body + 6, 8).view("<u8").ravel().astype(np.int64)
    yield from _per_channel(data, cids, body + _MESSAGE_PREFIX, body + length, logs, state)


def _register(record: bytes, state: FileState, path: Path, offset: int) -> None:
    """A schema or channel record from inside a chunk, parsed by mcap."""
    try:
        parsed = next(StreamReader(io.BytesIO(record), skip_magic=True).records)
    except (StopIteration, *_PARSE_ERRORS) as exc:
        raise BagError(f"{path}: chunk at byte {offset} holds a bad record ({exc})") from exc
    if isinstance(parsed, Schema):
        state.add_schema(parsed)
    elif isinstance(parsed, McapChannel):
        state.add_channel(parsed)


def _per_channel(
    buf: bytes,
    cids: NDArray[Any],
    starts: NDArray[np.int64],
    ends: NDArray[np.int64],
    logs: NDArray[np.int64],
    state: FileState,
) -> Iterator[Batch]:
    for cid in np.unique(cids).tolist():
        channel = state.channels.get(cid)
        if channel is None:
            raise BagError(f"{state.path}: message on undeclared channel {cid}")
        mask = cids == cid
        yield Batch(channel, buf, starts[mask], ends[mask], logs[mask])


def _gather(arr: NDArray[np.uint8], pos: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """Bytes [pos, pos+width) for every pos, as an (n, width) array (copy)."""
    return arr[pos[:, None] + np.arange(width, dtype=np.int64)]


def _loose_batches(loose: list[Message], state: FileState) -> Iterator[Batch]:
    """Batches of messages written outside chunks (unchunked MCAP files)."""
    sizes = np.fromiter((len(m.data) for m in loose), dtype=np.int64, count=len(loose))
    ends = np.cumsum(sizes)
    cids = np.fromiter((m.channel_id for m in loose), dtype=np.int64, count=len(loose))
    logs = np.fromiter((m.log_time for m in loose), dtype=np.int64, count=len(loose))
    buf = b"".join(m.data for m in loose)
    yield from _per_channel(buf, cids, ends - sizes, ends, logs, state)
