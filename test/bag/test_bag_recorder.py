"""BagRecorder: round trip through rosbags and our reader, QoS, every exit path, SIGKILL."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.interfaces import QosDurability, QosReliability

from nfs_ros.bag.reader import read_bag, read_raw
from nfs_ros.bag.recorder import BagRecorder, serialize
from nfs_ros.bag.synthetic import _latched_qos, _sensor_qos
from nfs_ros.bag.typestore import IMU_TYPE, JOINT_STATE_TYPE, NORTH_FIX_TYPE, nfs_typestore
from nfs_ros.errors import BagError

TS: Any = nfs_typestore()
T: Any = TS.types
ROOT = Path(__file__).resolve().parents[2]


def _stamp(ns: int) -> Any:
    return T["builtin_interfaces/msg/Time"](ns // 10**9, ns % 10**9)


def _imu(ns: int, rate: float, frame: str = "gyro_link") -> bytes:
    msg = T[IMU_TYPE](
        T["std_msgs/msg/Header"](_stamp(ns), frame),
        T["geometry_msgs/msg/Quaternion"](0.01, -0.02, 0.0, math.sqrt(1 - 0.0005)),
        np.zeros(9),
        T["geometry_msgs/msg/Vector3"](rate, 0.0, 0.0),
        np.full(9, 1e-10),
        T["geometry_msgs/msg/Vector3"](0.0, 0.0, 9.81),
        np.zeros(9),
    )
    return bytes(TS.serialize_cdr(msg, IMU_TYPE))


def _joint(ns: int, angle: float) -> bytes:
    msg = T[JOINT_STATE_TYPE](
        T["std_msgs/msg/Header"](_stamp(ns), "base"),
        ["nfs_turntable_joint"],
        np.array([angle]),
        np.array([0.0]),
        np.array([], dtype=np.float64),
    )
    return bytes(TS.serialize_cdr(msg, JOINT_STATE_TYPE))


def _record(path: Path, n: int, **kwargs: object) -> tuple[np.ndarray, np.ndarray]:
    stamps = 1_765_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    rates = np.random.default_rng(1).normal(0.0, 1e-5, n)
    with BagRecorder(path, **kwargs) as bag:  # type: ignore[arg-type]
        bag.add_topic("/nfs/gyro/rate", IMU_TYPE, qos=[_sensor_qos()])
        bag.add_topic("/nfs/turntable/joint_states", JOINT_STATE_TYPE, qos=[_sensor_qos()])
        for i in range(n):
            bag.write("/nfs/gyro/rate", _imu(int(stamps[i]), float(rates[i])), int(stamps[i]) + 7)
            if i % 10 == 0:
                bag.write(
                    "/nfs/turntable/joint_states", _joint(int(stamps[i]), i * 1e-3), int(stamps[i])
                )
    return stamps, rates


@pytest.mark.parametrize("compress", [False, True])
def test_round_trip_rosbags_and_fast_reader_agree(tmp_path: Path, compress: bool) -> None:
    path = tmp_path / "bag"
    stamps, rates = _record(path, 3000, chunk_bytes=64 * 1024, compress=compress)
    with AnyReader([path], default_typestore=TS) as reader:
        ref: dict[str, list[Any]] = {"/nfs/gyro/rate": [], "/nfs/turntable/joint_states": []}
        for conn, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            ref[conn.topic].append((log_time, msg))
    ours = read_bag(path)
    assert ours.complete and ours.warning == ""
    gyro = ours.imu["/nfs/gyro/rate"]
    assert len(ref["/nfs/gyro/rate"]) == gyro.stamp.size == 3000
    for i, (log_time, msg) in enumerate(ref["/nfs/gyro/rate"]):
        assert gyro.log_time[i] == log_time == stamps[i] + 7
        assert gyro.stamp[i] == msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        assert gyro.angular_velocity_x[i] == msg.angular_velocity.x == rates[i]
        assert gyro.angular_velocity_cov0[i] == msg.angular_velocity_covariance[0]
    joints = ours.joints["/nfs/turntable/joint_states"]
    assert joints.position.tolist() == [
        m.position[0] for _, m in ref["/nfs/turntable/joint_states"]
    ]
    assert ours.topics["/nfs/gyro/rate"].count == 3000


def test_offered_qos_is_in_metadata_and_mcap(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    with BagRecorder(path) as bag:
        bag.add_topic("/nfs/gyro/rate", IMU_TYPE, qos=[_sensor_qos()])
        bag.add_topic("/nfs/heading", NORTH_FIX_TYPE, qos=[_latched_qos()])
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    qos = {
        t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
        for t in meta["topics_with_message_count"]
    }
    assert qos["/nfs/gyro/rate"][0]["reliability"] == "reliable"
    assert qos["/nfs/heading"][0]["durability"] == "transient_local"
    assert qos["/nfs/heading"][0]["depth"] == 1
    info, _ = read_raw(path)
    assert info["/nfs/heading"].qos[0].durability == QosDurability.TRANSIENT_LOCAL
    assert info["/nfs/gyro/rate"].qos[0].reliability == QosReliability.RELIABLE
    with AnyReader([path], default_typestore=TS) as reader:  # rosbags sees the same
        ext: dict[str, Any] = {c.topic: c.ext for c in reader.connections}
        assert ext["/nfs/heading"].offered_qos_profiles[0].depth == 1


def test_metadata_rewritten_per_chunk_is_what_a_fresh_dump_of_it_gives(tmp_path: Path) -> None:
    """metadata.yaml is made from a template with placeholders for its numbers: the text after
    each chunk (and at close) is exactly libyaml's dump of what it says, with the counts on
    disk."""
    from nfs_ros.bag.recorder import _yaml

    path = tmp_path / "bag"
    with BagRecorder(path, chunk_bytes=4096, custom_data={"nfs_ros.test": "a: [1, 2]"}) as bag:
        bag.add_topic("/nfs/gyro/rate", IMU_TYPE, qos=[_sensor_qos()])
        bag.add_topic("/nfs/turntable/joint_states", JOINT_STATE_TYPE, qos=[_sensor_qos()])
        seen: list[str] = []
        for i in range(40):  # several chunks of ~12 messages
            bag.write("/nfs/gyro/rate", _imu(10**18 + i * 10**6, 1e-5), 10**18 + i * 10**6)
            text = (path / "metadata.yaml").read_text()
            if text not in seen[-1:]:
                seen.append(text)
        bag.write("/nfs/turntable/joint_states", _joint(10**18, 0.5), 10**18 + 5)
    seen.append((path / "metadata.yaml").read_text())
    assert len(seen) >= 4  # the first, some chunks, the final one
    for text in seen:
        assert text == _yaml(yaml.safe_load(text))
    meta = yaml.safe_load(seen[-1])["rosbag2_bagfile_information"]
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]
    }
    assert counts == {"/nfs/gyro/rate": 40, "/nfs/turntable/joint_states": 1}
    assert meta["message_count"] == meta["files"][0]["message_count"] == 41
    assert meta["starting_time"]["nanoseconds_since_epoch"] == 10**18
    assert meta["duration"]["nanoseconds"] == 39 * 10**6
    assert meta["custom_data"]["nfs_ros.test"] == "a: [1, 2]"
    middle = yaml.safe_load(seen[1])["rosbag2_bagfile_information"]
    assert 0 < middle["message_count"] < 40


def test_closed_on_exception_and_close_is_idempotent(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    with pytest.raises(RuntimeError), BagRecorder(path) as bag:
        bag.add_topic("/g", IMU_TYPE)
        bag.write("/g", _imu(10**18, 1.0), 10**18)
        raise RuntimeError("boom")
    assert bag.closed
    bag.close()
    contents = read_bag(path)  # footer and summary written: a complete bag
    assert contents.complete and contents.imu["/g"].angular_velocity_x.tolist() == [1.0]
    with AnyReader([path], default_typestore=TS) as reader:
        assert reader.message_count == 1
    with pytest.raises(BagError, match="recorder closed"):
        bag.write("/g", _imu(10**18, 1.0), 10**18)


def test_misuse_is_a_clear_error(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "bag") as bag:
        with pytest.raises(BagError, match="not registered"):
            bag.write("/nope", b"\0\1\0\0", 1)
        with pytest.raises(BagError, match="unknown message type"):
            bag.add_topic("/x", "nope_msgs/msg/Nope")
        bag.add_topic("/x", IMU_TYPE)
        with pytest.raises(BagError, match="registered twice"):
            bag.add_topic("/x", IMU_TYPE)
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="cannot create bag"):
        BagRecorder(tmp_path / "exists").open()


def test_rclpy_messages_serialize_exactly() -> None:
    """rclpy's serialize_message pads a trailing empty float64[]; ours is what rosbags reads."""
    sensor_msgs = pytest.importorskip("sensor_msgs.msg")
    nfs_msgs = pytest.importorskip("nfs_interfaces.msg")
    joint = sensor_msgs.JointState(name=["nfs_turntable_joint"], position=[0.5], effort=[])
    raw = serialize(joint, JOINT_STATE_TYPE)
    back = TS.deserialize_cdr(raw, JOINT_STATE_TYPE)
    assert back.position.tolist() == [0.5] and back.effort.size == 0
    fix = nfs_msgs.NorthFix(azimuth=1.25, scheme="four_position", positions=[0.0, math.pi])
    fix.azimuth_alternative = math.nan
    back = TS.deserialize_cdr(serialize(fix, NORTH_FIX_TYPE), NORTH_FIX_TYPE)
    assert back.azimuth == 1.25 and back.scheme == "four_position"
    assert back.positions.tolist() == [0.0, math.pi] and math.isnan(back.azimuth_alternative)
    with pytest.raises(BagError, match="cannot serialize"):
        serialize(joint, NORTH_FIX_TYPE)


_CHILD = textwrap.dedent(
    """
    import sys, time
    sys.path.insert(0, {root!r})
    sys.path.insert(0, {here!r})
    from test_bag_recorder import _imu
    from nfs_ros.bag.recorder import BagRecorder
    custom = {{"nfs_ros.request": '{{"scheme": "two_position"}}'}}
    bag = BagRecorder({path!r}, chunk_bytes=32 * 1024, flush_period={period}, custom_data=custom)
    bag.open()
    bag.add_topic("/nfs/gyro/rate", "sensor_msgs/msg/Imu")
    i = 0
    while True:
        bag.write("/nfs/gyro/rate", _imu(10**18 + i * 10**6, float(i)), 10**18 + i * 10**6)
        i += 1
        if {explicit} and i % 500 == 0:
            bag.flush()
            print(i, flush=True)
        if not {explicit} and i == 700:
            time.sleep(5 * {period})
            print(i, flush=True)
            time.sleep(60)
    """
)


@pytest.mark.parametrize("explicit", [True, False], ids=["chunks", "timer"])
def test_sigkill_mid_recording_is_readable_to_the_last_chunk(
    tmp_path: Path, explicit: bool
) -> None:
    path = tmp_path / "killed"
    code = _CHILD.format(
        root=str(ROOT),
        here=str(Path(__file__).parent),
        path=str(path),
        period=0.2,
        explicit=explicit,
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        flushed = 0
        while flushed < (3000 if explicit else 700):
            line = child.stdout.readline()
            assert line, "recorder child ended early"
            flushed = int(line)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.kill()
        child.wait(timeout=10)
    assert child.returncode == -signal.SIGKILL
    with pytest.raises(BagError, match=r"no MCAP footer.*refusing an incomplete bag"):
        read_bag(path)
    contents = read_bag(path, allow_truncated=True)
    assert not contents.complete and "recording killed" in contents.warning
    gyro = contents.imu["/nfs/gyro/rate"]
    rate = gyro.angular_velocity_x
    assert rate.size >= flushed  # everything flushed before the kill is there
    assert rate.tolist() == [float(i) for i in range(rate.size)]  # an exact prefix
    assert contents.provenance.scheme == "two_position"  # the MCAP record survives the kill
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["nfs_ros.recording"].startswith("in progress")
    (topic,) = meta["topics_with_message_count"]
    assert topic["message_count"] == meta["message_count"]
    if explicit:  # killed while writing: metadata.yaml may lag the chunk being written then
        assert flushed <= meta["message_count"] <= rate.size
    else:  # killed while idle: metadata.yaml describes exactly the chunks on disk
        assert meta["message_count"] == rate.size
        assert meta["starting_time"]["nanoseconds_since_epoch"] == gyro.log_time[0]
        assert meta["duration"]["nanoseconds"] == gyro.log_time[-1] - gyro.log_time[0]


def test_cut_file_is_refused_or_read_to_its_last_complete_chunk(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    _record(path, 2000, chunk_bytes=32 * 1024)
    mcap = path / "bag.mcap"
    cut = tmp_path / "cut"
    shutil.copytree(path, cut)
    size = mcap.stat().st_size
    with (cut / "bag.mcap").open("r+b") as f:
        f.truncate(size // 2)
    with pytest.raises(BagError, match=r"truncated at byte \d+"):
        read_bag(cut)
    part = read_bag(cut, allow_truncated=True)
    n = part.imu["/nfs/gyro/rate"].stamp.size
    full = read_bag(path).imu["/nfs/gyro/rate"]
    assert 0 < n < 2000
    assert part.imu["/nfs/gyro/rate"].angular_velocity_x.tolist() == (
        full.angular_velocity_x[:n].tolist()
    )


def test_a_damaged_chunk_fails_its_crc(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    _record(path, 500, chunk_bytes=16 * 1024)
    bad = tmp_path / "bad"
    shutil.copytree(path, bad)
    mcap = bad / "bag.mcap"
    data = bytearray(mcap.read_bytes())
    at = data.index(_imu(1_765_000_000_000_000_000 + 200 * 5_000_000, 0.0)[:12])
    data[at + 40] ^= 0xFF  # inside a message of a middle chunk (uncompressed)
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match=r"chunk at byte \d+ fails its CRC check"):
        read_bag(bad)
    assert read_bag(path).complete
