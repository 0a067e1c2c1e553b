"""What the orchestrator publishes: the fix (`heading`, `heading/imu`, `heading/pose`), `status`.

The messages themselves are built in nfs_ros/nodes/fix_messages.py; this module owns the
publishers and the status message, and implements the sequence's StatusPort.
"""

from __future__ import annotations

import time

from geometry_msgs.msg import PoseWithCovarianceStamped
from nfs_interfaces.msg import NorthFinderStatus, NorthFix
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import Imu

from nfs_ros.nodes.fix_messages import (
    fuseable,
    heading_imu_message,
    heading_pose_message,
    north_fix_message,
)
from nfs_ros.nodes.qos import LATCHED_QOS
from nfs_ros.orchestration.ports import Phase
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.vehicle import VehicleFix

STATUS_PERIOD = 0.5  # s between periodic `status` messages (also sent at every change)


class FixOutputs:
    """Publishers of the fix topics and of `status` (StatusPort)."""

    def __init__(self, node: Node, group: CallbackGroup) -> None:
        self._node = node
        self._heading_pub = node.create_publisher(NorthFix, "heading", LATCHED_QOS)
        self._imu_pub = node.create_publisher(Imu, "heading/imu", LATCHED_QOS)
        self._pose_pub = node.create_publisher(
            PoseWithCovarianceStamped, "heading/pose", LATCHED_QOS
        )
        self._status_pub = node.create_publisher(NorthFinderStatus, "status", 10)
        self.phase = Phase.IDLE
        self.status = NorthFinderStatus(state_name=Phase.IDLE.label)
        self.last_fix: NorthFix | None = None
        self.fixes_done = 0
        self.fixes_failed = 0
        self.timer = node.create_timer(STATUS_PERIOD, self.publish_status, callback_group=group)

    def destroy(self) -> None:
        """Remove the publishers (the node removes the timer)."""
        for publisher in (self._heading_pub, self._imu_pub, self._pose_pub, self._status_pub):
            self._node.destroy_publisher(publisher)

    @property
    def heading_topic(self) -> str:
        return self._heading_pub.topic_name

    def report(
        self,
        phase: Phase,
        *,
        progress: float = 0.0,
        index: int = 0,
        count: int = 0,
        scheme: str | None = None,
        failure: str | None = None,
    ) -> None:
        """StatusPort: the new phase; `status` is published at once when it changed."""
        status = self.status
        changed = phase != self.phase or index != status.position_index
        self.phase = phase
        status.state = int(phase)
        status.state_name = phase.label
        if scheme is not None:
            status.scheme = scheme
        status.position_index = index
        status.position_count = count
        status.progress = float(progress)
        if failure is not None:
            status.last_failure = failure
            self.fixes_failed += 1
        elif phase is Phase.DONE:
            self.fixes_done += 1
        if changed:
            self.publish_status()

    def publish_status(self) -> None:
        self.status.header.stamp = self._node.get_clock().now().to_msg()
        self._status_pub.publish(self.status)

    def publish_fix(self, vehicle: VehicleFix, run: FixRun) -> NorthFix:
        """Publish the fix on `heading` (and into the run's bag), and on `heading/imu` and
        `heading/pose` unless it is ambiguous or unreliable; the `heading` message."""
        config = run.config
        message = north_fix_message(vehicle, config.frame_id)
        self._heading_pub.publish(message)
        withheld = fuseable(vehicle)
        if withheld:
            self._node.get_logger().warning(
                f"fix {withheld}: published on heading only, not on heading/imu, heading/pose"
            )
        else:
            self._imu_pub.publish(heading_imu_message(vehicle, config.frame_id))
            self._pose_pub.publish(heading_pose_message(vehicle, config.world_frame_id))
        self.last_fix = message
        with run.lock:
            if run.recorder is not None:
                run.recorder.write_message(self.heading_topic, message, time.time_ns())
        return message
