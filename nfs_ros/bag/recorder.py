"""Record topics into a rosbag2 bag (MCAP storage) that survives a crash up to its last chunk.

The MCAP file is written by Foxglove's ``mcap`` Writer (chunked, chunk CRCs, message and chunk
indexes, statistics, summary); ``metadata.yaml`` (rosbag2 version 9) is written by us.
``BagRecorder``:

- closes the current chunk (``Writer.flush``: the chunk and its indexes go to the OS) once it
  holds ``chunk_bytes`` of messages or is ``flush_period`` old (a background thread flushes a
  quiet recording too), so a SIGKILL loses at most the messages of the last ``flush_period``;
- writes ``metadata.yaml`` at open and rewrites it (atomically) after every chunk, with the
  topics and message counts that are on disk then, and once more at close;
- records what the fix was made of (``custom_data``: parameters, request, version, plan; see
  ``nfs_ros.bag.provenance``) in metadata.yaml's ``custom_data`` and in an MCAP metadata record
  ``nfs_ros`` at the start of the file, so a killed recording keeps it too;
- closes properly (MCAP summary and footer, final metadata) on every exit of its ``with`` block,
  exceptions and Ctrl-C included; ``close()`` is idempotent.

A killed recording has no MCAP footer or summary: ``nfs_ros.bag.reader`` reads it with mcap's
stream reader up to its last whole chunk, with a warning.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, BinaryIO

from nfs_ros.bag.provenance import METADATA_RECORD, RECORDING_KEY, package_version
from nfs_ros.bag.qos import to_bag_qos
from nfs_ros.bag.typestore import nfs_typestore
from nfs_ros.errors import BagError

if TYPE_CHECKING:
    from mcap.writer import Writer
    from rosbags.interfaces import Qos
    from rosbags.typesys.store import Typestore

DEFAULT_CHUNK_BYTES = 256 * 1024
DEFAULT_FLUSH_PERIOD = 1.0  # s
_MESSAGE_RECORD = 9 + 22  # MCAP message record: header + channel, sequence and two times
_NEVER = 1 << 62  # chunk size given to mcap's Writer: chunks are closed by us only
_PLACEHOLDER = 7_395_028_164_000_000_000  # + i: the i-th number of a metadata.yaml template


@dataclass(frozen=True)
class RecordedTopic:
    """A topic registered in the bag.

    Attributes:
        topic: full topic name as recorded.
        msgtype: ROS type name, e.g. ``sensor_msgs/msg/Imu``.
        qos: the QoS profiles it was offered with.
        type_hash: the type's RIHS01 hash (rosbag2's ``type_description_hash``).
    """

    topic: str
    msgtype: str
    qos: tuple[Qos, ...]
    type_hash: str


class BagRecorder:
    """Thread-safe rosbag2/MCAP recorder of serialized (CDR) messages.

    Example::

        with BagRecorder(path, custom_data=provenance.custom_data(...)) as bag:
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
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        """Prepare a recorder; nothing is created before ``open()`` (or ``with``).

        Args:
            path: bag directory to create (must not exist).
            chunk_bytes: close an MCAP chunk once it holds this many bytes.
            flush_period: s; close a non-empty chunk at least this often (0 disables the timer).
            compress: zstd-compress each chunk (MCAP storage compression; rosbag2 reads it).
            typestore: type definitions; default Jazzy plus nfs_interfaces.
            custom_data: string key/values describing the recording (rosbag2 ``custom_data``),
                e.g. ``nfs_ros.bag.provenance.custom_data(...)``.
        """
        if chunk_bytes <= 0:
            raise ValueError(f"chunk_bytes must be > 0, got {chunk_bytes}")
        if not flush_period >= 0.0:
            raise ValueError(f"flush_period must be >= 0, got {flush_period}")
        data = dict(custom_data or {})
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in data.items()):
            raise ValueError("custom_data keys and values must be strings")
        self.path = Path(path)
        self.chunk_bytes = int(chunk_bytes)
        self.flush_period = float(flush_period)
        self.compress = bool(compress)
        self.custom_data = data
        self._typestore = typestore
        self._lock = threading.RLock()
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, RecordedTopic] = {}
        #: metadata.yaml with placeholders for its numbers, by (final, number of topics)
        self._metadata_templates: dict[tuple[bool, int], tuple[str, dict[str, int]]] = {}
        self._counts: dict[str, int] = {}  # on disk (in closed chunks)
        self._pending: dict[str, int] = {}  # in the open chunk
        self._pending_bytes = 0
        self._first_ns = math.inf
        self._last_ns = -math.inf
        self._chunk_opened = 0.0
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
        prepare()
        from mcap.writer import CompressionType, Writer

        with self._lock:
            if self._writer is not None or self._closed:
                raise BagError(f"{self.path}: recorder already opened")
            try:
                self.path.mkdir(parents=True, exist_ok=False)
                self._file = (self.path / self.file_name).open("xb")
            except OSError as exc:
                raise BagError(f"{self.path}: cannot create bag ({exc})") from exc
            self._writer = Writer(
                self._file,
                chunk_size=_NEVER,
                compression=CompressionType.ZSTD if self.compress else CompressionType.NONE,
                enable_data_crcs=True,
            )
            self._writer.start(profile="ros2", library=_library())
            if self.custom_data:
                self._writer.add_metadata(METADATA_RECORD, self.custom_data)
            self._file.flush()
            self._chunk_opened = time.monotonic()
            self._write_metadata(final=False)
        if self.flush_period > 0.0:
            self._flusher = threading.Thread(
                target=self._flush_loop, name=f"bag-flush:{self.path.name}", daemon=True
            )
            self._flusher.start()
        return self

    @property
    def file_name(self) -> str:
        """The MCAP file's name inside the bag directory (rosbag2's ``<bag>.mcap``)."""
        return f"{self.path.name}.mcap"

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
            file, self._file = self._file, None
            if writer is None or file is None:
                return
            try:
                self._commit_pending()
                # what rosbag2's own MCAP storage leaves in the file for tools without the yaml
                writer.add_metadata("rosbag2", {"serialized_metadata": self._metadata_text(True)})
                writer.finish()
                file.close()
                self._write_metadata(final=True)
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
        store = self.typestore
        if msgtype not in store.fielddefs:
            raise BagError(f"{self.path}: unknown message type {msgtype} for topic {topic}")
        with self._lock:
            writer = self._require_open()
            if topic in self._channels:
                raise BagError(f"{self.path}: topic {topic} registered twice")
            type_hash = store.hash_rihs01(msgtype)
            if msgtype not in self._schemas:
                msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
                self._schemas[msgtype] = writer.register_schema(
                    msgtype, "ros2msg", msgdef.encode("utf-8")
                )
            channel_meta = {
                "offered_qos_profiles": _yaml(_qos_list(bag_qos)) if bag_qos else "",
                "topic_type_hash": type_hash,
            }
            self._channels[topic] = writer.register_channel(
                topic, "cdr", self._schemas[msgtype], channel_meta
            )
            self._topics[topic] = RecordedTopic(topic, msgtype, bag_qos, type_hash)
            self._counts[topic] = self._pending[topic] = 0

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
        self.write_many(topic, (data,), log_time_ns)

    def write_many(
        self, topic: str, messages: Iterable[bytes | memoryview], log_time_ns: int
    ) -> None:
        """:meth:`write` of each message (received together at ``log_time_ns``), in order."""
        with self._lock:
            writer = self._require_open()
            channel = self._channels.get(topic)
            if channel is None:
                raise BagError(f"{self.path}: topic {topic} not registered (add_topic first)")
            stamp = int(log_time_ns)
            self._first_ns = min(self._first_ns, stamp)
            self._last_ns = max(self._last_ns, stamp)
            for data in messages:
                sequence = self._counts[topic] + self._pending[topic]
                writer.add_message(channel, stamp, bytes(data), stamp, sequence)
                self._pending[topic] += 1
                self._pending_bytes += _MESSAGE_RECORD + len(data)
                if self._pending_bytes >= self.chunk_bytes:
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

    def _commit_pending(self) -> None:
        for topic, n in self._pending.items():
            self._counts[topic] += n
            self._pending[topic] = 0
        self._pending_bytes = 0

    def _flush_locked(self) -> None:
        assert self._writer is not None
        try:
            self._writer.flush()  # the chunk, its message indexes, the file's buffer to the OS
            self._chunk_opened = time.monotonic()
            if self._pending_bytes:
                self._commit_pending()
                self._write_metadata(final=False)
        except OSError as exc:
            raise BagError(f"{self.path}: cannot write the bag ({exc})") from exc

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_period / 4.0):
            with self._lock:
                if self._writer is None:
                    return
                age = time.monotonic() - self._chunk_opened
                if age >= self.flush_period and self._pending_bytes:
                    self._flush_locked()

    def _metadata_text(self, final: bool) -> str:
        """metadata.yaml describing what is on disk now (rosbag2 version 9 layout)."""
        count = sum(self._counts.values())
        numbers = {
            "start": int(self._first_ns) if count else 0,
            "duration": int(self._last_ns - self._first_ns) if count else 0,
            "count": count,
            **{f"topic {i}": self._counts[t] for i, t in enumerate(self._topics)},
        }
        # It is rewritten after every chunk and only its numbers change: the YAML is made once
        # with a placeholder for each number (the dump cost 6 ms, ~1 % of a core at 1 kHz)
        key = (final, len(self._topics))
        template = self._metadata_templates.get(key)
        if template is None:
            placeholders = {name: _PLACEHOLDER + i for i, name in enumerate(numbers)}
            text = self._metadata_yaml(final, placeholders)
            if all(text.count(str(p)) == (1 if n.startswith("topic") else 2)
                   for n, p in placeholders.items()):  # fmt: skip
                template = self._metadata_templates[key] = (text, placeholders)
            else:  # a placeholder's digits elsewhere in the text (never seen): no template
                return self._metadata_yaml(final, numbers)
        text, placeholders = template
        for name, placeholder in placeholders.items():
            text = text.replace(str(placeholder), str(numbers[name]))
        return text

    def _metadata_yaml(self, final: bool, numbers: Mapping[str, int]) -> str:
        start, duration, count = numbers["start"], numbers["duration"], numbers["count"]
        custom = dict(self.custom_data)
        custom[RECORDING_KEY] = "complete" if final else "in progress (killed if this remains)"
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.topic,
                        "type": t.msgtype,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": _qos_list(t.qos),
                        "type_description_hash": t.type_hash,
                    },
                    "message_count": numbers[f"topic {i}"],
                }
                for i, t in enumerate(self._topics.values())
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [
                {
                    "path": self.file_name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": count,
                }
            ],
            "custom_data": custom,
            "ros_distro": "jazzy",
        }
        return _yaml({"rosbag2_bagfile_information": info})

    def _write_metadata(self, final: bool) -> None:
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(self._metadata_text(final), encoding="utf-8")
        tmp.replace(self.path / "metadata.yaml")


_PREPARE_LOCK = threading.Lock()


def prepare() -> None:
    """Import and build what a first recording needs (mcap's writer, rosbags' metadata dumper,
    the typestore: ~0.8 s of CPU), e.g. while a node configures, so that its first recording
    does not spend it while 1 kHz streams arrive. Once per process; ``open()`` calls it, so a
    bag opened while another thread prepares waits for that (not for the import system's
    locks, which a second thread importing the same modules can meet half-built)."""
    with _PREPARE_LOCK:
        import yaml  # noqa: F401
        from mcap.writer import Writer  # noqa: F401
        from rosbags.rosbag2.metadata import dump_qos_v9  # noqa: F401

        nfs_typestore()
        _library()


@functools.cache
def _library() -> str:
    from importlib.metadata import version

    return f"nfs_ros {package_version()}, mcap-python {version('mcap')}"


def _qos_list(qos: Sequence[Qos]) -> list[dict[str, Any]]:
    from rosbags.rosbag2.metadata import dump_qos_v9

    dumped: list[dict[str, Any]] = dump_qos_v9(list(qos))  # type: ignore[assignment]
    return dumped


def _yaml(data: Any) -> str:
    """Block-style YAML, key order kept; libyaml's emitter (a few 0.1 ms, not ruamel's 10 ms)."""
    import yaml

    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(data, Dumper=dumper, default_flow_style=False, sort_keys=False)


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
