"""Damaged copies of good bags, through the bag layer's public API (read_raw, BagRecorder).

Header stamps are rewritten in the CDR bytes (int32 sec, uint32 nanosec right after the 4-byte
encapsulation header of Imu and JointState) while the receive (log) times stay: the bag then
holds the messages in the order they arrived, stamped as a faulty clock stamped them.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from pathlib import Path

from nfs_ros.bag.reader import read_raw
from nfs_ros.bag.recorder import BagRecorder

STAMP = struct.Struct("<iI")  # little-endian CDR: the synthetic and live bags' encoding


def stamp_of(data: bytes) -> int:
    sec, nanosec = STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec


def with_stamp(data: bytes, stamp_ns: int) -> bytes:
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    out = bytearray(data)
    STAMP.pack_into(out, 4, sec, nanosec)
    return bytes(out)


# (topic, index of the message on its topic, log ns, stamp ns) -> (log ns, stamp ns)
Edit = Callable[[str, int, int, int], tuple[int, int]]


def copy_bag(
    source: Path,
    target: Path,
    edit: Edit,
    topics: tuple[str, ...],
    only: tuple[str, ...] | None = None,
) -> None:
    """Copy ``source`` to ``target``, passing the messages of ``topics`` through ``edit``
    (and keeping only the topics ending in one of ``only``, when given)."""
    info, messages = read_raw(source)
    counts: dict[str, int] = {}

    def kept(topic: str) -> bool:
        return only is None or any(topic.endswith(suffix) for suffix in only)

    with BagRecorder(target, flush_period=0.0) as bag:
        for entry in info.values():
            if kept(entry.name):
                bag.add_topic(entry.name, entry.msgtype, qos=list(entry.qos))
        for log_ns, topic, data in messages:
            if not kept(topic):
                continue
            if any(topic.endswith(suffix) for suffix in topics):
                index = counts.get(topic, 0)
                counts[topic] = index + 1
                log_ns, stamp = edit(topic, index, log_ns, stamp_of(data))
                data = with_stamp(data, stamp)
            bag.write(topic, data, log_ns)
