"""Whole-system fixtures: the simulated rig, every node, a client, on a private domain."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from system_harness import ORCHESTRATOR, SIM, Harness, wait_until


@pytest.fixture
def harness(ros_context: Any, tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Harness]:
    from nfs_interfaces.msg import NorthFinderStatus, NorthFix
    from rclpy.node import Node

    from nfs_ros.nodes.qos import LATCHED_QOS
    from nfs_ros.nodes.system import NorthFinderSystem, SystemOptions

    marker = request.node.get_closest_marker("orchestrator")
    orchestrator = dict(ORCHESTRATOR, bag_dir=str(tmp_path / "bags"))
    if marker is not None:
        orchestrator.update(marker.kwargs)
    overrides: dict[str, dict[str, Any]] = {
        "orchestrator": orchestrator,
        "sim": SIM,
        "gyro_driver": {"data_rate_hz": 250, "arw_deg_per_sqrt_h": 0.012},
    }
    system = NorthFinderSystem(SystemOptions(sim=True, overrides=overrides), context=ros_context)
    client = Node("test_client", namespace="nfs", context=ros_context)
    harness = Harness(system=system, client=client, bag_dir=tmp_path / "bags")
    client.create_subscription(NorthFix, "heading", harness.headings.append, LATCHED_QOS)
    client.create_subscription(NorthFinderStatus, "status", harness.statuses.append, 50)
    system.start()
    assert system._executor is not None
    system._executor.add_node(client)
    assert system.orchestrator is not None
    streams = system.orchestrator.streams.all_stats
    wait_until(
        lambda: all(not math.isinf(s.silent_for(time.monotonic())) for s in streams.values()),
        10.0,
        "every device stream",
    )
    try:
        yield harness
    finally:
        system.stop()
        client.destroy_node()
