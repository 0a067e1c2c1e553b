"""Whole-system fixtures: the simulated rig, every node, a client, on a private domain."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

# Fast physics and short dwells keep a whole fix to a few seconds; the 250 Hz gyro keeps the
# simulated device's CPU low on a 2-core CI machine.
SIM = {
    "sim.azimuth_deg": 123.4,
    "sim.latitude_deg": 40.0,
    "sim.seed": 11,
    "sim.turntable.max_rate_deg_per_s": 360.0,
    "sim.turntable.acceleration_deg_per_s2": 1440.0,
    "sim.turntable.settle_time": 0.05,
}
ORCHESTRATOR = {
    "dwell_time": 2.0,
    "settle_time": 0.3,
    "scheme": "four_position",
    "stream_timeout": 2.0,  # the default: this loaded 2-core machine stalls streams for 1.6 s
    "rotate_timeout": 5.0,
}


@dataclass
class Harness:
    """A running system plus a client node that records what the orchestrator publishes."""

    system: Any
    client: Any
    bag_dir: Path
    headings: list[Any] = field(default_factory=list)
    statuses: list[Any] = field(default_factory=list)

    def call_find_north(self, timeout: float = 60.0, **fields: Any) -> Any:
        from nfs_interfaces.srv import FindNorth

        service = self.client.create_client(FindNorth, "find_north")
        assert service.wait_for_service(timeout_sec=10.0)
        future = service.call_async(FindNorth.Request(**fields))
        return wait_future(future, timeout)

    @property
    def truth_deg(self) -> float:
        return float(self.system.truth_azimuth_deg)

    def turntable_angle(self) -> float:
        return float(self.system.rig.world.turntable_state()[0])


def wait_future(future: Any, timeout: float) -> Any:
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > deadline:
            pytest.fail(f"no answer within {timeout} s")
        time.sleep(0.02)
    return future.result()


def wait_until(predicate: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.02)


def angle_error_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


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
