"""The sequence's turntable (a `turntable/rotate` client) and its pace (a 20 Hz tick), for ROS.

Both are awaited from the sequence coroutine on the node's executor: nothing blocks a thread.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from nfs_interfaces.srv import Rotate
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.task import Future

from nfs_ros.errors import FixAbortedError

TICK_PERIOD = 0.05  # s, how often the sequence looks at its state
ANSWER_MARGIN = 2.0  # s beyond the move's own timeout before a silent turntable is given up


class Ticker:
    """``await ticker.tick()`` resumes at the next period of a timer of the node."""

    def __init__(self, node: Node, group: CallbackGroup, period: float = TICK_PERIOD) -> None:
        self._lock = threading.Lock()
        self._waiters: list[Future] = []
        self.timer = node.create_timer(period, self._on_tick, callback_group=group)

    async def tick(self) -> None:
        future = Future()
        with self._lock:
            self._waiters.append(future)
        await future

    def _on_tick(self) -> None:
        with self._lock:
            waiters, self._waiters = self._waiters, []
        for future in waiters:
            if not future.done():
                future.set_result(None)


class RotateClient:
    """TurntablePort over the turntable node's `turntable/rotate` service."""

    def __init__(
        self,
        node: Node,
        group: CallbackGroup,
        ticker: Ticker,
        angle: Callable[[], float | None],
    ) -> None:
        self._node = node
        self._client = node.create_client(Rotate, "turntable/rotate", callback_group=group)
        self._ticker = ticker
        self._angle = angle

    def destroy(self) -> None:
        self._node.destroy_client(self._client)

    def available(self) -> bool:
        return bool(self._client.service_is_ready())

    def angle(self) -> float | None:
        return self._angle()

    async def rotate_to(self, angle: float, timeout: float) -> float:
        future = self._client.call_async(
            Rotate.Request(angle=angle, relative=False, timeout=timeout)
        )
        limit = timeout + ANSWER_MARGIN
        deadline = time.monotonic() + limit
        while not future.done():
            if time.monotonic() > deadline:
                future.cancel()
                raise FixAbortedError(
                    f"turntable/rotate to {math.degrees(angle):.3f} deg did not answer within "
                    f"{limit:.1f} s"
                )
            await self._ticker.tick()
        response = future.result()
        if response is None or not response.success:
            why = response.message if response is not None else "no response"
            raise FixAbortedError(
                f"turntable failed to reach {math.degrees(angle):.3f} deg: {why}"
            )
        return float(response.angle)
