"""Lossless high-rate intake: drain subscriptions in batches on a thread of their own.

An rclpy executor takes one message per subscription per wait-set round and rebuilds the wait
set every round; at 1 kHz that round, not our work, costs most of a core. StreamIntake keeps
one small wait set over its subscriptions and, each time it wakes, takes every message queued
(raw CDR bytes) and hands them to the handler as one batch. It uses the same rclpy primitives as
rclpy's own ``wait_for_message`` (``_rclpy.WaitSet``); the subscriptions are in a callback group
no executor runs (streams.TakenByIntake), so nothing else takes their messages.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from dataclasses import dataclass

from rclpy.guard_condition import GuardCondition
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.subscription import Subscription

WAIT_TIMEOUT_NS = 100_000_000  # wake at least every 100 ms to notice a stop request
# After a drain, let messages gather this long: one wake-up per ~20 gyro samples instead of per
# DDS delivery (half the wake-ups, decodes and segmenter calls of 10 ms; the sequence looks at
# the data every 100 ms anyway). The subscriptions' deep history (STREAM_QOS, 2 s at 1 kHz)
# holds them meanwhile.
GATHER_PERIOD = 0.02  # s
MAX_BATCH = 5000  # messages taken from one subscription before the others get their turn


def _ignore(_missing: int) -> None:
    pass


@dataclass(frozen=True)
class IntakeStream:
    """A raw subscription and the handler that takes its messages in batches.

    ``missed`` is told how many messages the publisher sent that never arrived (gaps in the
    DDS publication sequence numbers: lost between its writer and this reader, e.g. a history
    overflowed while this process was starved). One publisher per topic is assumed: numbers
    that go back (a restarted publisher) start the count anew.
    """

    subscription: Subscription
    handler: Callable[[list[bytes]], None]
    missed: Callable[[int], None] = _ignore


class StreamIntake:
    """Drains raw subscriptions of ``node`` in a background thread (see the module docstring)."""

    def __init__(self, node: Node, streams: Sequence[IntakeStream], name: str) -> None:
        for stream in streams:
            if not stream.subscription.raw:
                raise ValueError(f"{stream.subscription.topic_name}: intake needs raw=True")
        self._node = node
        self._streams = list(streams)
        self._stop = threading.Event()
        self._wake = GuardCondition(None, None, context=node.context)
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._last_sequence = [0] * len(self._streams)  # publication sequence numbers

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread (idempotent); messages still queued stay in the subscriptions."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake.trigger()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=timeout)
        self._wake.destroy()

    def _loop(self) -> None:
        context = self._node.context
        wait_set = _rclpy.WaitSet(len(self._streams), 1, 0, 0, 0, 0, context.handle)
        while not self._stop.is_set() and context.ok():
            with ExitStack() as held:  # keep the handles alive while waiting on them
                for stream in self._streams:
                    held.enter_context(stream.subscription.handle)
                held.enter_context(self._wake.handle)
                wait_set.clear_entities()
                for stream in self._streams:
                    wait_set.add_subscription(stream.subscription.handle)
                wait_set.add_guard_condition(self._wake.handle)
                wait_set.wait(WAIT_TIMEOUT_NS)
                if self._stop.is_set():
                    return
                ready = wait_set.get_ready_entities("subscription")
                for index, stream in enumerate(self._streams):
                    if stream.subscription.handle.pointer in ready:
                        self._drain(index, stream)
            self._stop.wait(GATHER_PERIOD)

    def _drain(self, index: int, stream: IntakeStream) -> None:
        handle = stream.subscription.handle
        batch: list[bytes] = []
        last = self._last_sequence[index]
        missing = 0
        while len(batch) < MAX_BATCH:
            taken = handle.take_message(stream.subscription.msg_type, True)
            if taken is None:
                break
            batch.append(taken[0])
            sequence = taken[1].get("publication_sequence_number") or 0
            if sequence > last + 1 and last:
                missing += sequence - last - 1
            last = sequence
        self._last_sequence[index] = last
        if missing:
            stream.missed(missing)
        if not batch:
            return
        try:
            stream.handler(batch)
        except Exception as exc:  # a handler bug must not end the intake of every stream
            self._node.get_logger().error(
                f"{stream.subscription.topic_name}: dropped a batch of {len(batch)}: {exc!r}"
            )
