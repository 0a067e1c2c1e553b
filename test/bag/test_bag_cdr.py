"""The field decoders against rosbags' own deserializer, over frame_id lengths (CDR alignment)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from nfs_ros.bag.cdr import (
    FEW_MESSAGES,
    decode_imu,
    decode_joint_state,
    decode_joint_states,
    decode_navsat_latitude,
    encode_imu,
)
from nfs_ros.bag.typestore import IMU_TYPE, JOINT_STATE_TYPE, NAV_SAT_FIX_TYPE, nfs_typestore
from nfs_ros.core.types import joint_motion
from nfs_ros.errors import BagError

TS: Any = nfs_typestore()
T: Any = TS.types
FRAMES = ["", "a", "ab", "abc", "abcd", "gyro_lnk", "gyro_link", "a_longer_frame_id_17"]


def _header(frame: str, sec: int, nsec: int) -> Any:
    return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](sec, nsec), frame)


def _imu(frame: str, i: int) -> Any:
    rng = np.random.default_rng(i)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return T[IMU_TYPE](
        _header(frame, 1_700_000_000 + i, 123_456_789 + i),
        T["geometry_msgs/msg/Quaternion"](*q),
        rng.normal(size=9),
        T["geometry_msgs/msg/Vector3"](*rng.normal(size=3)),
        rng.normal(size=9),
        T["geometry_msgs/msg/Vector3"](*rng.normal(size=3)),
        rng.normal(size=9),
    )


def _pack(raws: list[bytes]) -> tuple[bytes, np.ndarray, np.ndarray]:
    sizes = np.array([len(r) for r in raws], dtype=np.int64)
    ends = np.cumsum(sizes) + 3  # a 3-byte prefix: offsets must not rely on alignment
    return b"xyz" + b"".join(raws), ends - sizes, ends


@pytest.mark.parametrize("count", [1, FEW_MESSAGES + 8])  # decoded by struct, by numpy
@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("frames", [FRAMES[:1], FRAMES[3:4], FRAMES])  # one length, mixed
def test_imu_fields_match_rosbags(frames: list[str], little_endian: bool, count: int) -> None:
    msgs = [_imu(frames[i % len(frames)], i) for i in range(count)]
    raws = [bytes(TS.serialize_cdr(m, IMU_TYPE, little_endian=little_endian)) for m in msgs]
    buf, starts, ends = _pack(raws)
    fields = decode_imu(buf, starts, ends, "/t", orientation=True)
    for i, raw in enumerate(raws):
        ref = TS.deserialize_cdr(raw, IMU_TYPE)
        assert fields.stamp[i] == ref.header.stamp.sec + ref.header.stamp.nanosec * 1e-9
        assert fields.angular_velocity_x[i] == ref.angular_velocity.x
        assert fields.angular_velocity_cov0[i] == ref.angular_velocity_covariance[0]
        o = ref.orientation
        assert fields.orientation is not None
        assert fields.orientation[i].tolist() == [o.x, o.y, o.z, o.w]


@pytest.mark.parametrize("frame", FRAMES)
def test_encode_imu_is_what_rosbags_reads(frame: str) -> None:
    template = bytes(TS.serialize_cdr(_imu(frame, 0), IMU_TYPE))
    stamps = np.array([1_700_000_000_000_000_001, 1_700_000_001_999_999_999], dtype=np.int64)
    rates = np.array([1.5e-5, -2.5e-5])
    quat = np.array([[0.1, 0.2, 0.3, 0.9], [0.0, 0.0, 0.0, 1.0]])
    raws = encode_imu(template, stamps, angular_velocity_x=rates, orientation=quat)
    for raw, ns, rate, q in zip(raws, stamps, rates, quat, strict=True):
        msg = TS.deserialize_cdr(raw, IMU_TYPE)
        assert msg.header.frame_id == frame
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == ns
        assert msg.angular_velocity.x == rate
        assert [msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w] == (
            q.tolist()
        )


@pytest.mark.parametrize("frame", FRAMES[:6])
@pytest.mark.parametrize(
    "names", [["nfs_turntable_joint"], ["a"], ["x", "nfs_turntable_joint", "yz"], []]
)
def test_joint_state_matches_rosbags(frame: str, names: list[str]) -> None:
    positions = np.arange(1, len(names) + 1) * 0.25 if names else np.array([0.75])
    msg = T[JOINT_STATE_TYPE](
        _header(frame, 12, 500), names, positions, np.zeros(len(positions)), np.array([])
    )
    raw = bytes(TS.serialize_cdr(msg, JOINT_STATE_TYPE))
    buf = b"\0" + raw
    stamp, position, _ = decode_joint_state(buf, 1, len(buf), "/j", 0, "nfs_turntable_joint")
    expected = positions[names.index("nfs_turntable_joint")] if len(names) > 1 else positions[0]
    assert stamp == 12 + 500e-9
    assert position == expected


def test_a_batch_of_joint_states_is_rosbags_message_by_message() -> None:
    """Layouts mixed in one batch (frame ids, joint lists, the turntable second of three):
    the vectorised decoder gives what rosbags deserializes, message by message."""
    rng = np.random.default_rng(4)
    layouts = [("f", ["nfs_turntable_joint"]), ("frame_x", ["nfs_turntable_joint"]),
               ("f", ["x", "nfs_turntable_joint", "yz"]), ("f", ["other"])]  # fmt: skip
    raws, want = [], []
    for i in range(60):
        frame, names = layouts[int(rng.integers(0, len(layouts)))] if i > 3 else layouts[i]
        positions = rng.standard_normal(len(names))
        # velocities: none (unknown), the turntable's (0.0 at rest, NaN in motion), fewer
        # than the joints (the turntable's missing: unknown), or another driver's measured
        # one (finite, non-zero: unknown)
        kind = int(rng.integers(0, 5)) if i > 3 else 0
        size = len(names) - (kind == 3)
        speeds = np.full(size if kind else 0, {2: np.nan, 4: 1e-4}.get(kind, 0.0))
        msg = T[JOINT_STATE_TYPE](
            _header(frame, 100 + i, 7 * i), names, positions, speeds, np.array([])
        )
        raws.append(bytes(TS.serialize_cdr(msg, JOINT_STATE_TYPE)))
        which = names.index("nfs_turntable_joint") if len(names) > 1 else 0
        motion = joint_motion(float(speeds[which]) if speeds.size > which else None)
        want.append((100 + i + 7 * i * 1e-9, positions[which], motion))
    ends = np.cumsum([len(r) for r in raws])
    starts = ends - [len(r) for r in raws]
    stamps, positions, motions = decode_joint_states(
        b"".join(raws), starts, ends, "/j", 0, "nfs_turntable_joint"
    )
    assert list(zip(stamps.tolist(), positions.tolist(), motions.tolist(), strict=True)) == want
    cut = ends.copy()
    cut[7] = starts[7] + 24  # message 7 ends inside its joint names
    with pytest.raises(BagError, match="message 7 on /j"):  # a bad one is still named
        decode_joint_states(b"".join(raws), starts, cut, "/j", 0, "nfs_turntable_joint")


def test_joint_state_without_position_or_matching_joint_is_refused() -> None:
    empty = T[JOINT_STATE_TYPE](_header("f", 1, 0), [], np.array([]), np.array([]), np.array([]))
    raw = bytes(TS.serialize_cdr(empty, JOINT_STATE_TYPE))
    with pytest.raises(BagError, match="without a position"):
        decode_joint_state(raw, 0, len(raw), "/j", 3, None)
    two = T[JOINT_STATE_TYPE](
        _header("f", 1, 0), ["a", "b"], np.array([1.0, 2.0]), np.array([]), np.array([])
    )
    raw = bytes(TS.serialize_cdr(two, JOINT_STATE_TYPE))
    with pytest.raises(BagError, match="none named turntable"):
        decode_joint_state(raw, 0, len(raw), "/j", 0, "turntable")


@pytest.mark.parametrize("frame", FRAMES[:6])
@pytest.mark.parametrize("status", [0, -1])
def test_navsat_latitude_matches_rosbags(frame: str, status: int) -> None:
    msg = T[NAV_SAT_FIX_TYPE](
        _header(frame, 1, 2),
        T["sensor_msgs/msg/NavSatStatus"](status, 1),
        -33.8688,
        151.2093,
        58.0,
        np.zeros(9),
        0,
    )
    raw = bytes(TS.serialize_cdr(msg, NAV_SAT_FIX_TYPE))
    latitude = decode_navsat_latitude(raw, 0, len(raw), "/fix", 0)
    if status < 0:
        assert np.isnan(latitude)
    else:
        assert latitude == msg.latitude


def test_short_or_foreign_messages_are_refused() -> None:
    raw = bytes(TS.serialize_cdr(_imu("gyro", 1), IMU_TYPE))
    cut = raw[: len(raw) - 8]
    with pytest.raises(BagError, match="message 0 on /g is not a valid CDR Imu"):
        decode_imu(cut, np.array([0]), np.array([len(cut)]), "/g")
    xcdr2 = raw[:1] + b"\x07" + raw[2:]
    with pytest.raises(BagError, match="unsupported CDR encapsulation"):
        decode_imu(xcdr2, np.array([0]), np.array([len(raw)]), "/g")
