"""The sequence's turntable (`turntable/rotate` and `turntable/stop` clients) and its pace (a
10 Hz tick), for ROS.

Both are awaited from the sequence coroutine on the node's executor: nothing blocks a thread. A
move that must end early (a cancel, ``max_fix_time``) calls `turntable/stop` (std_srvs/Trigger,
the stage's stop command) at once instead of waiting for the move to finish.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable

from nfs_interfaces.srv import Rotate
from rclpy.callback_groups import CallbackGroup
from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.task import Future
from std_srvs.srv import Trigger

from nfs_ros.errors import FixAbortedError
from nfs_ros.nodes.convert import stamp_from_ns

# s, how often the sequence looks at its state. Each tick is a round of the node's executor (its
# wait set rebuilt over some 40 entities, ~1 ms of Python): 20 Hz cost 2-3 % of a core. A move's
# answer wakes the sequence at once (Ticker.wake), and a dwell's end is due at a time the sequence
# knows (Ticker.tick(within)), so only cancels and the guards wait for a tick.
TICK_PERIOD = 0.1
MIN_WITHIN = 0.005  # s, the shortest alarm: below it the executor's round is the resolution
ANSWER_MARGIN = 2.0  # s beyond the move's own timeout before a silent turntable is given up
STOP_TIMEOUT = 2.0  # s to wait for `turntable/stop` to answer


class Ticker:
    """``await ticker.tick()`` resumes at the next period of a timer of the node, at
    :meth:`wake`, or ``within`` s if that is sooner (a one-shot alarm: a dwell ends at a time
    the sequence can tell, not up to a period later). The timer stops while nobody waits (an
    idle node costs no executor rounds)."""

    def __init__(self, node: Node, group: CallbackGroup, period: float = TICK_PERIOD) -> None:
        self._lock = threading.Lock()
        self._waiters: list[Future] = []
        self.period = period
        self.timer = node.create_timer(period, self._on_tick, callback_group=group)
        self.alarm = node.create_timer(
            period, self._on_alarm, callback_group=group, autostart=False
        )

    async def tick(self, within: float | None = None) -> None:
        future = Future()
        with self._lock:
            self._waiters.append(future)
            with contextlib.suppress(InvalidHandle):  # destroyed: the node is going away
                if self.timer.is_canceled():
                    self.timer.reset()
                if within is not None and within < self.period:
                    self._arm(max(within, MIN_WITHIN))
        await future

    def _arm(self, delay: float) -> None:
        """The alarm rings ``delay`` s from now, unless it already rings sooner (under _lock)."""
        if not self.alarm.is_canceled():
            left = self.alarm.time_until_next_call()
            if left is not None and left <= delay * 1e9:
                return
        self.alarm.timer_period_ns = int(delay * 1e9)
        self.alarm.reset()

    def _on_alarm(self) -> None:
        with self._lock, contextlib.suppress(InvalidHandle):
            self.alarm.cancel()  # one-shot
        self._resume(self._take_waiters())

    def wake(self) -> None:
        """Resume the waiters now (something they wait for happened). Call it from a callback
        of the node's executor (its next round resumes them)."""
        self._resume(self._take_waiters())

    def _on_tick(self) -> None:
        waiters = self._take_waiters()
        if not waiters:  # a whole period without a waiter: idle until the next tick()
            with self._lock, contextlib.suppress(InvalidHandle):
                if not self._waiters:
                    self.timer.cancel()
        self._resume(waiters)

    def _take_waiters(self) -> list[Future]:
        with self._lock:
            waiters, self._waiters = self._waiters, []
        return waiters

    @staticmethod
    def _resume(waiters: list[Future]) -> None:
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
        self._stop = node.create_client(Trigger, "turntable/stop", callback_group=group)
        self._ticker = ticker
        self._angle = angle

    def destroy(self) -> None:
        self._node.destroy_client(self._client)

    def available(self) -> bool:
        return bool(self._client.service_is_ready())

    def angle(self) -> float | None:
        return self._angle()

    async def rotate_to(
        self,
        angle: float,
        timeout: float,
        abort: Callable[[], str] | None = None,
        hold_until: float | None = None,
    ) -> float:
        request = Rotate.Request(angle=angle, relative=False, timeout=timeout)
        if hold_until is not None:
            request.hold_until = stamp_from_ns(round(hold_until * 1e9))
        future = self._client.call_async(request)
        future.add_done_callback(lambda _answer: self._ticker.wake())
        limit = timeout + ANSWER_MARGIN
        deadline = time.monotonic() + limit
        while not future.done():
            reason = abort() if abort is not None else ""
            if reason:
                future.cancel()  # its answer ("stopped on request") is not waited for
                stopped = await self.stop()
                raise FixAbortedError(f"{reason} during a move: {stopped}")
            if time.monotonic() > deadline:
                future.cancel()
                raise FixAbortedError(
                    f"turntable/rotate to {math.degrees(angle):.3f} deg did not answer within "
                    f"{limit:.1f} s"
                )
            await self._ticker.tick()
        response = future.result()
        reason = abort() if abort is not None else ""
        if reason:  # the move ended as the abort came: the run ends all the same
            raise FixAbortedError(reason)
        if response is None or not response.success:
            why = response.message if response is not None else "no response"
            raise FixAbortedError(
                f"turntable failed to reach {math.degrees(angle):.3f} deg: {why}"
            )
        return float(response.angle)

    def hold_in_place(self, angle: float, hold_until: float) -> None:
        request = Rotate.Request(angle=angle, relative=False, timeout=0.0)
        request.hold_until = stamp_from_ns(round(hold_until * 1e9))
        self._client.call_async(request)  # the client keeps it until its answer comes

    async def stop(self) -> str:
        """Stop the stage now (`turntable/stop`); what happened, for the failure message."""
        if not self._stop.service_is_ready():
            return "turntable/stop not available, the move runs to its end"
        future = self._stop.call_async(Trigger.Request())
        future.add_done_callback(lambda _answer: self._ticker.wake())
        deadline = time.monotonic() + STOP_TIMEOUT
        while not future.done():
            if time.monotonic() > deadline:
                future.cancel()
                return f"turntable/stop did not answer within {STOP_TIMEOUT:g} s"
            await self._ticker.tick()
        response = future.result()
        if response is None or not response.success:
            return f"turntable/stop failed: {response.message if response else 'no response'}"
        return f"turntable stopped ({response.message})"
