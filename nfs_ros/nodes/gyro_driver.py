"""gyro_driver: KVH DSP-1760 on a serial port -> ``gyro/rate`` (sensor_msgs/Imu), lifecycle node.

Configure opens the port and (with ``configure_device``) sends the ``=config``/``=rotfmt``/
``=rotunits``/``=dr`` commands; activate starts publishing; cleanup closes the port. A reader
thread decodes the stream; the two invalid frames after each configuration command and any frame
with the axis's status bit clear are counted and not published. Sequence gaps are counted as lost
samples. Each sample is stamped with its sample time on the device's clock, reconstructed from
the frame's sequence counter and the data rate and anchored to the arrival times
(nfs_ros/protocols/sample_clock.py, docs/protocols.md "Sample times"): the stamps are evenly
spaced, and a dropped frame leaves a gap instead of shifting the ones after it. One Imu object is
refilled for every sample (no allocation per frame).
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

from nfs_ros.core.units import deg_per_sqrt_h_to_rad_per_sqrt_s
from nfs_ros.errors import ConfigError, ProtocolError
from nfs_ros.nodes.convert import RateMessage
from nfs_ros.nodes.serial_driver import SerialDriverNode, finite, run_node
from nfs_ros.params.specs import GYRO_DRIVER_PARAMS
from nfs_ros.protocols import kvh
from nfs_ros.protocols.sample_clock import (
    NO_STAMP,
    SampleClock,
    SampleClockConfig,
    WallClockMap,
    clock_values,
)
from nfs_ros.transport.serial_port import SerialTransport

PROTOCOLS = ("kvh_dsp1760",)
#: After configuration commands, how long frames wait for the device's invalid-flagged marker
#: frames before the stream is taken as configured anyway, s.
CONFIG_MARKER_WAIT_S = 2.0
#: Invalid-flagged frames after a silence this long are a device that powered up again, s.
RESTART_SILENCE_S = 0.5


@dataclass(frozen=True, slots=True)
class GyroDriverConfig:
    """The gyro driver's parameters, read once on configure."""

    frame_id: str
    output: kvh.KvhOutputConfig
    configure_device: bool
    rate_variance: float  # (rad/s)², per sample


class GyroDriver(SerialDriverNode):
    """The gyro driver node."""

    device_name = "KVH DSP-1760 FOG"
    stream_type = Imu
    stream_topic = "gyro/rate"

    def __init__(
        self,
        node_name: str = "gyro_driver",
        *,
        parameter_overrides: Sequence[Parameter] | None = None,
        **kwargs: Any,
    ) -> None:
        """Declare the parameters (nothing is opened until configure)."""
        super().__init__(
            node_name, GYRO_DRIVER_PARAMS, parameter_overrides=parameter_overrides, **kwargs
        )
        self.config: GyroDriverConfig | None = None
        self._decoder = kvh.KvhDecoder()
        self._lock = threading.Lock()
        self._msg: RateMessage | None = None
        self.invalid_frames = 0
        self.stale_frames = 0
        self._marker_deadline: float | None = None
        self._last_frames_t = 0.0  # monotonic s of the last chunk with frames
        self._sample_clock: SampleClock | None = None
        self._wall = WallClockMap()

    def read_config(self) -> None:
        if self.choice("protocol", PROTOCOLS) != "kvh_dsp1760":
            raise ConfigError("unsupported protocol")
        rate = int(self.param("data_rate_hz"))
        if rate not in kvh.DATA_RATES_HZ:
            raise ConfigError(f"data_rate_hz={rate} not one of {kvh.DATA_RATES_HZ}")
        try:
            output = kvh.KvhOutputConfig(
                rotation_format=kvh.RotationFormat(
                    self.choice("rotation_format", ("RATE", "DELTA"))
                ),
                rotation_units=kvh.RotationUnits(self.choice("rotation_units", ("RAD", "DEG"))),
                data_rate_hz=rate,
                axis=int(self.param("axis")),
                scale_factor=finite("scale_factor", self.param("scale_factor")),
            )
        except ProtocolError as exc:
            raise ConfigError(str(exc)) from exc
        arw = float(
            deg_per_sqrt_h_to_rad_per_sqrt_s(
                finite("arw_deg_per_sqrt_h", self.param("arw_deg_per_sqrt_h"))
            )
        )
        self.config = GyroDriverConfig(
            frame_id=str(self.param("frame_id")),
            output=output,
            configure_device=bool(self.param("configure_device")),
            rate_variance=arw * arw * rate,
        )
        self._sample_clock = SampleClock(
            SampleClockConfig(rate_hz=rate, counter_modulus=kvh.SEQUENCE_MODULUS)
        )

    def expected_rate_hz(self) -> float:
        return float(self.config.output.data_rate_hz) if self.config else 0.0

    def silence_timeout(self) -> float:
        return max(0.5, 5.0 / self.expected_rate_hz()) if self.config else 1.0

    def create_endpoints(self) -> None:
        super().create_endpoints()
        if self.config is not None:
            self._msg = RateMessage(self.config.rate_variance, self.config.frame_id)

    def destroy_endpoints(self) -> None:
        super().destroy_endpoints()
        self._msg = None

    def configure_device(self, transport: SerialTransport) -> None:
        with self._lock:
            self._decoder.reset_sequence()
            if self._sample_clock is not None:
                self._sample_clock.reset()  # the device may have restarted: its counter with it
            configuring = self.config is not None and self.config.configure_device
            self._marker_deadline = (
                time.monotonic() + CONFIG_MARKER_WAIT_S if configuring else None
            )
        if self.config is not None and self.config.configure_device:
            for cmd in kvh.configuration_sequence(self.config.output):
                transport.write(cmd)

    def on_bytes(self, data: bytes, t_monotonic: float) -> None:
        cfg, clock = self.config, self._sample_clock
        if cfg is None or clock is None:
            return
        with self._lock:
            frames = self._configured(self._decoder.feed(data), t_monotonic, cfg.output.axis)
            if not frames:
                return
            # every frame takes its slot (an invalid one leaves a gap in the published stream)
            mono = clock.stamp([f.sequence for f in frames], round(t_monotonic * 1e9))
            before = time.monotonic_ns()
            self._wall.observe(before, self.get_clock().now().nanoseconds, time.monotonic_ns())
            stamps = self._wall.to_wall(mono)
        published = 0
        pub, rate_of = self._pub, cfg.output.rate
        msg = self._msg if self.active and pub is not None else None
        try:
            for frame, stamp in zip(frames, stamps, strict=True):
                rate = rate_of(frame)
                if not math.isfinite(rate):
                    self.invalid_frames += 1
                    continue
                if msg is not None and stamp != NO_STAMP:
                    pub.publish(msg.fill(rate, stamp))
                    published += 1
        except self.PUBLISH_ERRORS as exc:
            self.publish_failed(exc)
        self.count_published(published)

    def _configured(self, frames: list[kvh.KvhFrame], t: float, axis: int) -> list[kvh.KvhFrame]:
        """``frames`` from the configured stream on (call under the lock).

        After the configuration commands the device first sends what it had queued with its old
        settings (another data rate and schedule, maybe other units), then the frames it flags
        invalid after a configuration (or a power-up): frames before those are stale (counted,
        not published), and until the sample clock has locked each such marker restarts its
        acquisition, so that it anchors on the configured stream, not on the old schedule. After
        a silence such a marker is a device that restarted (its counter with it): the clock
        acquires anew. A silence alone moves nothing: the reader may have been starved.
        """
        clock = self._sample_clock
        if clock is None:
            return frames
        if self._marker_deadline is not None:
            first = next((i for i, f in enumerate(frames) if not f.axis_valid(axis)), None)
            if first is None and t < self._marker_deadline:
                self.stale_frames += len(frames)
                return []
            self.stale_frames += first or 0
            frames = frames[first or 0 :]
            self._marker_deadline = None
        silence, self._last_frames_t = t - self._last_frames_t, t
        if any(not f.axis_valid(axis) for f in frames) and (
            not clock.locked or silence > RESTART_SILENCE_S
        ):
            clock.reset()  # a configuration took effect, or the device powered up again
        return frames

    def diagnostic_values(self) -> dict[str, object]:
        d = self._decoder
        return {
            "frames": d.frames,
            "samples_published": self.samples,
            "crc_errors": d.crc_errors,
            "discarded_bytes": d.discarded_bytes,
            "sequence_gaps": d.sequence_gaps,
            "lost_samples": d.lost_samples,
            "invalid_frames": self.invalid_frames,
            "stale_frames": self.stale_frames,
            **clock_values(self._sample_clock, self._wall),
        }


def main(args: Sequence[str] | None = None) -> int:
    """Entry point ``gyro_driver``."""
    return run_node(GyroDriver, args)


if __name__ == "__main__":
    raise SystemExit(main())
