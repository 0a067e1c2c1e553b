"""Shared pytest fixtures: each ROS test gets its own rclpy Context on its own DDS domain.

rclpy is imported inside the fixtures so that the pure layers' tests run without ROS.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A ROS_DOMAIN_ID no other test process on this machine holds (domain_coordinator)."""
    import domain_coordinator

    with domain_coordinator.domain_id() as domain_id:
        yield int(domain_id)


@pytest.fixture
def ros_context(ros_domain_id: int) -> Iterator[Context]:
    """A private, initialised rclpy Context on the test's own domain; shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


class SpinningExecutor:
    """A MultiThreadedExecutor spun in a background thread, for in-process node tests."""

    def __init__(self, context: Context) -> None:
        from rclpy.executors import MultiThreadedExecutor

        self.executor: Executor = MultiThreadedExecutor(num_threads=4, context=context)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        with contextlib.suppress(ExternalShutdownException):
            self.executor.spin()

    def add(self, *nodes: Any) -> None:
        for node in nodes:
            self.executor.add_node(node)

    def shutdown(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=5.0)


@pytest.fixture
def spinning_executor(ros_context: Context) -> Iterator[SpinningExecutor]:
    """An executor already spinning in a thread; add nodes with ``.add(node)``."""
    spinner = SpinningExecutor(ros_context)
    try:
        yield spinner
    finally:
        spinner.shutdown()
