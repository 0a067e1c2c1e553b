"""The player publishes a bag's bytes, with its timing and QoS, into a live (private) graph."""

from __future__ import annotations

import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest

from nfs_ros.bag.player import message_class, play
from nfs_ros.bag.reader import read_raw
from nfs_ros.errors import BagError, ConfigError

pytestmark = pytest.mark.ros

BAG = Path(__file__).resolve().parents[2] / "test" / "data" / "bags" / "four_position_az037_lat48"
RATE = 40.0


def test_play_into_a_subscriber_keeps_bytes_counts_timing_and_qos(
    ros_context: Any, spinning_executor: Any
) -> None:
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    info, messages = read_raw(BAG)
    node = rclpy.create_node("player_test_listener", context=ros_context)
    received: dict[str, list[tuple[float, bytes]]] = defaultdict(list)
    lock = threading.Lock()
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)

    def listener(topic: str) -> Any:
        def callback(data: bytes) -> None:
            with lock:
                received[topic].append((time.monotonic(), data))

        return callback

    for topic, topic_info in info.items():
        node.create_subscription(
            message_class(topic_info.msgtype), topic, listener(topic), qos, raw=True
        )
    spinning_executor.add(node)
    seen_qos: dict[str, Any] = {}

    def inspect_graph() -> bool:
        if not seen_qos:
            for topic in ("/nfs/heading", "/nfs/gyro/rate"):
                endpoints = node.get_publishers_info_by_topic(topic)
                if endpoints:
                    seen_qos[topic] = endpoints[0].qos_profile
        return False

    stats = play(BAG, context=ros_context, rate=RATE, delay=1.0, should_stop=inspect_graph)
    deadline = time.monotonic() + 5.0
    expected = {t: sum(1 for _, topic, _ in messages if topic == t) for t in info}
    while time.monotonic() < deadline:
        with lock:
            if all(len(received[t]) >= n for t, n in expected.items()):
                break
        time.sleep(0.05)
    node.destroy_node()
    assert stats.published == expected
    with lock:
        assert {t: len(v) for t, v in received.items()} == expected
        gyro_bytes = [data for _, data in received["/nfs/gyro/rate"]]
        times = sorted(t for v in received.values() for t, _ in v)
    assert gyro_bytes == [d for _, topic, d in messages if topic == "/nfs/gyro/rate"]
    # never ahead of the schedule: the span received is at least the bag's span over the rate
    assert times[-1] - times[0] >= 0.95 * stats.bag_duration / RATE
    assert seen_qos["/nfs/heading"].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert seen_qos["/nfs/gyro/rate"].reliability == ReliabilityPolicy.RELIABLE


def test_bad_arguments_are_refused(ros_context: Any, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="rate must be finite"):
        play(BAG, context=ros_context, rate=0.0)
    with pytest.raises(BagError, match="no topic /nope"):
        play(BAG, context=ros_context, topics=["/nope"], delay=0.0)
    with pytest.raises(BagError, match="no such bag"):
        play(tmp_path / "none", context=ros_context)
    with pytest.raises(BagError, match="not available"):
        message_class("nope_msgs/msg/Nope")
