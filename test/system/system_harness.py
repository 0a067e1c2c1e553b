"""Whole-system test helpers: the simulated rig's and the orchestrator's settings, the harness,
bounded waits (a unique module name: import it directly, as test/drivers/driver_harness.py)."""

from __future__ import annotations

import time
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
