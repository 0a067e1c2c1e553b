"""A request that reaches the orchestrator before it is active: it waits while the node is on
its way to active (autostart, or a lifecycle manager's transitions), and is refused otherwise."""

from __future__ import annotations

import time
from typing import Any

import pytest
from system_harness import wait_future

pytestmark = pytest.mark.system


def _orchestrator(
    ros_context: Any, spinning_executor: Any, autostart: bool, startup_wait: float
) -> tuple[Any, Any]:
    from nfs_interfaces.srv import FindNorth
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from nfs_ros.nodes.orchestrator import Orchestrator

    overrides = {"autostart": autostart, "record": False, "startup_wait": startup_wait}
    orchestrator = Orchestrator(
        namespace="starting",
        context=ros_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    client_node = Node("start_client", namespace="starting", context=ros_context)
    spinning_executor.add(orchestrator, client_node)
    assert orchestrator.trigger_configure().name == "SUCCESS"
    client = client_node.create_client(FindNorth, "find_north")
    assert client.wait_for_service(timeout_sec=10.0)
    return orchestrator, client


def test_a_request_between_configure_and_activate_waits_for_activate(
    ros_context: Any, spinning_executor: Any
) -> None:
    from nfs_interfaces.srv import FindNorth

    orchestrator, client = _orchestrator(
        ros_context, spinning_executor, autostart=True, startup_wait=3.0
    )
    future = client.call_async(FindNorth.Request())
    time.sleep(1.0)
    assert not future.done(), future.result().message  # not refused "not active"
    assert orchestrator.trigger_activate().name == "SUCCESS"
    answer = wait_future(future, 30.0)
    # active now, it goes on to wait for the device streams (there are none here)
    assert not answer.success and "never received" in answer.message, answer.message
    orchestrator.destroy_node()


def test_without_autostart_an_inactive_orchestrator_refuses_at_once(
    ros_context: Any, spinning_executor: Any
) -> None:
    from nfs_interfaces.srv import FindNorth

    orchestrator, client = _orchestrator(
        ros_context, spinning_executor, autostart=False, startup_wait=30.0
    )
    started = time.monotonic()
    answer = wait_future(client.call_async(FindNorth.Request()), 30.0)
    assert not answer.success
    assert answer.message.startswith("not active (lifecycle state inactive)"), answer.message
    assert time.monotonic() - started < 15.0  # refused, not left waiting out startup_wait
    orchestrator.destroy_node()
