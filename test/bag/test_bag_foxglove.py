"""Every bag the project writes, as Foxglove's tools read it (mcap + mcap-ros2-support), agrees
with our own fast reader message for message."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from foxglove import foxglove_read

from nfs_ros.bag.reader import read_bag
from nfs_ros.bag.synthetic import SyntheticFix, tactical_gyro, write_synthetic_bag

ROOT = Path(__file__).resolve().parents[2]
COMMITTED = sorted(p.parent for p in (ROOT / "test" / "data" / "bags").glob("*/metadata.yaml"))


def _agrees_with_our_reader(bag: Path) -> None:
    counts, decoded = foxglove_read(bag)
    ours = read_bag(bag)
    assert {t: i.count for t, i in ours.topics.items() if i.count} == counts
    for topic, series in ours.imu.items():
        msgs = decoded[topic]
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs]
        assert series.stamp.tolist() == stamps
        assert series.angular_velocity_x.tolist() == [m.angular_velocity.x for m in msgs]
        if series.orientation is not None:
            quat = [[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w]
                    for m in msgs]  # fmt: skip
            np.testing.assert_array_equal(series.orientation, quat)
    for topic, joints in ours.joints.items():
        assert joints.position.tolist() == [m.position[0] for m in decoded[topic]]
    for topic, navsat in ours.navsat.items():
        assert navsat.latitude_deg.tolist() == [m.latitude for m in decoded[topic]]
    for topic, raw in ours.raw.items():  # NorthFix, our own type, from the schema in the file
        assert len(raw) == len(decoded[topic])
        assert all(math.isfinite(m.azimuth) and m.variance > 0 for m in decoded[topic])


@pytest.mark.parametrize("bag", COMMITTED, ids=[p.name for p in COMMITTED])
def test_committed_bags(bag: Path) -> None:
    _agrees_with_our_reader(bag)


@pytest.mark.parametrize("compress", [False, True], ids=["plain", "zstd"])
def test_synthetic_bags_of_our_recorder(tmp_path: Path, compress: bool) -> None:
    spec = SyntheticFix(
        "four_position", math.radians(123.0), math.radians(-20.0), dwell_time=6.0,
        gyro=tactical_gyro(100.0), seed=5,
    )  # fmt: skip
    write_synthetic_bag(tmp_path / "bag", spec, compress=compress)
    assert len(list((tmp_path / "bag").glob("*.mcap"))) == 1
    _agrees_with_our_reader(tmp_path / "bag")


def test_bags_of_another_recorder(tmp_path: Path) -> None:
    spec = SyntheticFix(
        "two_position", 2.0, math.radians(50.0), dwell_time=5.0, gyro=tactical_gyro(50.0)
    )
    write_synthetic_bag(tmp_path / "bag", spec, recorder="rosbags", compress=True)
    _agrees_with_our_reader(tmp_path / "bag")
