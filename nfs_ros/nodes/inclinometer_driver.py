"""inclinometer_driver: Jewell DMH inclinometer -> ``inclinometer/tilt`` (sensor_msgs/Imu).

Configure opens the port and sets the automatic output code (command 0x0C); activate publishes.
Each angle report's x/y axis elevations become REP-103 roll and pitch (platform frame). The DMH
angle report carries no counter, so reports are stamped on a clock of the output rate anchored to
the arrival times, the index inferred from the elapsed time (nfs_ros/protocols/sample_clock.py):
evenly spaced, a missing report leaves a gap while the latency varies by less than half a period.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu

from nfs_ros.errors import ConfigError, ProtocolError
from nfs_ros.nodes.convert import imu_from_tilt
from nfs_ros.nodes.serial_driver import SerialDriverNode, finite, run_node
from nfs_ros.params.specs import INCLINOMETER_DRIVER_PARAMS
from nfs_ros.protocols import jewell
from nfs_ros.protocols.sample_clock import (
    NO_STAMP,
    SampleClock,
    SampleClockConfig,
    WallClockMap,
    clock_values,
)
from nfs_ros.transport.serial_port import SerialTransport

#: After setting the output code, how long reports wait for the device's acknowledgement before
#: the output is taken as configured anyway, s.
CONFIG_ACK_WAIT_S = 2.0
PROTOCOLS = ("jewell_dmh",)


@dataclass(frozen=True, slots=True)
class InclinometerDriverConfig:
    """The inclinometer driver's parameters, read once on configure."""

    frame_id: str
    address: int
    output_code: int
    rate_hz: float
    tilt_variance: float  # rad², per reading, roll and pitch


class InclinometerDriver(SerialDriverNode):
    """The inclinometer driver node."""

    device_name = "Jewell DMH inclinometer"
    stream_type = Imu
    stream_topic = "inclinometer/tilt"

    def __init__(
        self,
        node_name: str = "inclinometer_driver",
        *,
        parameter_overrides: Sequence[Parameter] | None = None,
        **kwargs: Any,
    ) -> None:
        """Declare the parameters (nothing is opened until configure)."""
        super().__init__(
            node_name,
            INCLINOMETER_DRIVER_PARAMS,
            parameter_overrides=parameter_overrides,
            **kwargs,
        )
        self.config: InclinometerDriverConfig | None = None
        self._decoder = jewell.JewellDecoder()
        self._lock = threading.Lock()
        self.bad_reports = 0
        self.stale_reports = 0
        self._ack_deadline: float | None = None
        self._sample_clock: SampleClock | None = None
        self._wall = WallClockMap()

    def read_config(self) -> None:
        self.choice("protocol", PROTOCOLS)
        code = int(self.param("output_code"))
        if code not in jewell.DATA_MODE_RATES_HZ or code == 0:
            raise ConfigError(f"output_code={code} not an automatic output code")
        noise = math.radians(finite("noise_deg", self.param("noise_deg")))
        self.config = InclinometerDriverConfig(
            frame_id=str(self.param("frame_id")),
            address=int(self.param("address")),
            output_code=code,
            rate_hz=jewell.DATA_MODE_RATES_HZ[code],
            tilt_variance=noise * noise,
        )
        # windows of 20 reports at least: the earliest of them anchors the phase. A 2-s
        # acquisition holds only ~10 reports at 5 Hz: its earliest may be late by tens of ms on
        # a loaded host, so errors up to a quarter period (at most 50 ms) are slewed, and ten
        # times faster than the gyro's (1000 ppm: 0.2 ms a report at 5 Hz, 10 ms in 10 s)
        rate = self.config.rate_hz
        self._sample_clock = SampleClock(
            SampleClockConfig(
                rate_hz=rate,
                window_s=max(4.0, 20.0 / rate),
                max_slew_ppm=1000.0,
                reanchor_s=min(0.05, 0.25 / rate),
            )
        )

    def expected_rate_hz(self) -> float:
        return self.config.rate_hz if self.config else 0.0

    def silence_timeout(self) -> float:
        return max(1.0, 5.0 / self.expected_rate_hz()) if self.config else 2.0

    def configure_device(self, transport: SerialTransport) -> None:
        with self._lock:
            if self._sample_clock is not None:
                self._sample_clock.reset()
            self._ack_deadline = time.monotonic() + CONFIG_ACK_WAIT_S
        if self.config is not None:
            transport.write(
                jewell.encode_message(
                    self.config.address,
                    jewell.CMD_SET_DATA_MODE,
                    bytes((self.config.output_code,)),
                )
            )

    def on_bytes(self, data: bytes, t_monotonic: float) -> None:
        cfg, clock = self.config, self._sample_clock
        if cfg is None or clock is None:
            return
        with self._lock:
            messages = self._configured(self._decoder.feed(data), t_monotonic, cfg.address)
            reports = [
                m
                for m in messages
                if isinstance(m, jewell.AngleReport) and m.address == cfg.address
            ]
            if not reports:
                return
            mono = clock.stamp(len(reports), round(t_monotonic * 1e9))
            before = time.monotonic_ns()
            self._wall.observe(before, self.get_clock().now().nanoseconds, time.monotonic_ns())
            stamps = self._wall.to_wall(mono)
        published = 0
        for msg, stamp in zip(reports, stamps, strict=True):
            try:
                roll, pitch = jewell.tilt_from_axis_angles(msg.x_deg, msg.y_deg)
            except ProtocolError as exc:
                self.bad_reports += 1
                self.get_logger().warning(f"dropped report: {exc}", throttle_duration_sec=5.0)
                continue
            if self.active and self._pub is not None and stamp != NO_STAMP:
                tilt = imu_from_tilt(
                    roll, pitch, cfg.tilt_variance, cfg.tilt_variance, stamp, cfg.frame_id
                )
                try:
                    self._pub.publish(tilt)
                except self.PUBLISH_ERRORS as exc:
                    self.publish_failed(exc)
                    break
                published += 1
        self.count_published(published)

    def _configured(
        self, messages: list[jewell.AngleReport | jewell.Message], t: float, address: int
    ) -> list[jewell.AngleReport | jewell.Message]:
        """``messages`` after the device acknowledged its output code (call under the lock).

        Reports before the acknowledgement are stale: sent at the old rate and schedule (queued
        in the tty while the driver opened); they are counted, not published, and the sample
        clock anchors on the configured output only.
        """
        if self._ack_deadline is None or self._sample_clock is None:
            return messages
        ack = next(
            (
                i
                for i, m in enumerate(messages)
                if isinstance(m, jewell.Message)
                and m.address == address
                and m.command == jewell.CMD_SET_DATA_MODE | 0x80
            ),
            None,
        )
        if ack is None and t < self._ack_deadline:
            self.stale_reports += sum(isinstance(m, jewell.AngleReport) for m in messages)
            return []
        if ack is not None:
            self.stale_reports += sum(isinstance(m, jewell.AngleReport) for m in messages[:ack])
        self._ack_deadline = None
        self._sample_clock.reset()
        return messages[ack + 1 :] if ack is not None else messages

    def diagnostic_values(self) -> dict[str, object]:
        d = self._decoder
        return {
            "messages": d.frames,
            "samples_published": self.samples,
            "checksum_errors": d.checksum_errors,
            "discarded_bytes": d.discarded_bytes,
            "bad_reports": self.bad_reports,
            "stale_reports": self.stale_reports,
            **clock_values(self._sample_clock, self._wall),
        }


def main(args: Sequence[str] | None = None) -> int:
    """Entry point ``inclinometer_driver``."""
    return run_node(InclinometerDriver, args)


if __name__ == "__main__":
    raise SystemExit(main())
