"""Record topics into a rosbag2 bag (MCAP storage) that survives a crash up to its last chunk.

rosbags' MCAP writer keeps the current chunk in memory until it reaches 1 MiB, behind a buffered
file, and writes ``metadata.yaml`` only at close: a process killed mid-recording would lose the
last 1 MiB and leave a directory that rosbag2 does not recognise. ``BagRecorder`` therefore:

- closes the chunk itself once it holds ``chunk_bytes`` or is ``flush_period`` old (a background
  thread flushes a quiet recording too), and flushes the file to the OS after every chunk, so a
  SIGKILL loses at most the messages of the last ``flush_period``;
- writes ``metadata.yaml`` at open and rewrites it (atomically) after every chunk, with the topics
  and message counts that are on disk; the final one comes from rosbags' own close;
- closes properly (MCAP summary and footer, final metadata) on every exit of its ``with`` block,
  exceptions and Ctrl-C included; ``close()`` is idempotent.

A killed recording has no MCAP footer or summary: ``nfs_ros.bag.mcap_scan`` reads it by scanning
its chunks, with a warning.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from nfs_ros.bag.qos import to_bag_qos
from nfs_ros.bag.typestore import nfs_typestore
from nfs_ros.errors import BagError

if TYPE_CHECKING:
    from rosbags.interfaces import Connection, Qos
    from rosbags.rosbag2 import Writer
    from rosbags.typesys.store import Typestore

DEFAULT_CHUNK_BYTES = 256 * 1024
DEFAULT_FLUSH_PERIOD = 1.0  # s
# metadata.yaml is rewritten after a chunk at most this often: a YAML dump under the lock costs
# milliseconds, and a killed recording is read from its chunks, not from the counts in there.
METADATA_PERIOD = 5.0  # s


@dataclass(frozen=True)
class RecordedTopic:
    """A topic registered in the bag.

    Attributes:
        topic: full topic name as recorded.
        msgtype: ROS type name, e.g. ``sensor_msgs/msg/Imu``.
        qos: the QoS profiles it was offered with.
    """

    topic: str
    msgtype: str
    qos: tuple[Qos, ...]


class BagRecorder:
    """Thread-safe rosbag2/MCAP recorder of serialized (CDR) messages.

    Example::

        with BagRecorder(path) as bag:
            bag.add_topic("/nfs/gyro/rate", "sensor_msgs/msg/Imu", qos=[endpoint.qos_profile])
            bag.write("/nfs/gyro/rate", raw_cdr, log_time_ns)
            bag.write_message("/nfs/heading", north_fix_msg, log_time_ns)
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
        flush_period: float = DEFAULT_FLUSH_PERIOD,
        compress: bool = False,
        typestore: Typestore | None = None,
    ) -> None:
        """Prepare a recorder; nothing is created before ``open()`` (or ``with``).

        Args:
            path: bag directory to create (must not exist).
            chunk_bytes: close an MCAP chunk once it holds this many bytes.
            flush_period: s; close a non-empty chunk at least this often (0 disables the timer).
            compress: zstd-compress each chunk (MCAP storage compression; rosbag2 reads it).
            typestore: type definitions; default Jazzy plus nfs_interfaces.
        """
        if chunk_bytes <= 0:
            raise ValueError(f"chunk_bytes must be > 0, got {chunk_bytes}")
        if not flush_period >= 0.0:
            raise ValueError(f"flush_period must be >= 0, got {flush_period}")
        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        self.flush_period = float(flush_period)
        self.compress = bool(compress)
        self._typestore = typestore
        self._lock = threading.RLock()
        self._writer: Writer | None = None
        self._storage: Any = None
        self._connections: dict[str, Connection] = {}
        self._topics: dict[str, RecordedTopic] = {}
        self._chunk_opened = 0.0
        self._metadata_written = -math.inf
        self._metadata_counted = False
        self._closed = False
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None

    # -- life cycle ------------------------------------------------------------------------------

    @property
    def typestore(self) -> Typestore:
        """The typestore used for message definitions and ``write_message``."""
        if self._typestore is None:
            self._typestore = nfs_typestore()
        return self._typestore

    def open(self) -> BagRecorder:
        """Create the bag directory, the MCAP file and a first metadata.yaml.

        Raises:
            BagError: the path exists or cannot be created.
        """
        from rosbags.rosbag2 import (
            CompressionFormat,
            CompressionMode,
            StoragePlugin,
            Writer,
            WriterError,
        )

        with self._lock:
            if self._writer is not None or self._closed:
                raise BagError(f"{self.path}: recorder already opened")
            try:
                writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
                if self.compress:
                    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
                writer.open()
            except (WriterError, OSError) as exc:
                raise BagError(f"{self.path}: cannot create bag ({exc})") from exc
            storage = writer.storage
            if not all(hasattr(storage, a) for a in ("chunk", "close_chunk", "bio")):
                writer.abort()
                raise BagError("unsupported rosbags version: its MCAP writer lacks chunk control")
            self._writer, self._storage = writer, storage
            self._chunk_opened = time.monotonic()
            self._write_metadata()
        if self.flush_period > 0.0:
            self._flusher = threading.Thread(
                target=self._flush_loop, name=f"bag-flush:{self.path.name}", daemon=True
            )
            self._flusher.start()
        return self

    def __enter__(self) -> BagRecorder:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Write the last chunk, the MCAP summary and footer, and the final metadata.yaml.

        Safe to call more than once and from any thread.
        """
        self._stop.set()
        flusher, self._flusher = self._flusher, None
        if flusher is not None and flusher is not threading.current_thread():
            flusher.join()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            writer, self._writer = self._writer, None
            self._storage = None
            if writer is not None:
                try:
                    writer.close()
                except OSError as exc:
                    raise BagError(f"{self.path}: cannot finish bag ({exc})") from exc

    @property
    def closed(self) -> bool:
        """True once ``close()`` ran."""
        return self._closed

    # -- topics and messages ---------------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Any] | Any = ()) -> None:
        """Register a topic before writing to it.

        Args:
            topic: full topic name, e.g. ``/nfs/gyro/rate``.
            msgtype: ROS type, e.g. ``sensor_msgs/msg/Imu`` (Jazzy or nfs_interfaces).
            qos: the QoS profile(s) the topic was offered with (rclpy ``QoSProfile``s or rosbags
                ``Qos``); recorded as ``offered_qos_profiles`` so ``ros2 bag play`` honours them.

        Raises:
            BagError: unknown type, topic already registered, recorder not open.
        """
        profiles = (qos,) if not isinstance(qos, Sequence) else tuple(qos)
        bag_qos = tuple(to_bag_qos(p) for p in profiles)
        if msgtype not in self.typestore.fielddefs:
            raise BagError(f"{self.path}: unknown message type {msgtype} for topic {topic}")
        with self._lock:
            writer = self._require_open()
            if topic in self._connections:
                raise BagError(f"{self.path}: topic {topic} registered twice")
            self._connections[topic] = writer.add_connection(
                topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(bag_qos)
            )
            self._topics[topic] = RecordedTopic(topic, msgtype, bag_qos)

    @property
    def topics(self) -> dict[str, RecordedTopic]:
        """The registered topics by name."""
        with self._lock:
            return dict(self._topics)

    def write(self, topic: str, data: bytes | memoryview, log_time_ns: int) -> None:
        """Write one serialized (CDR, with encapsulation header) message as it is.

        Args:
            topic: a registered topic.
            data: the message bytes, e.g. from an rclpy ``raw=True`` subscription.
            log_time_ns: receive time, ns since the epoch.

        Raises:
            BagError: topic not registered, recorder not open.
        """
        with self._lock:
            writer = self._require_open()
            connection = self._connections.get(topic)
            if connection is None:
                raise BagError(f"{self.path}: topic {topic} not registered (add_topic first)")
            writer.write(connection, int(log_time_ns), data)
            if self._storage.chunk.bio.tell() >= self.chunk_bytes:
                self._flush_locked()

    def write_message(self, topic: str, message: Any, log_time_ns: int) -> None:
        """Serialize a message exactly (rosbags' serializer) and write it.

        Args:
            topic: a registered topic.
            message: an rclpy message (e.g. ``nfs_interfaces.msg.NorthFix``) or a rosbags one.
            log_time_ns: ns since the epoch.
        """
        msgtype = self._topics[topic].msgtype if topic in self._topics else None
        if msgtype is None:
            raise BagError(f"{self.path}: topic {topic} not registered (add_topic first)")
        self.write(topic, serialize(message, msgtype, self.typestore), log_time_ns)

    def flush(self) -> None:
        """Close the current chunk, hand it to the OS and update metadata.yaml now."""
        with self._lock:
            if self._writer is not None:
                self._flush_locked()

    # -- internals -------------------------------------------------------------------------------

    def _require_open(self) -> Writer:
        if self._writer is None:
            state = "closed" if self._closed else "not opened"
            raise BagError(f"{self.path}: recorder {state}")
        return self._writer

    def _flush_locked(self) -> None:
        storage = self._storage
        if storage.chunk.bio.tell():
            storage.close_chunk()
        storage.bio.flush()
        self._chunk_opened = time.monotonic()
        stale = self._chunk_opened - self._metadata_written >= METADATA_PERIOD
        if stale or not self._metadata_counted:  # the first chunk is described at once
            self._write_metadata()

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_period / 4.0):
            with self._lock:
                if self._writer is None:
                    return
                age = time.monotonic() - self._chunk_opened
                if age >= self.flush_period and self._storage.chunk.bio.tell():
                    self._flush_locked()

    def _write_metadata(self) -> None:
        """metadata.yaml describing what is on disk now (rosbag2 version 9 layout)."""
        from rosbags.rosbag2.metadata import dump_qos_v9
        from ruamel.yaml import YAML

        writer = self._writer
        assert writer is not None
        self._metadata_written = time.monotonic()
        count = sum(writer.counts.values())
        self._metadata_counted = count > 0
        start = writer.min_timestamp if count else 0
        duration = max(0, writer.max_timestamp - writer.min_timestamp) if count else 0
        name = f"{self.path.name}.mcap"
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": [name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": c.topic,
                        "type": c.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": dump_qos_v9(list(self._topics[c.topic].qos)),
                        "type_description_hash": c.digest,
                    },
                    "message_count": writer.counts[c.id],
                }
                for c in writer.connections
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": {"nfs_ros.recording": "in progress (killed if this remains)"},
            "ros_distro": "rosbags",
        }
        yaml = YAML(typ="safe")
        yaml.default_flow_style = False
        text = StringIO()
        yaml.dump({"rosbag2_bagfile_information": info}, text)
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(text.getvalue(), encoding="utf-8")
        tmp.replace(self.path / "metadata.yaml")


def serialize(message: Any, msgtype: str, typestore: Typestore | None = None) -> bytes:
    """Exact CDR bytes of a message, by rosbags' serializer.

    rclpy's ``serialize_message`` appends stray bytes after a trailing empty 8-byte array, which
    rosbag2 readers then reject; converting to rosbags' message classes first avoids that.

    Args:
        message: an rclpy message or a rosbags message object of type ``msgtype``.
        msgtype: ROS type name, e.g. ``nfs_interfaces/msg/NorthFix``.
        typestore: default Jazzy plus nfs_interfaces.
    """
    store = typestore if typestore is not None else nfs_typestore()
    if type(message).__name__ != msgtype.rsplit("/", 1)[-1]:
        raise BagError(f"cannot serialize a {type(message).__name__} as {msgtype}")
    return bytes(store.serialize_cdr(to_rosbags(message, msgtype, store), msgtype))


def to_rosbags(message: Any, msgtype: str, typestore: Typestore) -> Any:
    """The rosbags message object equal to ``message`` (an rclpy message or already rosbags)."""
    import numpy as np

    cls = typestore.types[msgtype]
    if isinstance(message, cls):
        return message
    _, fields = typestore.fielddefs[msgtype]
    values: dict[str, Any] = {}
    for name, (kind, detail) in fields:
        value = getattr(message, name)
        values[name] = _convert(value, kind, detail, typestore, np)
    return cls(**values)


def _convert(value: Any, kind: int, detail: Any, typestore: Typestore, np: Any) -> Any:
    # rosbags field kinds: 1 base, 2 name (message), 3 array, 4 sequence
    from rosbags.typesys.store import Nodetype

    if kind == Nodetype.NAME:
        return to_rosbags(value, detail, typestore)
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        (sub_kind, sub_detail), *_ = detail
        if sub_kind == Nodetype.BASE and sub_detail[0] != "string":
            dtype = {
                "bool": np.bool_,
                "byte": np.uint8,
                "char": np.uint8,
                "int8": np.int8,
                "uint8": np.uint8,
                "int16": np.int16,
                "uint16": np.uint16,
                "int32": np.int32,
                "uint32": np.uint32,
                "int64": np.int64,
                "uint64": np.uint64,
                "float32": np.float32,
                "float64": np.float64,
            }[sub_detail[0]]
            if isinstance(value, bytes | bytearray):
                return np.frombuffer(value, dtype=dtype).copy()
            return np.asarray(value, dtype=dtype)
        return [_convert(v, sub_kind, sub_detail, typestore, np) for v in value]
    if isinstance(value, bytes) and len(value) == 1:  # rclpy byte/char fields
        return value[0]
    return value
