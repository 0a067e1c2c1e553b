"""The orchestrator's intake thread and tick, over real rclpy and DDS: messages a publisher sent
that never arrived are counted, and the tick costs nothing while nobody waits."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import pytest

pytest.importorskip("rclpy")

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from nfs_ros.orchestration.intake import IntakeStream, StreamIntake
from nfs_ros.orchestration.streams import TakenByIntake, one_by_one
from nfs_ros.orchestration.turntable import Ticker

SHALLOW = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=5
)


def wait_for(condition: Callable[[], bool], timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def test_messages_lost_between_publisher_and_intake_are_counted(ros_context: Any) -> None:
    """A reader history of 5 overflows while the intake's handler is held: the messages it
    dropped are gaps in the publication sequence numbers, counted; the rest all arrive."""
    from rclpy.node import Node

    node = Node("intake_gaps", context=ros_context)
    publisher = node.create_publisher(Imu, "gaps", SHALLOW)
    subscription = node.create_subscription(
        Imu, "gaps", lambda _msg: None, SHALLOW, callback_group=TakenByIntake(), raw=True
    )
    received: list[bytes] = []
    missed: list[int] = []
    hold = threading.Event()

    def handle(data: bytes) -> None:
        received.append(data)
        if len(received) == 1:
            hold.wait(timeout=20.0)  # the reader's history fills meanwhile

    intake = StreamIntake(node, [IntakeStream(subscription, one_by_one(handle), missed.append)],
                          name="test-intake")  # fmt: skip
    intake.start()
    try:
        assert wait_for(lambda: publisher.get_subscription_count() > 0)
        publisher.publish(Imu())
        assert wait_for(lambda: len(received) == 1)
        for _ in range(50):  # while the first is held: 45 of these can never be delivered
            publisher.publish(Imu())
        time.sleep(0.5)  # delivered into the reader's history of 5
        hold.set()
        assert wait_for(lambda: len(received) == 6)
        time.sleep(0.2)
        assert sum(missed) == 45
        publisher.publish(Imu())  # lossless again: no new gap
        assert wait_for(lambda: len(received) == 7)
        assert sum(missed) == 45
    finally:
        hold.set()
        intake.stop()
        node.destroy_node()


def ticks(executor: Any, ticker: Ticker, count: int) -> list[float]:
    """Run a task that awaits ``count`` ticks; the times it resumed (filled as it runs)."""
    resumed: list[float] = []

    async def run() -> None:
        for _ in range(count):
            await ticker.tick()
            resumed.append(time.monotonic())

    executor.create_task(run)
    return resumed


def test_the_tick_stops_while_nobody_waits(ros_context: Any, spinning_executor: Any) -> None:
    from rclpy.node import Node

    node = Node("ticks", context=ros_context)
    ticker = Ticker(node, ReentrantCallbackGroup(), period=0.05)
    spinning_executor.add(node)
    try:
        assert wait_for(ticker.timer.is_canceled)  # idle: no executor rounds
        resumed = ticks(spinning_executor.executor, ticker, 3)
        assert wait_for(lambda: len(resumed) == 3)  # the timer runs again for a waiter
        assert wait_for(ticker.timer.is_canceled)
    finally:
        node.destroy_node()


def test_wake_resumes_the_waiters_before_their_tick(
    ros_context: Any, spinning_executor: Any
) -> None:
    from rclpy.node import Node

    node = Node("wakes", context=ros_context)
    ticker = Ticker(node, ReentrantCallbackGroup(), period=600.0)  # never within the test
    spinning_executor.add(node)
    try:
        resumed = ticks(spinning_executor.executor, ticker, 2)
        for count in (1, 2):
            assert wait_for(lambda: len(ticker._waiters) == 1)
            spinning_executor.executor.create_task(ticker.wake)  # e.g. the move's answer
            assert wait_for(lambda count=count: len(resumed) == count)  # type: ignore[misc]
    finally:
        node.destroy_node()


def test_a_tick_within_resumes_when_due_not_a_period_later(
    ros_context: Any, spinning_executor: Any
) -> None:
    """A dwell's end is due at a known time: tick(within) resumes then (a one-shot alarm) even
    though the period is far longer, and the alarm does not ring again."""
    from rclpy.node import Node

    node = Node("alarms", context=ros_context)
    ticker = Ticker(node, ReentrantCallbackGroup(), period=600.0)  # never within the test
    spinning_executor.add(node)
    resumed: list[float] = []

    async def run() -> None:
        for _ in range(2):
            await ticker.tick(within=0.05)
            resumed.append(time.monotonic())

    try:
        spinning_executor.executor.create_task(run)
        assert wait_for(lambda: len(resumed) == 2)
        assert wait_for(ticker.alarm.is_canceled)  # one-shot: nobody waits, nothing rings
    finally:
        node.destroy_node()
