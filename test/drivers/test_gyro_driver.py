"""gyro_driver in-process: simulated KVH on a pty -> driver -> subscriber, faults included."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")

import itertools

from diagnostic_msgs.msg import DiagnosticArray
from driver_harness import Collector, diagnostic_levels, wait_until
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from nfs_ros.core.model import sensed_earth_rate
from nfs_ros.nodes.gyro_driver import GyroDriver
from nfs_ros.sim.rig import SimRig
from nfs_ros.sim.world import SimParams


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[SimRig]:
    with SimRig(
        SimParams(azimuth_deg=20.0, latitude_deg=50.0, gyro__grade="ideal"), tmp_path
    ) as r:
        yield r


def _driver(ctx: Any, port: str, **params: Any) -> GyroDriver:
    overrides = [
        Parameter("port", value=port),
        *(Parameter(k, value=v) for k, v in params.items()),
    ]
    return GyroDriver(context=ctx, parameter_overrides=overrides)


def test_driver_publishes_the_earth_rate(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    driver = _driver(ros_context, rig.gyro.path, data_rate_hz=500)
    probe = Node("probe", context=ros_context)
    rates = Collector(probe, Imu, "gyro/rate")
    spinning_executor.add(driver, probe)
    try:
        assert driver.start()
        assert rates.wait_for(lambda m: len(m) >= 400)
        assert rig.gyro.output.data_rate_hz == 500  # the driver configured the device
        msg = rates.messages[-1]
        assert msg.header.frame_id == "nfs_gyro"
        assert msg.orientation_covariance[0] == -1 and msg.linear_acceleration_covariance[0] == -1
        assert msg.angular_velocity_covariance[0] > 0
        want = sensed_earth_rate(math.radians(20), 0.0, math.radians(50), 0.0)
        got = [m.angular_velocity.x for m in rates.messages[-300:]]
        assert sum(got) / len(got) == pytest.approx(want, rel=1e-6)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in rates.messages]
        assert all(b >= a for a, b in itertools.pairwise(stamps))
        assert driver.invalid_frames == 2  # the two frames after the configuration commands
        assert driver._decoder.crc_errors == 0
    finally:
        driver.destroy_node()
        probe.destroy_node()


def test_stamps_are_evenly_spaced_and_a_dropped_frame_leaves_a_gap(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    driver = _driver(ros_context, rig.gyro.path, data_rate_hz=250)
    probe = Node("probe", context=ros_context)
    rates = Collector(probe, Imu, "gyro/rate")
    spinning_executor.add(driver, probe)
    try:
        assert driver.start()
        assert rates.wait_for(lambda m: len(m) >= 750)  # 3 s: past the clock's acquisition
        start = rates.count()
        gaps_before = int(str(driver.diagnostic_values()["stamp_gaps"]))
        rig.gyro.drop_frames(1)
        assert rates.wait_for(lambda m: len(m) >= start + 250)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in rates.messages]
        steps = [b - a for a, b in itertools.pairwise(stamps[start - 200 :])]
        period = sorted(steps)[len(steps) // 2]
        assert period == pytest.approx(4e6, rel=1e-3)  # the configured 250 Hz
        gaps = [s for s in steps if s > 1.5 * period]
        assert len(gaps) == 1 and gaps[0] == pytest.approx(2 * period, abs=2_000)
        singles = [s for s in steps if s <= 1.5 * period]
        assert max(singles) - min(singles) < 2_000  # evenly spaced (arrivals jitter by ms)
        assert driver.diagnostic_values()["stamp_gaps"] == gaps_before + 1
    finally:
        driver.destroy_node()
        probe.destroy_node()


def test_port_vanishing_gives_error_then_streaming_resumes(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    driver = _driver(ros_context, rig.gyro.path, data_rate_hz=250, reconnect_max=0.1)
    probe = Node("probe", context=ros_context)
    rates = Collector(probe, Imu, "gyro/rate")
    diags = Collector(probe, DiagnosticArray, "/diagnostics", sensor_qos=False)
    spinning_executor.add(driver, probe)
    try:
        assert driver.start()
        assert rates.wait_for(lambda m: len(m) >= 100)
        rig.gyro.vanish()
        assert wait_until(
            lambda: any(lvl == 2 for lvl, _, _ in diagnostic_levels(diags, "gyro_driver"))
        )
        errors = [msg for lvl, msg, _ in diagnostic_levels(diags, "gyro_driver") if lvl == 2]
        assert "vanished" in errors[0] or "no data" in errors[0]
        before = rates.count()
        rig.gyro.restore()
        assert rates.wait_for(lambda m: len(m) >= before + 100)
        assert wait_until(lambda: diagnostic_levels(diags, "gyro_driver")[-1][0] == 0)
        values = diagnostic_levels(diags, "gyro_driver")[-1][2]
        assert values["reconnects"] == "1"
    finally:
        driver.destroy_node()
        probe.destroy_node()


def test_configure_fails_with_the_reason_when_the_port_is_missing(
    ros_context: Any, tmp_path: Path
) -> None:
    driver = _driver(ros_context, str(tmp_path / "no_such_port"))
    try:
        assert driver.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert driver.transport is None
    finally:
        driver.destroy_node()


def test_bad_parameter_fails_configure(ros_context: Any, rig: SimRig) -> None:
    driver = _driver(ros_context, rig.gyro.path, data_rate_hz=999)
    try:
        assert driver.trigger_configure() == TransitionCallbackReturn.FAILURE
    finally:
        driver.destroy_node()
