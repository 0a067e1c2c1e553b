"""The orchestrator's inputs: the device streams on an intake thread, decoded into the fix run.

Data path (per sample, kept short): raw CDR from the subscriptions -> decoded stamp and value ->
the run's recorder (bytes as received) and its DwellSegmenter. Implements the sequence's
StreamsPort (ports.py).
"""

from __future__ import annotations

import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

import numpy as np
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from sensor_msgs.msg import Imu, JointState, NavSatFix

from nfs_ros.bag.cdr import decode_imu
from nfs_ros.errors import BagError, EstimationError
from nfs_ros.nodes.convert import motion_from_joint_state, roll_pitch_from_quaternion
from nfs_ros.nodes.qos import STREAM_QOS
from nfs_ros.orchestration.intake import IntakeStream, StreamIntake
from nfs_ros.orchestration.run import FixRun, StreamStats

STREAM_NAMES = ("gyro", "tilt", "joint")


def stamp_seconds(sec: int, nanosec: int) -> float:
    """Header stamp to float seconds: the one formula live and replay share."""
    return sec + nanosec * 1e-9


class TakenByIntake(CallbackGroup):
    """A callback group no executor ever runs: its subscriptions are drained by StreamIntake.

    rclpy's executors leave an entity out of their wait set when its group says it cannot
    execute, so the 1 kHz streams cost the executor nothing and nothing else takes their
    messages, while they stay subscriptions of the node itself (its name, namespace and remaps).
    """

    def can_execute(self, entity: object) -> bool:
        return False

    def beginning_execution(self, entity: object) -> bool:
        return False

    def ending_execution(self, entity: object) -> None:
        pass


class StreamInputs:
    """Subscriptions of the device streams and the NavSatFix, drained on the intake thread.

    rclpy takes one message per wait-set round, and a round over the orchestrator's services and
    timers (or a whole bringup's) costs far more than one over these subscriptions: a thread of
    their own waits on them only and takes each queue in a batch (intake.py).
    """

    def __init__(
        self,
        node: Node,
        tick: Callable[[float | None], Awaitable[None]],
        *,
        navsat_topic: str = "/fix",
    ) -> None:
        self._node = node
        self._tick = tick
        group = TakenByIntake()
        noop = _taken_by_intake

        def raw(msg_type: Any, topic: str, qos: Any) -> Subscription:
            return node.create_subscription(
                msg_type, topic, noop, qos, callback_group=group, raw=True
            )

        self.gyro_sub = raw(Imu, "gyro/rate", STREAM_QOS)
        self.tilt_sub = raw(Imu, "inclinometer/tilt", STREAM_QOS)
        self.joint_sub = raw(JointState, "turntable/joint_states", STREAM_QOS)
        # parameter navsat_topic: absolute by default, where GNSS drivers publish
        self.navsat_sub = raw(NavSatFix, navsat_topic, 10)
        #: the fix in progress, fed by the callbacks; set and cleared by the node
        self.run: FixRun | None = None
        self._stats = {name: StreamStats() for name in STREAM_NAMES}
        self._latest_joint_angle: float | None = None
        self._navsat_latitude: float | None = None
        self._intake = StreamIntake(
            node,
            [
                IntakeStream(self.gyro_sub, self._on_gyro, self._missed("gyro")),
                IntakeStream(self.tilt_sub, one_by_one(self._on_tilt), self._missed("tilt")),
                IntakeStream(self.joint_sub, one_by_one(self._on_joint), self._missed("joint")),
                IntakeStream(self.navsat_sub, one_by_one(self._on_navsat)),
            ],
            name=f"{node.get_name()}-intake",
        )

    # -- StreamsPort -----------------------------------------------------------------------------

    def stats(self, name: str) -> StreamStats:
        return self._stats[name]

    def navsat_latitude(self) -> float | None:
        return self._navsat_latitude

    async def tick(self, within: float | None = None) -> None:
        await self._tick(within)

    # -- for the node -----------------------------------------------------------------------------

    @property
    def all_stats(self) -> dict[str, StreamStats]:
        return self._stats

    def latest_joint_angle(self) -> float | None:
        return self._latest_joint_angle

    def forget_navsat(self) -> None:
        """Drop the latitude of the last NavSatFix (until the next one arrives)."""
        self._navsat_latitude = None

    def raw_subscriptions(self) -> list[tuple[Subscription, str]]:
        """The recorded device streams with their message types."""
        return [
            (self.gyro_sub, "sensor_msgs/msg/Imu"),
            (self.tilt_sub, "sensor_msgs/msg/Imu"),
            (self.joint_sub, "sensor_msgs/msg/JointState"),
        ]

    def start(self) -> None:
        self._intake.start()

    def stop(self) -> None:
        """Stop the intake thread (idempotent)."""
        self._intake.stop()

    def destroy(self) -> None:
        """Stop the intake thread and remove the subscriptions from the node."""
        self._intake.stop()
        for subscription in (self.gyro_sub, self.tilt_sub, self.joint_sub, self.navsat_sub):
            self._node.destroy_subscription(subscription)

    # -- data callbacks (short: decode, record, feed) --------------------------------------------

    def _missed(self, name: str) -> Callable[[int], None]:
        stats = self._stats[name]

        def missed(count: int) -> None:
            stats.lost_in_transport += count
            self._node.get_logger().warning(
                f"{name}: {count} message(s) lost between the publisher and this node "
                f"({stats.lost_in_transport} so far)",
                throttle_duration_sec=10.0,
            )

        return missed

    def _on_gyro(self, batch: list[bytes]) -> None:
        """A batch of raw gyro/rate messages: decode the three fields the solver needs."""
        now = time.monotonic()
        topic = self.gyro_sub.topic_name
        ends = np.cumsum([len(data) for data in batch], dtype=np.int64)
        starts = np.concatenate((np.zeros(1, dtype=np.int64), ends[:-1]))
        try:
            fields = decode_imu(b"".join(batch), starts, ends, topic)
        except BagError as exc:
            self._stats["gyro"].decode_errors += len(batch)
            self._node.get_logger().error(f"{topic}: undecodable batch: {exc}")
            return
        self._stats["gyro"].arrived(now, len(batch), float(fields.stamp[-1]))
        log_ns = time.time_ns()
        run = self.run
        if run is None:
            return
        with run.lock:
            run.record_many(topic, batch, fields.stamp, log_ns)
            try:
                run.on_rates(fields.stamp, fields.angular_velocity_x, fields.angular_velocity_cov0)
            except EstimationError as exc:
                run.fail(str(exc))

    def _on_tilt(self, data: bytes) -> None:
        now = time.monotonic()
        msg = deserialize_message(data, Imu)
        t = stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)
        self._stats["tilt"].arrived(now, 1, t)
        q = msg.orientation
        roll, pitch = roll_pitch_from_quaternion(q.x, q.y, q.z, q.w)
        run = self.run
        if run is None:
            return
        with run.lock:
            run.record(self.tilt_sub.topic_name, data, t, time.time_ns())
            try:
                run.on_tilt(t, roll, pitch)
            except EstimationError as exc:
                run.fail(str(exc))

    def _on_joint(self, data: bytes) -> None:
        now = time.monotonic()
        msg = deserialize_message(data, JointState)
        self._stats["joint"].arrived(now)
        if not msg.position:
            self._stats["joint"].decode_errors += 1
            return
        t = stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)
        angle = float(msg.position[0])
        # what the controller said (the dwell before a move ends on it), as replay decodes it
        motion = motion_from_joint_state(msg)
        self._latest_joint_angle = angle
        run = self.run
        if run is None:
            return
        with run.lock:
            if run.freeze_stamp is not None:
                return
            try:
                message = (self.joint_sub.topic_name, data, time.time_ns())
                run.on_joint(t, angle, message, motion)
            except EstimationError as exc:
                run.fail(str(exc))

    def _on_navsat(self, data: bytes) -> None:
        msg = deserialize_message(data, NavSatFix)
        if msg.status.status >= 0 and math.isfinite(msg.latitude) and abs(msg.latitude) <= 90.0:
            self._navsat_latitude = math.radians(msg.latitude)
        run = self.run
        if run is None:
            return
        with run.lock:
            if run.recorder is not None:
                run.recorder.write(self.navsat_sub.topic_name, data, time.time_ns())


def _taken_by_intake(_msg: object) -> None:
    """Never called: no executor runs TakenByIntake; StreamIntake takes the messages."""


def one_by_one(handler: Callable[[bytes], None]) -> Callable[[list[bytes]], None]:
    """A batch handler for a low-rate stream whose messages are handled one at a time."""

    def handle(batch: list[bytes]) -> None:
        for data in batch:
            handler(data)

    return handle
