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
    # 100 Hz: the counter's cycle (128 frames) is 1.28 s, more than a loaded test process starves
    # the simulated device's thread (frames written 0.5 s late: beyond 250 Hz's cycle, a drop
    # then cannot be told from 129 frames lost; no real device writes late)
    driver = _driver(ros_context, rig.gyro.path, data_rate_hz=100)
    probe = Node("probe", context=ros_context)
    rates = Collector(probe, Imu, "gyro/rate")
    spinning_executor.add(driver, probe)
    try:
        assert driver.start()

        # Counted in samples published: the subscriber may lag the driver by a second under
        # load (then the dropped frame comes long after the received count), never lead it.
        def published() -> int:
            return int(str(driver.diagnostic_values()["samples_published"]))

        # past the clock's acquisition (2 s), then 100 evenly spaced samples
        assert wait_until(lambda: driver.diagnostic_values()["clock_locked"] is True)
        locked_at = published()
        assert wait_until(lambda: published() >= locked_at + 100)
        gaps_before = int(str(driver.diagnostic_values()["stamp_gaps"]))
        rig.gyro.drop_frames(1)  # the device's next frame (after the pty's ~100 queued)
        dropped_at = published()
        assert rates.wait_for(lambda m: len(m) >= dropped_at + 150)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in rates.messages]
        steps = [b - a for a, b in itertools.pairwise(stamps[locked_at:])]
        period = sorted(steps)[len(steps) // 2]
        assert period == pytest.approx(1e7, rel=1e-3)  # the configured 100 Hz
        # every spacing a whole number of periods to the µs (arrivals jitter by ms): a sample
        # lost anywhere (the dropped frame; under load also one lost after the driver) is a gap.
        # The clock may slew its phase by up to 100 ppm of the elapsed time (sample_clock.py), so a
        # gap of n periods may differ from n medians by that much besides the 2 µs; it never
        # steps after its acquisition.
        for step in steps:
            assert step == pytest.approx(round(step / period) * period, abs=2_000 + 1e-4 * step)
        assert any(round(step / period) >= 2 for step in steps)
        # the driver saw exactly the one dropped frame in the device's counter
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
    ros_context: Any, spinning_executor: Any, tmp_path: Path
) -> None:
    """After port_wait_timeout of retries (ERROR diagnostics meanwhile) configure fails."""
    driver = _driver(
        ros_context, str(tmp_path / "no_such_port"), port_wait_timeout=0.6, reconnect_max=0.1
    )
    probe = Node("probe", context=ros_context)
    diags = Collector(probe, DiagnosticArray, "/diagnostics", sensor_qos=False)
    spinning_executor.add(driver, probe)
    try:
        assert driver.trigger_configure() == TransitionCallbackReturn.FAILURE
        assert driver.transport is None
        assert wait_until(lambda: any("configure failed" in m for _, m, _ in _errors(diags)))
        messages = [m for _, m, _ in _errors(diags)]
        assert any(m.startswith("waiting for") and "no_such_port" in m for m in messages)
        assert "port_wait_timeout 0.6 s" in messages[-1]
    finally:
        driver.destroy_node()
        probe.destroy_node()


def test_configure_waits_for_a_port_that_appears_late(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    """The udev race at boot: the port appears while configure retries; then it streams."""
    import threading

    rig.gyro.vanish()
    driver = _driver(ros_context, rig.gyro.path, data_rate_hz=250, reconnect_max=0.2)
    probe = Node("probe", context=ros_context)
    diags = Collector(probe, DiagnosticArray, "/diagnostics", sensor_qos=False)
    rates = Collector(probe, Imu, "gyro/rate")
    spinning_executor.add(driver, probe)
    results: list[Any] = []
    configuring = threading.Thread(target=lambda: results.append(driver.trigger_configure()))
    try:
        configuring.start()
        assert wait_until(lambda: any(m.startswith("waiting for") for _, m, _ in _errors(diags)))
        assert results == []  # still waiting
        rig.gyro.restore()
        configuring.join(timeout=20.0)
        assert results == [TransitionCallbackReturn.SUCCESS]
        assert driver.trigger_activate() == TransitionCallbackReturn.SUCCESS
        assert rates.wait_for(lambda m: len(m) >= 50)
        name = driver.get_fully_qualified_name()
        assert any(st.name.startswith(f"{name}: ") for a in diags.messages for st in a.status)
    finally:
        configuring.join(timeout=5.0)
        driver.destroy_node()
        probe.destroy_node()


def test_parameters_read_on_configure_refuse_a_change_with_the_reason(
    ros_context: Any, spinning_executor: Any
) -> None:
    """What `ros2 param set` does (the SetParameters service): an enumerated value outside
    its set is refused at once; while configured every driver parameter is refused, since
    configure is the only place it is read."""
    from rclpy.parameter_client import AsyncParameterClient

    driver = _driver(ros_context, "loop://", configure_device=False)
    probe = Node("probe", context=ros_context)
    spinning_executor.add(driver, probe)
    client = AsyncParameterClient(probe, "gyro_driver")
    assert client.wait_for_services(timeout_sec=10.0)

    def set_one(name: str, value: Any) -> Any:
        future = client.set_parameters([Parameter(name, value=value)])
        assert wait_until(future.done)
        return future.result().results[0]

    try:
        bad = set_one("data_rate_hz", 999)
        assert not bad.successful and "not one of" in bad.reason and "1000" in bad.reason
        assert not set_one("rotation_units", "GRAD").successful
        assert set_one("data_rate_hz", 250).successful  # unconfigured: taken at configure
        port = set_one("port", "/dev/ttyUSB7")
        assert not port.successful and port.reason
        assert driver.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert driver.config is not None and driver.config.output.data_rate_hz == 250
        late = set_one("data_rate_hz", 500)
        assert not late.successful and "read on configure" in late.reason
        assert driver.get_parameter("data_rate_hz").value == 250
        assert driver.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert set_one("data_rate_hz", 500).successful
    finally:
        driver.destroy_node()
        probe.destroy_node()


def _errors(diags: Collector) -> list[tuple[int, str, dict[str, str]]]:
    return [d for d in diagnostic_levels(diags, "gyro_driver") if d[0] == 2]


def test_bad_parameter_fails_configure(ros_context: Any, rig: SimRig) -> None:
    driver = _driver(ros_context, rig.gyro.path, data_rate_hz=999)
    try:
        assert driver.trigger_configure() == TransitionCallbackReturn.FAILURE
    finally:
        driver.destroy_node()
