"""Stamps out of order, reversed or with gaps: flagged or refused, the same rule live and replay.

The bags are damaged copies of a committed good bag (nfs_ros/bench/bag_damage.py): a gyro block
stamped 5 s back, joint states out of order, time reversed. Each must either say `reliable:
false` with the reason (JSON and stderr) or refuse with one line; none may replay silently.
"""

from __future__ import annotations

import gc
import json
from pathlib import Path

import numpy as np
import pytest

from nfs_ros.bench.bag_damage import copy_bag
from nfs_ros.cli.main import main
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.stamps import StampCheck, StreamStamps

GOOD = Path(__file__).resolve().parents[1] / "data" / "bags" / "four_position_az037_lat48"
SECOND = 1_000_000_000


def test_a_block_stamped_back_is_dropped_and_counted() -> None:
    stream = StreamStamps("gyro/rate", gap=2.0)
    t = np.arange(100) * 0.01
    t[40:50] -= 5.0
    keep = stream.keep(t)
    assert keep.sum() == 90 and not keep[40:50].any()
    assert stream.dropped == 10 and stream.max_backward == pytest.approx(4.99)
    assert stream.refusal() == ""  # 10 % out of order: doubtful, not yet untrusted
    assert any("out of order" in w for w in stream.warnings())


def test_scalar_and_batch_paths_agree() -> None:
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.0, 0.3, 400))
    t[rng.integers(0, 400, 20)] -= rng.uniform(0.0, 4.0, 20)
    batch, scalar = StreamStamps("s", gap=0.5), StreamStamps("s", gap=0.5)
    mask = np.concatenate([batch.keep(chunk) for chunk in np.array_split(t, 7)])
    assert mask.tolist() == [scalar.keep_one(float(x)) for x in t]
    for field in ("count", "dropped", "gaps", "latest", "max_backward", "max_gap", "max_gap_at"):
        assert getattr(batch, field) == pytest.approx(getattr(scalar, field)), field


def test_reversed_time_is_refused_and_gaps_are_warned() -> None:
    reversed_stream = StreamStamps("gyro/rate", gap=2.0)
    reversed_stream.keep(np.arange(50.0)[::-1])
    assert "time reversed" in reversed_stream.refusal()
    gappy = StreamStamps("turntable/joint_states", gap=2.0)
    gappy.keep(np.concatenate([np.arange(10.0) * 0.1, 10.0 + np.arange(10.0) * 0.1]))
    assert gappy.gaps == 1 and gappy.max_gap == pytest.approx(9.1)
    assert gappy.refusal() == "" and "gap" in gappy.warnings()[0]
    assert StampCheck(2.0).tilt.gap == float("inf")  # the tilt may pause during moves


def test_segmenter_drops_out_of_order_joint_states_instead_of_failing() -> None:
    segmenter = DwellSegmenter(settle_time=0.0, min_dwell=0.1, stamp_gap=2.0)
    for t in (0.0, 0.1, 0.3, 0.2, 0.4):
        segmenter.feed_joint(t, 0.0)
    assert segmenter.stamps.joint.dropped == 1
    assert segmenter.latest_joint_stamp == pytest.approx(0.4)


def replay_json(bag: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, dict, str]:
    # rclpy prints a never-retrieved Future's exception when it is collected: one left by an
    # earlier in-process test must not land in what replay printed
    gc.collect()
    capsys.readouterr()
    code = main(["replay", str(bag), "--json"])
    captured = capsys.readouterr()
    return code, json.loads(captured.out) if code == 0 else {}, captured.err


def test_good_bag_is_reliable(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = replay_json(GOOD, capsys)
    assert code == 0 and out["reliable"] and err == ""


def test_gyro_block_stamped_5s_back_is_flagged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "gyro_back"

    def back(topic: str, index: int, log: int, stamp: int) -> tuple[int, int]:
        return log, stamp - 5 * SECOND if 300 <= index < 320 else stamp

    copy_bag(GOOD, bag, back, ("gyro/rate",))
    code, out, err = replay_json(bag, capsys)
    assert code == 0
    assert not out["reliable"] and "gyro/rate: 20 samples" in out["warning"]
    assert "out of order" in out["warning"]
    assert err.startswith("nfs replay: warning: unreliable fix") and err.count("\n") == 1


def test_joint_states_out_of_order_are_flagged(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = tmp_path / "joints_swapped"
    info: dict[int, int] = {}

    def swap(topic: str, index: int, log: int, stamp: int) -> tuple[int, int]:
        # messages 42 and 82 arrive after a later one: stamped 0.1 s before their predecessor
        info[index] = stamp
        if index in (42, 82):
            return log, info[index - 1] - SECOND // 10
        return log, stamp

    copy_bag(GOOD, bag, swap, ("turntable/joint_states",))
    code, out, err = replay_json(bag, capsys)
    assert code == 0
    assert not out["reliable"] and "turntable/joint_states: 2 samples" in out["warning"]
    assert "unreliable fix" in err


def test_time_reversed_bag_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "reversed"
    mirror = 2 * 1_765_000_000 * SECOND + 200 * SECOND

    def reverse(topic: str, index: int, log: int, stamp: int) -> tuple[int, int]:
        return log, mirror - stamp

    copy_bag(GOOD, bag, reverse, ("gyro/rate", "turntable/joint_states", "inclinometer/tilt"))
    code, _, err = replay_json(bag, capsys)
    assert code == 1
    assert err.count("\n") == 1 and "stamps run backwards" in err and "time reversed" in err
