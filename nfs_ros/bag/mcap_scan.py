"""Sequential MCAP reading, chunk by chunk, that tolerates a missing summary and footer.

rosbags' MCAP reader needs the footer, so it cannot open a recording that was killed. This scanner
walks the file's records from the start (memory bounded by one chunk), yields each chunk's messages
per channel as index arrays into the chunk's bytes (for vectorised decoding), and stops at the
last complete record when the file ends early. A message index written after a chunk is used
when present (no per-message Python); otherwise the chunk's records are walked.

MCAP records: opcode (uint8), length (uint64), body. Opcodes used here: 0x01 header, 0x02 footer,
0x03 schema, 0x04 channel, 0x05 message, 0x06 chunk, 0x07 message index.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from nfs_ros.errors import BagError

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL = 0x01, 0x02, 0x03, 0x04
_OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = 0x05, 0x06, 0x07
_MESSAGE_PREFIX = 2 + 4 + 8 + 8  # channel id, sequence, log time, publish time
_MAX_RECORD = 1 << 32  # a single record larger than 4 GiB is corruption here


@dataclass(frozen=True)
class Channel:
    """An MCAP channel: one topic with its schema (message type) and metadata."""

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
class ScanState:
    """What the scan has learnt so far; complete once iteration ended."""

    path: Path
    channels: dict[int, Channel] = field(default_factory=dict)
    schemas: dict[int, str] = field(default_factory=dict)
    chunks: int = 0
    footer: bool = False
    truncated_at: int | None = None  # file offset of the first incomplete record
    dropped_bytes: int = 0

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


def _string(body: bytes, pos: int) -> tuple[str, int]:
    (size,) = struct.unpack_from("<I", body, pos)
    end = pos + 4 + size
    if end > len(body):
        raise struct.error("string beyond record")
    return body[pos + 4 : end].decode("utf-8"), end


def _string_map(body: bytes, pos: int) -> dict[str, str]:
    (size,) = struct.unpack_from("<I", body, pos)
    pos += 4
    end = pos + size
    out: dict[str, str] = {}
    while pos < end:
        key, pos = _string(body, pos)
        value, pos = _string(body, pos)
        out[key] = value
    return out


class _Scanner:
    def __init__(self, state: ScanState) -> None:
        self.state = state

    def schema(self, body: bytes) -> None:
        (sid,) = struct.unpack_from("<H", body, 0)
        name, _ = _string(body, 2)
        self.state.schemas[sid] = name

    def channel(self, body: bytes) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, pos = _string(body, 4)
        encoding, pos = _string(body, pos)
        metadata = _string_map(body, pos)
        msgtype = self.state.schemas.get(sid, "")
        self.state.channels[cid] = Channel(cid, topic, msgtype, encoding, metadata)

    def records(self, buf: bytes, base: int) -> Iterator[Batch]:
        """Walk the records of a chunk's data (or of top-level messages) one by one."""
        unpack = struct.unpack_from
        size = len(buf)
        pos = 0
        cids: list[int] = []
        logs: list[int] = []
        starts: list[int] = []
        ends: list[int] = []
        while pos < size:
            if pos + 9 > size:
                raise BagError(f"{self.state.path}: chunk at byte {base} has a cut record")
            op, length = unpack("<BQ", buf, pos)
            body = pos + 9
            stop = body + length
            if stop > size:
                raise BagError(f"{self.state.path}: chunk at byte {base} has a cut record")
            if op == _OP_MESSAGE:
                if length < _MESSAGE_PREFIX:
                    raise BagError(f"{self.state.path}: bad message record in chunk at {base}")
                cid, _, log_time = unpack("<HIQ", buf, body)
                cids.append(cid)
                logs.append(log_time)
                starts.append(body + _MESSAGE_PREFIX)
                ends.append(stop)
            elif op == _OP_SCHEMA:
                self.schema(buf[body:stop])
            elif op == _OP_CHANNEL:
                self.channel(buf[body:stop])
            pos = stop
        yield from self.batches(
            buf, np.asarray(cids), np.asarray(starts), np.asarray(ends), np.asarray(logs)
        )

    def batches(
        self,
        buf: bytes,
        cids: NDArray[np.int64],
        starts: NDArray[np.int64],
        ends: NDArray[np.int64],
        logs: NDArray[np.int64],
    ) -> Iterator[Batch]:
        if cids.size == 0:
            return
        for cid in np.unique(cids):
            channel = self.state.channels.get(int(cid))
            if channel is None:
                raise BagError(f"{self.state.path}: message on undeclared channel {cid}")
            mask = cids == cid
            yield Batch(
                channel,
                buf,
                starts[mask].astype(np.int64),
                ends[mask].astype(np.int64),
                logs[mask].astype(np.int64),
            )

    def indexed(self, buf: bytes, indexes: list[bytes]) -> Iterator[Batch] | None:
        """Batches from the message indexes after a chunk, or None when they do not fit it."""
        arr = np.frombuffer(buf, dtype=np.uint8)
        pieces: list[tuple[int, NDArray[np.int64], NDArray[np.int64]]] = []
        for body in indexes:
            (cid, nbytes) = struct.unpack_from("<HI", body, 0)
            if nbytes % 16 or 6 + nbytes > len(body):
                return None
            pairs = np.frombuffer(body, dtype="<u8", count=nbytes // 8, offset=6).reshape(-1, 2)
            pieces.append((cid, pairs[:, 0].astype(np.int64), pairs[:, 1].astype(np.int64)))
        if not pieces or any(c not in self.state.channels for c, _, _ in pieces):
            return None
        out: list[Batch] = []
        covered = 0
        for cid, logs, offsets in pieces:
            order = np.argsort(offsets, kind="stable")
            logs, offsets = logs[order], offsets[order]
            if offsets.size and (offsets[-1] + 9 + _MESSAGE_PREFIX > arr.size or offsets[0] < 0):
                return None
            if not np.all(arr[offsets] == _OP_MESSAGE):
                return None
            length = _gather(arr, offsets + 1, 8).view("<u8").ravel().astype(np.int64)
            ends = offsets + 9 + length
            if np.any(ends > arr.size) or np.any(length < _MESSAGE_PREFIX):
                return None
            covered += int(np.sum(ends - offsets))
            starts = offsets + 9 + _MESSAGE_PREFIX
            out.append(Batch(self.state.channels[cid], buf, starts, ends, logs))
        # a chunk that also holds schema or channel records must be walked: the index skips them
        return iter(out) if covered == arr.size else None


def _gather(arr: NDArray[np.uint8], pos: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """Bytes [pos, pos+width) for every pos, as an (n, width) array (copy)."""
    return arr[pos[:, None] + np.arange(width, dtype=np.int64)]


def _read_record(f: BinaryIO, state: ScanState) -> tuple[int, bytes] | None:
    """The next top-level record (opcode, body); None at a clean end or at a cut."""
    start = f.tell()
    head = f.read(9)
    if not head:
        return None
    if len(head) < 9:
        state.truncated_at, state.dropped_bytes = start, len(head)
        return None
    op, length = struct.unpack("<BQ", head)
    if length > _MAX_RECORD:
        raise BagError(f"{state.path}: corrupt MCAP record at byte {start} (length {length})")
    body = f.read(length)
    if len(body) < length:
        state.truncated_at, state.dropped_bytes = start, 9 + len(body)
        return None
    return op, body


def _decompress(body: bytes, state: ScanState, offset: int) -> bytes:
    _, _, uncompressed_size, crc = struct.unpack_from("<QQQI", body, 0)
    compression, pos = _string(body, 28)
    (size,) = struct.unpack_from("<Q", body, pos)
    pos += 8
    data = body[pos : pos + size]
    if len(data) != size:
        raise BagError(f"{state.path}: chunk at byte {offset} is shorter than declared")
    if compression == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found,unused-ignore]
        except ImportError:
            from backports import zstd
        data = zstd.decompress(data)
    elif compression == "lz4":
        from lz4.frame import decompress

        data = decompress(data)
    elif compression:
        raise BagError(f"{state.path}: unsupported MCAP chunk compression {compression!r}")
    if len(data) != uncompressed_size:
        raise BagError(f"{state.path}: chunk at byte {offset} has the wrong uncompressed size")
    if crc and zlib.crc32(data) != crc:
        raise BagError(f"{state.path}: chunk at byte {offset} fails its CRC check")
    return data


def scan(path: Path, state: ScanState) -> Iterator[Batch]:
    """Every message of an MCAP file as per-chunk, per-channel batches, in file order.

    ``state`` is filled as the scan proceeds (channels, chunk count, footer, truncation); check
    ``state.complete`` when iteration ends.

    Raises:
        BagError: not an MCAP file, not the ros2 profile, or a corrupt (not merely cut) record.
    """
    try:
        f = path.open("rb")
    except OSError as exc:
        raise BagError(f"{path}: cannot open ({exc.strerror})") from exc
    with f:
        if f.read(8) != MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic)")
        scanner = _Scanner(state)
        first = _read_record(f, state)
        if first is None or first[0] != _OP_HEADER:
            raise BagError(f"{path}: MCAP file without a header record (empty or cut)")
        try:
            profile, _ = _string(first[1], 0)
        except (struct.error, UnicodeDecodeError) as exc:
            raise BagError(f"{path}: corrupt MCAP header") from exc
        if profile != "ros2":
            raise BagError(f"{path}: MCAP profile {profile!r}, not 'ros2'")
        pending: tuple[int, bytes] | None = None  # a chunk waiting for its message indexes
        indexes: list[bytes] = []
        loose: list[tuple[int, bytes]] = []  # top-level messages outside chunks
        while True:
            offset = f.tell()
            record = _read_record(f, state)
            if record is not None and record[0] == _OP_MESSAGE_INDEX and pending is not None:
                indexes.append(record[1])
                continue
            if pending is not None:
                chunk_offset, data = pending
                batches = scanner.indexed(data, indexes) if indexes else None
                yield from batches if batches is not None else scanner.records(data, chunk_offset)
                state.chunks += 1
                pending, indexes = None, []
            if record is None:
                break
            op, body = record
            try:
                if op == _OP_CHUNK:
                    pending = (offset, _decompress(body, state, offset))
                elif op == _OP_MESSAGE:
                    loose.append((offset, body))
                elif op == _OP_SCHEMA:
                    scanner.schema(body)
                elif op == _OP_CHANNEL:
                    scanner.channel(body)
                elif op == _OP_FOOTER:
                    state.footer = True
                    break
            except (struct.error, UnicodeDecodeError) as exc:
                raise BagError(f"{path}: corrupt MCAP record at byte {offset}") from exc
        if loose:
            yield from _loose_batches(scanner, loose)


def _loose_batches(scanner: _Scanner, loose: list[tuple[int, bytes]]) -> Iterator[Batch]:
    """Batches of messages written outside chunks (unchunked MCAP files)."""
    parts: list[bytes] = []
    cids, starts, ends, logs = [], [], [], []
    pos = 0
    for _, body in loose:
        cid, _, log_time = struct.unpack_from("<HIQ", body, 0)
        cids.append(cid)
        logs.append(log_time)
        starts.append(pos + _MESSAGE_PREFIX)
        ends.append(pos + len(body))
        parts.append(body)
        pos += len(body)
    yield from scanner.batches(
        b"".join(parts), np.asarray(cids), np.asarray(starts), np.asarray(ends), np.asarray(logs)
    )
