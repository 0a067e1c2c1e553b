"""Publish a bag's topics into a running ROS graph, as ``ros2 bag play`` would.

Messages go out in receive-time order with their original spacing (divided by ``rate``), each on
a publisher with the QoS the topic was recorded with (``offered_qos_profiles``; rclpy's default
when the bag has none), and as the recorded bytes (rclpy's ``Publisher.publish`` takes
serialized ``bytes`` and hands them to ``publish_raw``): nothing is re-encoded, header stamps
are the recorded ones.
"""

from __future__ import annotations

import importlib
import math
import time
from collections import Counter
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nfs_ros.bag.qos import to_rclpy_qos
from nfs_ros.bag.reader import TopicInfo, read_raw
from nfs_ros.errors import BagError, ConfigError

if TYPE_CHECKING:
    from rclpy.context import Context


@dataclass(frozen=True)
class PlayStats:
    """What a playback did.

    Attributes:
        published: messages published per topic.
        duration: s of wall time from the first to the last message.
        bag_duration: s between the first and the last message's receive time in the bag.
        max_lateness: s, the latest a message left after its scheduled time.
    """

    published: dict[str, int]
    duration: float
    bag_duration: float
    max_lateness: float


def message_class(msgtype: str) -> Any:
    """The rclpy message class of a ROS type name such as ``sensor_msgs/msg/Imu``.

    Raises:
        BagError: the type's Python package is not importable here.
    """
    package, kind, name = [*msgtype.split("/"), "", ""][:3]
    try:
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise BagError(f"message type {msgtype} is not available in this environment") from exc


def _publishers(
    node: Any, topics: dict[str, TopicInfo], wanted: Collection[str]
) -> dict[str, Any]:
    from rclpy.qos import QoSProfile

    pubs = {}
    for name in wanted:
        info = topics[name]
        qos = to_rclpy_qos(info.qos[0]) if info.qos else QoSProfile(depth=10)
        pubs[name] = node.create_publisher(message_class(info.msgtype), name, qos)
    return pubs


def play(
    bag_path: str | Path,
    *,
    context: Context | None = None,
    rate: float = 1.0,
    topics: Collection[str] | None = None,
    delay: float = 0.5,
    allow_truncated: bool = False,
    node_name: str = "nfs_bag_player",
    should_stop: Callable[[], bool] | None = None,
) -> PlayStats:
    """Publish the bag's messages with their recorded timing and QoS.

    Args:
        bag_path: the bag.
        context: an initialised rclpy Context (None: the global one, which must be initialised).
        rate: speed factor (2.0 plays twice as fast).
        topics: only these topics (None: all).
        delay: s to wait after creating the publishers, so subscribers discover them first.
        allow_truncated: play a killed recording up to its last complete chunk.
        node_name: name of the player node.
        should_stop: polled between messages; True ends the playback early.

    Raises:
        BagError: unreadable bag, unknown topic, type not importable.
        ConfigError: a rate that is not finite and positive.
    """
    import rclpy

    if not (math.isfinite(rate) and rate > 0.0):
        raise ConfigError(f"rate must be finite and > 0, got {rate}")
    if not (math.isfinite(delay) and delay >= 0.0):
        raise ConfigError(f"delay must be finite and >= 0, got {delay}")
    info, messages = read_raw(bag_path, topics=topics, allow_truncated=allow_truncated)
    wanted = sorted({topic for _, topic, _ in messages} if topics is None else set(topics))
    node = rclpy.create_node(node_name, context=context, start_parameter_services=False)
    try:
        pubs = _publishers(node, info, wanted)
        time.sleep(delay)
        counts: Counter[str] = Counter()
        lateness = 0.0
        if not messages:
            return PlayStats({}, 0.0, 0.0, 0.0)
        first = messages[0][0]
        start = time.monotonic()
        for log_time, topic, data in messages:
            target = start + (log_time - first) * 1e-9 / rate
            while (wait := target - time.monotonic()) > 0.0:
                time.sleep(min(wait, 0.05))
                if should_stop is not None and should_stop():
                    break
            if should_stop is not None and should_stop():
                break
            pubs[topic].publish(data)
            counts[topic] += 1
            lateness = max(lateness, time.monotonic() - target)
        return PlayStats(
            dict(counts),
            time.monotonic() - start,
            (messages[-1][0] - first) * 1e-9,
            lateness,
        )
    finally:
        node.destroy_node()
