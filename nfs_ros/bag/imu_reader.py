"""Read one sensor_msgs/msg/Imu topic's stamps and angular_velocity.x from any rosbag2 bag.

Works on MCAP and SQLite3 bags (a bag directory with metadata.yaml, or a bare .mcap file) through
``rosbags``' AnyReader with the ROS 2 Jazzy typestore. Only the fields needed are decoded, straight
from the CDR bytes (header stamp and angular_velocity.x), which is several times faster than
deserialising whole messages.

Public API (small on purpose; the replay code reuses it):

    imu_topics(path) -> list[str]
    read_imu(path, topic=None) -> ImuSeries          # topic None: /nfs/gyro/rate or the only Imu
    ImuSeries(topic, stamps, rate, log_times)

Every failure is a ``BagError`` with one line saying what is wrong with which file.
"""

from __future__ import annotations

import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from nfs_ros.errors import BagError

if TYPE_CHECKING:
    from rosbags.highlevel import AnyReader

IMU_TYPE = "sensor_msgs/msg/Imu"
DEFAULT_TOPIC = "/nfs/gyro/rate"

# CDR of sensor_msgs/msg/Imu after the 4-byte encapsulation header: stamp.sec (int32),
# stamp.nanosec (uint32), frame_id (uint32 length incl. NUL + bytes), then, 8-byte aligned,
# orientation (4 doubles) and orientation_covariance (9 doubles) before angular_velocity.x.
_ANGULAR_VELOCITY_OFFSET = (4 + 9) * 8
_HEADER_FORMATS = {0: ">iiI", 1: "<iiI"}  # encapsulation kind CDR_BE / CDR_LE
_DOUBLE_FORMATS = {0: ">d", 1: "<d"}


@dataclass(frozen=True, eq=False)
class ImuSeries:
    """One Imu topic of a bag, in bag order.

    Attributes:
        topic: the topic read.
        stamps: header stamps, s (float64).
        rate: angular_velocity.x, rad/s (float64).
        log_times: the bag's receive (log) times, s.
    """

    topic: str
    stamps: NDArray[np.float64]
    rate: NDArray[np.float64]
    log_times: NDArray[np.float64]


def _open(path: Path) -> AnyReader:
    """An AnyReader over ``path``, with the Jazzy typestore (imported lazily: rosbags is slow)."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    if not path.exists():
        raise BagError(f"{path}: no such bag (file or directory)")
    return AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY))


def _bag_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag2 import ReaderError

    return (AnyReaderError, ReaderError, sqlite3.Error, OSError, ValueError, KeyError, EOFError)


def imu_topics(path: str | Path) -> list[str]:
    """Topics of type sensor_msgs/msg/Imu in the bag, sorted.

    Raises:
        BagError: missing, truncated or unreadable bag.
    """
    bag = Path(path)
    try:
        with _open(bag) as reader:
            return sorted({c.topic for c in reader.connections if c.msgtype == IMU_TYPE})
    except BagError:
        raise
    except _bag_errors() as exc:
        raise BagError(f"{bag}: cannot read bag ({_reason(exc)})") from exc


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def _decode(raw: memoryview | bytes, index: int, topic: str) -> tuple[float, float]:
    """(stamp s, angular_velocity.x) from one Imu message's CDR bytes."""
    try:
        kind = raw[1]
        sec, nanosec, name_len = struct.unpack_from(_HEADER_FORMATS[kind], raw, 4)
        offset = 4 + ((12 + name_len + 7) & ~7) + _ANGULAR_VELOCITY_OFFSET
        (rate,) = struct.unpack_from(_DOUBLE_FORMATS[kind], raw, offset)
    except (KeyError, IndexError, struct.error) as exc:
        raise BagError(f"message {index} on {topic} is not a valid CDR Imu message") from exc
    return sec + nanosec * 1e-9, rate


def _choose_topic(available: dict[str, str], topic: str | None, bag: Path) -> str:
    imu = sorted(t for t, kind in available.items() if kind == IMU_TYPE)
    if topic is not None:
        if topic not in available:
            listed = ", ".join(imu) if imu else "none"
            raise BagError(f"{bag}: no topic {topic} (Imu topics in the bag: {listed})")
        if available[topic] != IMU_TYPE:
            raise BagError(f"{bag}: topic {topic} is {available[topic]}, not {IMU_TYPE}")
        return topic
    if DEFAULT_TOPIC in imu:
        return DEFAULT_TOPIC
    if len(imu) == 1:
        return imu[0]
    if not imu:
        raise BagError(f"{bag}: no {IMU_TYPE} topic in the bag")
    raise BagError(f"{bag}: several Imu topics ({', '.join(imu)}); choose one with --topic")


def read_imu(path: str | Path, topic: str | None = None) -> ImuSeries:
    """Stamps and angular_velocity.x of one Imu topic.

    Args:
        path: bag directory (MCAP or SQLite3, with metadata.yaml) or a bare .mcap file.
        topic: topic to read; None picks /nfs/gyro/rate if present, else the only Imu topic.

    Returns:
        The series, in bag order (sort by stamp yourself if the recorder reordered).

    Raises:
        BagError: missing or truncated bag, missing topic, wrong type, no messages, bad CDR.
    """
    bag = Path(path)
    try:
        with _open(bag) as reader:
            available = {c.topic: c.msgtype for c in reader.connections}
            chosen = _choose_topic(available, topic, bag)
            connections = [c for c in reader.connections if c.topic == chosen]
            total = sum(c.msgcount for c in connections)
            stamps = np.empty(total, dtype=np.float64)
            rate = np.empty(total, dtype=np.float64)
            log_times = np.empty(total, dtype=np.float64)
            count = 0
            for _, log_time, raw in reader.messages(connections=connections):
                if count == stamps.size:  # msgcount in metadata can be short: grow
                    stamps, rate, log_times = (
                        np.resize(a, max(16, 2 * a.size)) for a in (stamps, rate, log_times)
                    )
                stamps[count], rate[count] = _decode(raw, count, chosen)
                log_times[count] = log_time * 1e-9
                count += 1
    except BagError:
        raise
    except _bag_errors() as exc:
        raise BagError(f"{bag}: cannot read bag, truncated or corrupt? ({_reason(exc)})") from exc
    if count == 0:
        raise BagError(f"{bag}: topic {chosen} has no messages")
    return ImuSeries(chosen, stamps[:count], rate[:count], log_times[:count])
