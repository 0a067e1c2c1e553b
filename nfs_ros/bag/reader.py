"""The one bag reader of replay, play and Allan: any rosbag2 bag (MCAP or SQLite3).

MCAP files are read through Foxglove's ``mcap`` library chunk by chunk (``mcap_file``), so a
recording killed before its footer is still readable up to its last whole chunk
(``allow_truncated=True``; by default an incomplete file is a ``BagError`` saying so). Only the
needed fields are decoded (``cdr``): Imu stamp, angular_velocity.x and its variance (and the
orientation for tilt topics) vectorised per chunk; JointState position of the turntable joint and
NavSatFix latitude per message; NorthFix messages are kept raw for rosbags' deserializer. SQLite3
bags are read through rosbags. The bag's ``custom_data`` (what the fix was made of, see
``provenance``) comes with the contents.

Entry points: ``read_bag`` (replay), ``read_raw`` (play), ``read_imu`` (Allan: one Imu topic).
Topics are found by name suffix and type (``find_topic``): ``/nfs/gyro/rate`` and ``/gyro/rate``
both match ``gyro/rate``; two matches are an error, not a guess.
"""

from __future__ import annotations

import functools
import sqlite3
from collections import defaultdict
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from nfs_ros.bag.cdr import decode_imu, decode_joint_states, decode_navsat_latitude
from nfs_ros.bag.mcap_file import Batch, Channel, FileState, read_batches
from nfs_ros.bag.provenance import METADATA_RECORD, Provenance, parse
from nfs_ros.bag.typestore import IMU_TYPE, JOINT_STATE_TYPE, NAV_SAT_FIX_TYPE, NORTH_FIX_TYPE
from nfs_ros.errors import BagError

if TYPE_CHECKING:
    from rosbags.interfaces import Qos

GYRO_SUFFIX = "gyro/rate"
JOINT_SUFFIX = "turntable/joint_states"
TILT_SUFFIX = "inclinometer/tilt"
FIX_SUFFIX = "fix"
HEADING_SUFFIX = "heading"
DEFAULT_IMU_TOPIC = "/nfs/gyro/rate"
_RAW_TYPES = frozenset({NORTH_FIX_TYPE})
_SQLITE_BATCH = 4096


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: name, type, message count read, offered QoS."""

    name: str
    msgtype: str
    count: int
    qos: tuple[Qos, ...]


@dataclass(frozen=True, eq=False)
class ImuSeries:
    """Decoded Imu fields of one topic, in bag order."""

    topic: str
    stamp: NDArray[np.float64]  # header stamp, s
    log_time: NDArray[np.int64]  # bag receive time, ns
    angular_velocity_x: NDArray[np.float64]  # rad/s
    angular_velocity_cov0: NDArray[np.float64]  # (rad/s)²
    orientation: NDArray[np.float64] | None  # (n, 4) x, y, z, w; None for gyro topics


@dataclass(frozen=True, eq=False)
class JointSeries:
    """Turntable angle of one JointState topic, in bag order."""

    topic: str
    stamp: NDArray[np.float64]  # s
    log_time: NDArray[np.int64]  # ns
    position: NDArray[np.float64]  # rad
    motion: NDArray[np.int8]  # what the velocity says of the controller (core.types.joint_motion)


@dataclass(frozen=True, eq=False)
class NavSatSeries:
    """Latitudes of one NavSatFix topic (NaN where the receiver had no fix)."""

    topic: str
    stamp: NDArray[np.float64]
    latitude_deg: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class BagContents:
    """What ``read_bag`` decoded."""

    path: Path
    topics: dict[str, TopicInfo]
    imu: dict[str, ImuSeries]
    joints: dict[str, JointSeries]
    navsat: dict[str, NavSatSeries]
    raw: dict[str, list[tuple[int, bytes]]]  # NorthFix etc.: (log time ns, CDR bytes)
    complete: bool
    warning: str  # why the bag is incomplete ("" when complete)
    custom_data: dict[str, str]  # metadata.yaml's, overlaid by the MCAP record ``nfs_ros``

    @property
    def provenance(self) -> Provenance:
        """What the bag records about its fix (parameters, request, version, plan).

        Raises:
            BagError: a recorded value that is not the JSON it should be.
        """
        return parse(self.custom_data, str(self.path))

    def find_topic(self, suffix: str, msgtype: str, *, required: bool) -> str | None:
        """See the module function ``find_topic``."""
        return find_topic(
            {name: info.msgtype for name, info in self.topics.items()},
            suffix,
            msgtype,
            required=required,
            where=str(self.path),
        )


def find_topic(
    topics: dict[str, str], suffix: str, msgtype: str, *, required: bool, where: str = "bag"
) -> str | None:
    """The one topic named ``suffix`` (any namespace) with type ``msgtype``.

    Args:
        topics: topic name -> type.
        suffix: relative name, e.g. ``gyro/rate``; matches ``/gyro/rate``, ``/nfs/gyro/rate``.
        msgtype: required type.
        required: raise when absent (else return None).
        where: for the error message.

    Raises:
        BagError: several matches, a match of the wrong type, or (required) no match.
    """
    names = [t for t in topics if t.lstrip("/") == suffix or t.endswith("/" + suffix)]
    typed = sorted(t for t in names if topics[t] == msgtype)
    if len(typed) == 1:
        return typed[0]
    if len(typed) > 1:
        raise BagError(f"{where}: several {msgtype} topics match {suffix}: {', '.join(typed)}")
    if names:
        wrong = sorted(names)[0]
        raise BagError(f"{where}: topic {wrong} is {topics[wrong]}, expected {msgtype}")
    if required:
        listed = ", ".join(sorted(topics)) or "none"
        raise BagError(f"{where}: no {msgtype} topic '{suffix}' (topics in the bag: {listed})")
    return None


# -- locating the storage files ----------------------------------------------------------------


@dataclass(frozen=True)
class BagFiles:
    """Where a bag's data is: storage identifier, files, and metadata.yaml's custom_data."""

    storage: str
    files: list[Path]
    custom_data: dict[str, str]


def bag_files(path: Path) -> BagFiles:
    """The storage files of a bag directory or of a bare .mcap/.db3 file.

    Raises:
        BagError: no such bag, an unreadable metadata.yaml, a missing storage file.
    """
    if not path.exists():
        raise BagError(f"{path}: no such bag (file or directory)")
    if path.is_file():
        return BagFiles("sqlite3" if path.suffix == ".db3" else "mcap", [path], {})
    meta = path / "metadata.yaml"
    if meta.is_file():
        import yaml

        try:
            loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml: 10x faster
            text = meta.read_text(encoding="utf-8")
            info = yaml.load(text, Loader=loader)["rosbag2_bagfile_information"]
            storage = str(info["storage_identifier"])
            files = [path / str(f) for f in info["relative_file_paths"]]
            custom = {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
        except (yaml.YAMLError, KeyError, TypeError, AttributeError) as exc:
            raise BagError(f"{meta}: not a rosbag2 metadata file ({exc})") from exc
        if info.get("compression_mode"):
            raise BagError(f"{path}: compressed bags (file/message mode) are not supported")
        missing = [f.name for f in files if not f.is_file()]
        if missing:
            raise BagError(f"{path}: storage file missing: {', '.join(missing)}")
        return BagFiles(storage, files, custom)
    found = sorted(path.glob("*.mcap"))
    if found:
        return BagFiles("mcap", found, {})
    if sorted(path.glob("*.db3")):
        return BagFiles("sqlite3", sorted(path.glob("*.db3")), {})
    raise BagError(f"{path}: not a bag (no metadata.yaml, no .mcap or .db3 file)")


# -- batches from either storage ---------------------------------------------------------------


def _qos_of(channel: Channel) -> tuple[Qos, ...]:
    return _parse_qos(channel.metadata.get("offered_qos_profiles", ""))


@functools.lru_cache(maxsize=64)
def _parse_qos(text: str) -> tuple[Qos, ...]:
    """rosbags' parser of the QoS text (slow YAML; the same few texts recur in every bag)."""
    from rosbags.rosbag2.metadata import parse_qos

    try:
        return tuple(parse_qos(text)) if text else ()
    except Exception:  # a foreign recorder's odd QoS text is not fatal
        return ()


def _mcap_batches(files: list[Path], states: list[FileState]) -> Iterator[Batch]:
    for file in files:
        state = FileState(file)
        states.append(state)
        yield from read_batches(file, state)


def _sqlite_batches(path: Path, states: list[FileState]) -> Iterator[Batch]:
    from rosbags.rosbag2 import Reader, ReaderError

    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, sqlite3.Error, OSError, KeyError, ValueError) as exc:
        raise BagError(f"{path}: cannot read bag ({type(exc).__name__}: {exc})") from exc
    state = FileState(path, footer=True)
    states.append(state)
    try:
        from rosbags.rosbag2.metadata import dump_qos_v9

        channels = {}
        for c in reader.connections:
            qos = dump_qos_v9(list(getattr(c.ext, "offered_qos_profiles", [])))
            meta = {"offered_qos_profiles": _dump_qos(qos)}
            channels[c.id] = state.channels[c.id] = Channel(c.id, c.topic, c.msgtype, "cdr", meta)
        pending: dict[int, list[tuple[int, bytes]]] = defaultdict(list)
        for conn, log_time, raw in reader.messages():
            batch = pending[conn.id]
            batch.append((log_time, bytes(raw)))
            if len(batch) >= _SQLITE_BATCH:
                yield _joined(channels[conn.id], batch)
                pending[conn.id] = []
        for cid, batch in pending.items():
            if batch:
                yield _joined(channels[cid], batch)
    except (ReaderError, sqlite3.Error) as exc:
        raise BagError(f"{path}: cannot read bag ({type(exc).__name__}: {exc})") from exc
    finally:
        reader.close()


def _dump_qos(items: list[Any]) -> str:
    import yaml

    return yaml.safe_dump(items) if items else ""


def _joined(channel: Channel, messages: list[tuple[int, bytes]]) -> Batch:
    sizes = np.fromiter((len(m) for _, m in messages), dtype=np.int64, count=len(messages))
    ends = np.cumsum(sizes)
    logs = np.fromiter((t for t, _ in messages), dtype=np.int64, count=len(messages))
    return Batch(channel, b"".join(m for _, m in messages), ends - sizes, ends, logs)


def iter_batches(files: BagFiles, bag: Path, states: list[FileState]) -> Iterator[Batch]:
    """Every message of the bag as per-channel batches; ``states`` gets one entry per file."""
    if files.storage == "mcap":
        yield from _mcap_batches(files.files, states)
    elif files.storage == "sqlite3":
        yield from _sqlite_batches(bag if bag.is_dir() else files.files[0], states)
    else:
        raise BagError(f"{bag}: unsupported storage {files.storage!r} (mcap or sqlite3)")


def _completeness(states: list[FileState], allow_truncated: bool) -> tuple[bool, str]:
    problems = [s.problem() for s in states if not s.complete]
    if not problems:
        return True, ""
    if not allow_truncated:
        raise BagError(f"{problems[0]}; refusing an incomplete bag (--allow-truncated reads it)")
    return False, "; ".join(problems)


def _custom_data(files: BagFiles, states: list[FileState]) -> dict[str, str]:
    custom = dict(files.custom_data)
    for state in states:  # the MCAP file's own record survives a kill before metadata.yaml
        custom.update(state.metadata.get(METADATA_RECORD, {}))
    return custom


# -- the reader --------------------------------------------------------------------------------


class _Columns:
    def __init__(self) -> None:
        self.parts: dict[str, list[NDArray[Any]]] = defaultdict(list)

    def add(self, **arrays: NDArray[Any] | None) -> None:
        for key, value in arrays.items():
            if value is not None:
                self.parts[key].append(value)

    def get(self, key: str, dtype: Any = np.float64) -> NDArray[Any]:
        parts = self.parts.get(key)
        return np.concatenate(parts) if parts else np.empty(0, dtype=dtype)


def read_bag(
    path: str | Path,
    *,
    joint_name: str | None = None,
    allow_truncated: bool = False,
    raw_types: Collection[str] = _RAW_TYPES,
) -> BagContents:
    """Decode the north finder's topics of a bag.

    Args:
        path: bag directory (metadata.yaml + storage), or a bare .mcap / .db3 file.
        joint_name: turntable joint to take from multi-joint JointStates (single joints always).
        allow_truncated: read an MCAP file that lacks its footer or ends in a cut record (a
            killed recording) up to its last complete chunk, instead of raising.
        raw_types: message types kept as raw CDR bytes.

    Raises:
        BagError: missing or unreadable bag, incomplete bag (unless allowed), invalid messages.
    """
    bag = Path(path)
    files = bag_files(bag)
    states: list[FileState] = []
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = defaultdict(int)
    imu: dict[int, _Columns] = defaultdict(_Columns)
    joints: dict[int, _Columns] = defaultdict(_Columns)
    navsat: dict[int, _Columns] = defaultdict(_Columns)
    raw: dict[int, list[tuple[int, bytes]]] = defaultdict(list)
    for batch in iter_batches(files, bag, states):
        ch = batch.channel
        key = id(states[-1]) * 65536 + ch.id  # channel ids are per file
        channels[key] = ch
        first = counts[key]
        counts[key] += batch.starts.size
        if ch.msgtype == IMU_TYPE:
            fields = decode_imu(
                batch.buf,
                batch.starts,
                batch.ends,
                ch.topic,
                orientation=not ch.topic.endswith(GYRO_SUFFIX),
            )
            imu[key].add(
                stamp=fields.stamp,
                log=batch.log_times,
                rate=fields.angular_velocity_x,
                cov0=fields.angular_velocity_cov0,
                quat=fields.orientation,
            )
        elif ch.msgtype == JOINT_STATE_TYPE:
            stamp, position, motion = decode_joint_states(
                batch.buf, batch.starts, batch.ends, ch.topic, first, joint_name
            )
            joints[key].add(stamp=stamp, log=batch.log_times, position=position, motion=motion)
        elif ch.msgtype == NAV_SAT_FIX_TYPE:
            lat = [
                decode_navsat_latitude(batch.buf, int(s), int(e), ch.topic, first + i)
                for i, (s, e) in enumerate(zip(batch.starts, batch.ends, strict=True))
            ]
            navsat[key].add(latitude=np.asarray(lat, dtype=np.float64))
        elif ch.msgtype in raw_types:
            raw[key].extend(
                (int(t), batch.buf[int(s) : int(e)])
                for t, s, e in zip(batch.log_times, batch.starts, batch.ends, strict=True)
            )
    complete, warning = _completeness(states, allow_truncated)
    for state in states:  # declared topics without messages count too
        for ch in state.channels.values():
            channels.setdefault(id(state) * 65536 + ch.id, ch)
    contents = _assemble(bag, channels, counts, imu, joints, navsat, raw)
    custom = _custom_data(files, states)
    return BagContents(**contents, complete=complete, warning=warning, custom_data=custom)


def _assemble(
    bag: Path,
    channels: dict[int, Channel],
    counts: dict[int, int],
    imu: dict[int, _Columns],
    joints: dict[int, _Columns],
    navsat: dict[int, _Columns],
    raw: dict[int, list[tuple[int, bytes]]],
) -> dict[str, Any]:
    topics: dict[str, TopicInfo] = {}
    by_topic: dict[str, list[int]] = defaultdict(list)
    for key, ch in channels.items():
        by_topic[ch.topic].append(key)
        known = topics.get(ch.topic)
        if known is not None and known.msgtype != ch.msgtype:
            raise BagError(f"{bag}: topic {ch.topic} has two types: {known.msgtype}, {ch.msgtype}")
        count = counts.get(key, 0) + (known.count if known else 0)
        qos = known.qos if known else _qos_of(ch)
        topics[ch.topic] = TopicInfo(ch.topic, ch.msgtype, count, qos)

    def merged(store: dict[int, _Columns], topic: str) -> _Columns:
        out = _Columns()
        for key in by_topic[topic]:
            for name, parts in store.get(key, _Columns()).parts.items():
                out.parts[name].extend(parts)
        return out

    imu_out: dict[str, ImuSeries] = {}
    joint_out: dict[str, JointSeries] = {}
    nav_out: dict[str, NavSatSeries] = {}
    raw_out: dict[str, list[tuple[int, bytes]]] = {}
    for topic, info in topics.items():
        if info.msgtype == IMU_TYPE:
            c = merged(imu, topic)
            quat = np.concatenate(c.parts["quat"]) if c.parts.get("quat") else None
            imu_out[topic] = ImuSeries(
                topic, c.get("stamp"), c.get("log", np.int64), c.get("rate"), c.get("cov0"), quat
            )
        elif info.msgtype == JOINT_STATE_TYPE:
            c = merged(joints, topic)
            joint_out[topic] = JointSeries(
                topic, c.get("stamp"), c.get("log", np.int64), c.get("position"),
                c.get("motion", np.int8),
            )  # fmt: skip
        elif info.msgtype == NAV_SAT_FIX_TYPE:
            c = merged(navsat, topic)
            nav_out[topic] = NavSatSeries(topic, c.get("stamp"), c.get("latitude"))
        else:
            items = [m for key in by_topic[topic] for m in raw.get(key, [])]
            if items:
                raw_out[topic] = items
    return {
        "path": bag,
        "topics": topics,
        "imu": imu_out,
        "joints": joint_out,
        "navsat": nav_out,
        "raw": raw_out,
    }


def read_raw(
    path: str | Path,
    *,
    topics: Collection[str] | None = None,
    allow_truncated: bool = False,
) -> tuple[dict[str, TopicInfo], list[tuple[int, str, bytes]]]:
    """Every message of the bag as (log time ns, topic, CDR bytes), sorted by log time.

    Args:
        path: the bag.
        topics: only these topics (None: all).
        allow_truncated: as in ``read_bag``.

    Returns:
        The topics (name -> TopicInfo, all of the bag's) and the messages.
    """
    bag = Path(path)
    files = bag_files(bag)
    states: list[FileState] = []
    messages: list[tuple[int, str, bytes]] = []
    counts: dict[tuple[int, int], int] = defaultdict(int)
    wanted = None if topics is None else set(topics)
    for batch in iter_batches(files, bag, states):
        ch = batch.channel
        counts[(id(states[-1]), ch.id)] += batch.starts.size
        if wanted is not None and ch.topic not in wanted:
            continue
        messages.extend(
            (int(t), ch.topic, batch.buf[int(s) : int(e)])
            for t, s, e in zip(batch.log_times, batch.starts, batch.ends, strict=True)
        )
    _completeness(states, allow_truncated)
    info: dict[str, TopicInfo] = {}
    for state in states:
        for ch in state.channels.values():
            before = info[ch.topic].count if ch.topic in info else 0
            n = counts.get((id(state), ch.id), 0) + before
            info[ch.topic] = TopicInfo(ch.topic, ch.msgtype, n, _qos_of(ch))
    if wanted is not None and (unknown := sorted(wanted - set(info))):
        raise BagError(f"{bag}: no topic {', '.join(unknown)} (topics: {', '.join(sorted(info))})")
    messages.sort(key=lambda m: m[0])
    return info, messages


def read_imu(
    path: str | Path, topic: str | None = None, *, allow_truncated: bool = False
) -> ImuSeries:
    """One Imu topic of a bag (Allan): stamps, angular_velocity.x, in bag order.

    Args:
        path: bag directory (MCAP or SQLite3) or a bare .mcap / .db3 file.
        topic: topic to read; None picks /nfs/gyro/rate if present, else the only Imu topic.
        allow_truncated: as in ``read_bag``.

    Raises:
        BagError: missing or incomplete bag, missing topic, wrong type, no messages, bad CDR.
    """
    contents = read_bag(path, allow_truncated=allow_truncated)
    chosen = _choose_imu(contents, topic)
    series = contents.imu[chosen]
    if series.stamp.size == 0:
        raise BagError(f"{contents.path}: topic {chosen} has no messages")
    return series


def _choose_imu(contents: BagContents, topic: str | None) -> str:
    kinds = {name: info.msgtype for name, info in contents.topics.items()}
    imu = sorted(t for t, kind in kinds.items() if kind == IMU_TYPE)
    bag = contents.path
    if topic is not None:
        if topic not in kinds:
            listed = ", ".join(imu) if imu else "none"
            raise BagError(f"{bag}: no topic {topic} (Imu topics in the bag: {listed})")
        if kinds[topic] != IMU_TYPE:
            raise BagError(f"{bag}: topic {topic} is {kinds[topic]}, not {IMU_TYPE}")
        return topic
    if DEFAULT_IMU_TOPIC in imu:
        return DEFAULT_IMU_TOPIC
    if len(imu) == 1:
        return imu[0]
    if not imu:
        raise BagError(f"{bag}: no {IMU_TYPE} topic in the bag")
    raise BagError(f"{bag}: several Imu topics ({', '.join(imu)}); choose one with --topic")
