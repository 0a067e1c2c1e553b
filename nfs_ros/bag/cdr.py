"""Decode only the fields the north finder needs, straight from CDR bytes (vectorised for Imu).

ROS 2 messages in bags are CDR (XCDR1) with a 4-byte encapsulation header: byte 1 is 0 for big
and 1 for little endian. Alignment is relative to the end of that header, 8 bytes for float64.
Every message starts with std_msgs/Header: stamp.sec (int32), stamp.nanosec (uint32), frame_id
(uint32 length including the NUL, then the bytes). Imu fields after the header are at fixed
offsets from the 8-aligned end of frame_id, so a batch of messages is decoded with numpy gathers,
one group per frame_id length. JointStates too, per group of messages whose joint names are the
same bytes as the group's first (decoded in full); NavSatFix (1 Hz) is decoded one by one.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core.types import JOINT_UNKNOWN, joint_motion, joint_motions
from nfs_ros.errors import BagError

_ENDIAN = {0: ">", 1: "<"}  # encapsulation kind CDR_BE / CDR_LE

# sensor_msgs/msg/Imu after the header, from the 8-aligned end of frame_id:
# orientation xyzw 0..32, orientation_covariance 32..104, angular_velocity 104..128,
# angular_velocity_covariance 128..200, linear_acceleration 200..224, its covariance 224..296
IMU_ORIENTATION = 0
IMU_ANGULAR_VELOCITY_X = 104
IMU_ANGULAR_VELOCITY_COV0 = 128
IMU_BODY_SIZE = 296
#: Batches smaller than this are decoded with struct, message by message (the orchestrator's
#: ~10 per wake-up): numpy's per-call cost would exceed what its gathers save.
FEW_MESSAGES = 32


@dataclass(frozen=True, eq=False)
class ImuFields:
    """The decoded Imu fields of a batch, one entry per message."""

    stamp: NDArray[np.float64]  # s
    angular_velocity_x: NDArray[np.float64]  # rad/s
    angular_velocity_cov0: NDArray[np.float64]  # (rad/s)²
    orientation: NDArray[np.float64] | None  # (n, 4) x, y, z, w when asked for


def _align(offset: int | NDArray[np.int64], n: int) -> NDArray[np.int64] | int:
    return (offset + (n - 1)) & ~(n - 1)


def _gather(arr: NDArray[np.uint8], pos: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    return arr[pos[:, None] + np.arange(width, dtype=np.int64)]


def _invalid(what: str, topic: str, index: int) -> BagError:
    return BagError(f"message {index} on {topic} is not a valid CDR {what} message")


def _encapsulation(
    arr: NDArray[np.uint8], starts: NDArray[np.int64], what: str, topic: str
) -> str:
    kinds = arr[starts + 1]
    bad = np.flatnonzero((arr[starts] != 0) | (kinds > 1))
    if bad.size:
        raise BagError(
            f"message {int(bad[0])} on {topic}: unsupported CDR encapsulation "
            f"{int(arr[starts[bad[0]]])}/{int(kinds[bad[0]])} (only plain CDR is read)"
        )
    if np.all(kinds == kinds[0]):
        return _ENDIAN[int(kinds[0])]
    raise BagError(f"{topic}: {what} messages of mixed endianness")


def header_stamps(
    buf: bytes, starts: NDArray[np.int64], ends: NDArray[np.int64], what: str, topic: str
) -> tuple[NDArray[np.float64], NDArray[np.int64], str]:
    """Header stamps (s) and the body offset after frame_id (relative, unaligned) per message."""
    arr = np.frombuffer(buf, dtype=np.uint8)
    if starts.size == 0:
        return np.empty(0), np.empty(0, dtype=np.int64), "<"
    short = np.flatnonzero(ends - starts < 16)
    if short.size:
        raise _invalid(what, topic, int(short[0]))
    endian = _encapsulation(arr, starts, what, topic)
    head = _gather(arr, starts + 4, 12)
    sec = head[:, 0:4].copy().view(f"{endian}i4").ravel()
    nsec = head[:, 4:8].copy().view(f"{endian}u4").ravel()
    name_len = head[:, 8:12].copy().view(f"{endian}u4").ravel().astype(np.int64)
    after_name = 12 + name_len
    bad = np.flatnonzero((name_len == 0) | (starts + 4 + after_name > ends) | (nsec >= 10**9))
    if bad.size:
        raise _invalid(what, topic, int(bad[0]))
    return sec.astype(np.float64) + nsec.astype(np.float64) * 1e-9, after_name, endian


def decode_imu(
    buf: bytes,
    starts: NDArray[np.int64],
    ends: NDArray[np.int64],
    topic: str,
    *,
    orientation: bool = False,
) -> ImuFields:
    """Stamp, angular_velocity.x and angular_velocity_covariance[0] (and orientation) of Imus.

    Args:
        buf: bytes holding the messages (an MCAP chunk's data).
        starts, ends: each message's byte range in ``buf``, CDR encapsulation header included.
        topic: for error messages.
        orientation: also decode the orientation quaternion.

    Raises:
        BagError: a message is too short or not plain CDR.
    """
    if starts.size < FEW_MESSAGES:
        return _decode_few_imus(buf, starts, ends, topic, orientation)
    arr = np.frombuffer(buf, dtype=np.uint8)
    stamp, after_name, endian = header_stamps(buf, starts, ends, "Imu", topic)
    n = starts.size
    rate = np.empty(n)
    cov0 = np.empty(n)
    quat = np.empty((n, 4)) if orientation else None
    if n == 0:
        return ImuFields(stamp, rate, cov0, quat)
    fields = starts + 4 + _align(after_name, 8)  # absolute offset of orientation
    bad = np.flatnonzero(fields + IMU_BODY_SIZE > ends)
    if bad.size:
        raise _invalid("Imu", topic, int(bad[0]))
    f8 = f"{endian}f8"
    rate[:] = _gather(arr, fields + IMU_ANGULAR_VELOCITY_X, 8).view(f8).ravel()
    cov0[:] = _gather(arr, fields + IMU_ANGULAR_VELOCITY_COV0, 8).view(f8).ravel()
    if quat is not None:
        quat[:] = _gather(arr, fields + IMU_ORIENTATION, 32).view(f8).reshape(n, 4)
    return ImuFields(stamp, rate, cov0, quat)


def _decode_few_imus(
    buf: bytes, starts: NDArray[np.int64], ends: NDArray[np.int64], topic: str, orientation: bool
) -> ImuFields:
    """decode_imu of a few messages (the orchestrator's batches) with struct: the same values,
    without numpy's per-call cost."""
    n = starts.size
    stamp, rate, cov0 = np.empty(n), np.empty(n), np.empty(n)
    quat = np.empty((n, 4)) if orientation else None
    kinds = set()
    for i, (start, end) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        if end - start < 16:
            raise _invalid("Imu", topic, i)
        if buf[start] != 0 or buf[start + 1] > 1:
            raise BagError(
                f"message {i} on {topic}: unsupported CDR encapsulation "
                f"{buf[start]}/{buf[start + 1]} (only plain CDR is read)"
            )
        kinds.add(buf[start + 1])
        fmt = _ENDIAN[buf[start + 1]]
        sec, nsec, name_len = struct.unpack_from(f"{fmt}iII", buf, start + 4)
        fields = start + 4 + int(_align(12 + name_len, 8))
        if name_len == 0 or nsec >= 10**9 or fields + IMU_BODY_SIZE > end:
            raise _invalid("Imu", topic, i)
        stamp[i] = float(sec) + float(nsec) * 1e-9  # header_stamps' arithmetic
        rate[i], cov0[i] = (
            struct.unpack_from(f"{fmt}d", buf, fields + offset)[0]
            for offset in (IMU_ANGULAR_VELOCITY_X, IMU_ANGULAR_VELOCITY_COV0)
        )
        if quat is not None:
            quat[i] = struct.unpack_from(f"{fmt}4d", buf, fields + IMU_ORIENTATION)
    if len(kinds) > 1:
        raise BagError(f"{topic}: Imu messages of mixed endianness")
    return ImuFields(stamp, rate, cov0, quat)


def _seq_header(buf: bytes, body: int, p: int, end: int, fmt: str) -> tuple[int, int]:
    p = int(_align(p, 4))
    if body + p + 4 > end:
        raise struct.error("sequence length beyond message")
    (count,) = struct.unpack_from(f"{fmt}I", buf, body + p)
    return count, p + 4


def decode_joint_state(
    buf: bytes, start: int, end: int, topic: str, index: int, joint_name: str | None
) -> tuple[float, float, int]:
    """(stamp s, position, motion) of one JointState: the joint named ``joint_name``, else
    position[0]; motion is what its velocity says of the controller (core.types.joint_motion:
    JOINT_UNKNOWN when the message has no velocity for it).

    Raises:
        BagError: invalid CDR, no position, or several joints and none named ``joint_name``.
    """
    stamp, position, motion, _ = _joint_state(buf, start, end, topic, index, joint_name)
    return stamp, position, motion


def _joint_state(
    buf: bytes, start: int, end: int, topic: str, index: int, joint_name: str | None
) -> tuple[float, float, int, tuple[int, ...]]:
    """decode_joint_state, and the layout (offsets from the body): where the names begin, the
    positions begin, the position read is, the positions end, the velocities begin and the
    velocity read is (-1: none)."""
    try:
        fmt = _ENDIAN[buf[start + 1]]
        body = start + 4
        sec, nsec, name_len = struct.unpack_from(f"{fmt}iII", buf, body)
        names_at = 12 + name_len
        count, p = _seq_header(buf, body, names_at, end, fmt)
        names: list[bytes] = []
        for _ in range(count):
            p = int(_align(p, 4))
            (size,) = struct.unpack_from(f"{fmt}I", buf, body + p)
            names.append(buf[body + p + 4 : body + p + 3 + size])
            p += 4 + size
        count, p = _seq_header(buf, body, p, end, fmt)
        p = int(_align(p, 8))
        if body + p + 8 * count > end:
            raise struct.error("positions beyond message")
        which = 0  # a single joint is the turntable, whatever its name
        if joint_name is not None and count > 1:
            key = joint_name.encode()
            if key not in names:
                shown = ", ".join(n.decode(errors="replace") for n in names)
                raise BagError(
                    f"message {index} on {topic}: joints [{shown}], none named {joint_name}"
                )
            which = names.index(key)
        if count == 0:
            raise BagError(f"message {index} on {topic}: JointState without a position")
        (position,) = struct.unpack_from(f"{fmt}d", buf, body + p + 8 * which)
        values_end = p + 8 * count
        speeds, v = _seq_header(buf, body, values_end, end, fmt)
        velocity_at = -1
        if speeds > which:
            v = int(_align(v, 8))
            velocity_at = v + 8 * which
            if body + velocity_at + 8 > end:
                raise struct.error("velocities beyond message")
        velocity = (
            struct.unpack_from(f"{fmt}d", buf, body + velocity_at)[0] if velocity_at >= 0 else None
        )
    except (KeyError, IndexError, struct.error) as exc:
        raise _invalid("JointState", topic, index) from exc
    layout = (names_at, p, p + 8 * which, values_end, v, velocity_at)
    return sec + nsec * 1e-9, position, joint_motion(velocity), layout


def decode_joint_states(
    buf: bytes,
    starts: NDArray[np.int64],
    ends: NDArray[np.int64],
    topic: str,
    first_index: int,
    joint_name: str | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int8]]:
    """(stamps s, positions, motions) of a batch of JointStates: :func:`decode_joint_state` of
    each.

    Messages laid out as their group's first one (same frame_id length; joint names, position
    and velocity counts and padding the same bytes) are read with gathers; the others one by
    one.

    Raises:
        BagError: as decode_joint_state.
    """
    n = starts.size
    stamps, positions = np.empty(n), np.empty(n)
    motions = np.empty(n, dtype=np.int8)
    try:
        stamp, after_name, endian = header_stamps(buf, starts, ends, "JointState", topic)
    except BagError:  # the one-by-one decoder says which message and why
        stamp, after_name, endian = np.empty(n), np.full(n, -1, dtype=np.int64), "<"
    arr = np.frombuffer(buf, dtype=np.uint8)
    alone = np.zeros(n, dtype=bool)
    for length in np.unique(after_name).tolist():
        group = np.flatnonzero(after_name == length)
        if length < 0:
            alone[group] = True
            continue
        head = int(group[0])
        start = int(starts[head])
        stamps[head], positions[head], motions[head], layout = _joint_state(
            buf, start, int(ends[head]), topic, first_index + head, joint_name
        )
        names_at, values_at, value_at, values_end, velocities_at, velocity_at = layout
        used_end = max(velocities_at, velocity_at + 8)
        same = ends[group] - starts[group] >= 4 + used_end
        for lo, hi in ((names_at, values_at), (values_end, velocities_at)):
            bytes_ = _gather(arr, starts[group[same]] + 4 + lo, hi - lo)
            same[same] = np.all(bytes_ == arr[start + 4 + lo : start + 4 + hi], axis=1)
        fast = group[same]
        stamps[fast] = stamp[fast]
        value = _gather(arr, starts[fast] + 4 + value_at, 8)
        positions[fast] = value.view(f"{endian}f8").ravel()
        if velocity_at < 0:
            motions[fast] = JOINT_UNKNOWN
        else:
            speed = _gather(arr, starts[fast] + 4 + velocity_at, 8).view(f"{endian}f8").ravel()
            motions[fast] = joint_motions(speed)
        alone[group[~same]] = True
    for i in np.flatnonzero(alone).tolist():
        stamps[i], positions[i], motions[i] = decode_joint_state(
            buf, int(starts[i]), int(ends[i]), topic, first_index + i, joint_name
        )
    return stamps, positions, motions


def decode_navsat_latitude(buf: bytes, start: int, end: int, topic: str, index: int) -> float:
    """latitude (deg) of one NavSatFix; NaN when its status says no fix (status < 0).

    Raises:
        BagError: invalid CDR.
    """
    try:
        fmt = _ENDIAN[buf[start + 1]]
        body = start + 4
        (name_len,) = struct.unpack_from(f"{fmt}I", buf, body + 8)
        p = 12 + name_len
        (status,) = struct.unpack_from("b", buf, body + p)  # NavSatStatus.status, int8
        p = int(_align(p + 1, 2)) + 2  # NavSatStatus.service, uint16
        p = int(_align(p, 8))
        if body + p + 8 > end:
            raise struct.error("latitude beyond message")
        (latitude,) = struct.unpack_from(f"{fmt}d", buf, body + p)
    except (KeyError, IndexError, struct.error) as exc:
        raise _invalid("NavSatFix", topic, index) from exc
    return float("nan") if status < 0 else latitude


def encode_imu(
    template: bytes,
    stamp_ns: NDArray[np.int64],
    *,
    angular_velocity_x: NDArray[np.float64] | None = None,
    angular_velocity_cov0: NDArray[np.float64] | None = None,
    orientation: NDArray[np.float64] | None = None,
) -> list[bytes]:
    """Many little-endian CDR Imu messages: ``template`` with stamps and fields replaced.

    Args:
        template: one serialized Imu (CDR_LE) carrying the constant fields and the frame_id.
        stamp_ns: header stamps, ns since the epoch.
        angular_velocity_x, angular_velocity_cov0: per-message values (None: template's).
        orientation: (n, 4) x, y, z, w per message (None: template's).

    Returns:
        One bytes object per message.
    """
    src = np.frombuffer(template, dtype=np.uint8)
    if src.size < 16 or src[1] != 1:
        raise ValueError("template must be a little-endian CDR Imu message")
    (name_len,) = struct.unpack_from("<I", template, 12)
    fields = 4 + int(_align(12 + name_len, 8))
    n = stamp_ns.size
    rows = np.tile(src, (n, 1))
    stamp = np.asarray(stamp_ns, dtype=np.int64)
    rows[:, 4:8] = (stamp // 1_000_000_000).astype("<i4").view(np.uint8).reshape(n, 4)
    rows[:, 8:12] = (stamp % 1_000_000_000).astype("<u4").view(np.uint8).reshape(n, 4)

    def put(offset: int, values: NDArray[np.float64], width: int) -> None:
        data = np.ascontiguousarray(values, dtype="<f8").view(np.uint8).reshape(n, width)
        rows[:, fields + offset : fields + offset + width] = data

    if angular_velocity_x is not None:
        put(IMU_ANGULAR_VELOCITY_X, angular_velocity_x, 8)
    if angular_velocity_cov0 is not None:
        put(IMU_ANGULAR_VELOCITY_COV0, angular_velocity_cov0, 8)
    if orientation is not None:
        put(IMU_ORIENTATION, orientation, 32)
    return [row.tobytes() for row in rows]
