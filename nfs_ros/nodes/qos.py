"""QoS profiles shared by the publishers and subscribers of nfs_ros's data streams."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: The raw device streams (gyro/rate, inclinometer/tilt, turntable/joint_states). Reliable with a
#: deep history, so the orchestrator and a recorder lose nothing at 1 kHz; a subscriber that
#: prefers best effort (rviz, plotjuggler, sensor-data QoS) still matches a reliable publisher.
STREAM_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=2000,
    durability=DurabilityPolicy.VOLATILE,
)

#: The fix topics: a late subscriber still gets the last fix.
LATCHED_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
