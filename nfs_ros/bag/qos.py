"""QoS profiles between rclpy and rosbag2's ``offered_qos_profiles`` (rosbags' ``Qos``).

Pure: rclpy profiles are read by attribute (duck typing), and the reverse conversion imports rclpy
only when called. The enum values of rclpy and rosbags share their names.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile
    from rosbags.interfaces import Qos

# rosbag2's spelling of "no deadline/lifespan/lease": what rmw reports for an infinite duration
INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807


def _time(value: Any) -> Any:
    from rosbags.interfaces import QosTime

    if hasattr(value, "nanoseconds"):
        ns = int(value.nanoseconds)
    elif isinstance(value, int | float):
        ns = int(value)
    else:
        ns = int(value.sec) * 1_000_000_000 + int(value.nsec)
    if ns <= 0:  # rclpy's "default" (0) means infinite, as rosbag2 records it
        return QosTime(INFINITE_SEC, INFINITE_NSEC)
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _enum_name(value: Any) -> str:
    """Name of an rclpy/rosbags policy enum, or of its integer value."""
    name = getattr(value, "name", None)
    if isinstance(name, str):
        return name.upper()
    raise TypeError(f"not a QoS policy enum: {value!r}")


def to_bag_qos(profile: Any) -> Qos:
    """A rosbags ``Qos`` from an rclpy ``QoSProfile`` (or anything with the same attributes).

    Args:
        profile: rclpy QoSProfile, or a ``TopicEndpointInfo.qos_profile``, or a rosbags Qos.

    Returns:
        The rosbags Qos recorded in the bag's metadata.
    """
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
    )

    if isinstance(profile, Qos):
        return profile
    return Qos(
        history=QosHistory[_enum_name(profile.history)],
        depth=int(profile.depth),
        reliability=QosReliability[_enum_name(profile.reliability)],
        durability=QosDurability[_enum_name(profile.durability)],
        deadline=_time(profile.deadline),
        lifespan=_time(profile.lifespan),
        liveliness=QosLiveliness[_enum_name(profile.liveliness)],
        liveliness_lease_duration=_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def to_rclpy_qos(qos: Qos) -> QoSProfile:
    """An rclpy ``QoSProfile`` publishing as the recorded profile did (as ``ros2 bag play``).

    Unknown or system-default policies fall back to rclpy's defaults (keep last 10, reliable,
    volatile); infinite durations become rclpy's "default" (0).
    """
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    def duration(t: Any) -> Duration:
        if t.sec >= INFINITE_SEC:
            return Duration()
        return Duration(seconds=t.sec, nanoseconds=t.nsec)

    history = HistoryPolicy.__members__.get(qos.history.name, HistoryPolicy.KEEP_LAST)
    if history in (HistoryPolicy.UNKNOWN, HistoryPolicy.SYSTEM_DEFAULT):
        history = HistoryPolicy.KEEP_LAST
    reliability = ReliabilityPolicy.__members__.get(qos.reliability.name)
    if reliability in (None, ReliabilityPolicy.UNKNOWN, ReliabilityPolicy.BEST_AVAILABLE):
        reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.__members__.get(qos.durability.name)
    if durability in (None, DurabilityPolicy.UNKNOWN, DurabilityPolicy.BEST_AVAILABLE):
        durability = DurabilityPolicy.VOLATILE
    liveliness = LivelinessPolicy.__members__.get(qos.liveliness.name)
    if liveliness in (None, LivelinessPolicy.UNKNOWN, LivelinessPolicy.BEST_AVAILABLE):
        liveliness = LivelinessPolicy.SYSTEM_DEFAULT
    return QoSProfile(
        history=history,
        depth=max(1, int(qos.depth)),
        reliability=reliability,
        durability=durability,
        deadline=duration(qos.deadline),
        lifespan=duration(qos.lifespan),
        liveliness=liveliness,
        liveliness_lease_duration=duration(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions,
    )
