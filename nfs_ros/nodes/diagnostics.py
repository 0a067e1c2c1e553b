"""A small diagnostics helper for every node (diagnostic_updater is not installable here).

Each node owns one DeviceDiagnostics: it counts samples (``tick``), holds the device state
(``set_state``) and any counters (``set_values``), and publishes one DiagnosticStatus on
``/diagnostics`` about once a second: the measured rate against the expected one, the counters,
and the level (OK, WARN when the rate is off by more than the tolerance, ERROR for a device
fault or silence).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

# DiagnosticStatus levels as ints (the message constants are bytes).
OK = 0
WARN = 1
ERROR = 2
STALE = 3

ValuesCallback = Callable[[], Mapping[str, object]]


class DeviceDiagnostics:
    """Rate monitor, device state and counters of one node, published on /diagnostics.

    Thread-safe: ``tick`` and ``set_state`` may be called from a reader thread.
    """

    def __init__(
        self,
        node: Node,
        *,
        name: str,
        hardware_id: str,
        expected_rate_hz: float = 0.0,
        rate_tolerance: float = 0.1,
        silence_timeout: float = 0.0,
        period: float = 1.0,
        values: ValuesCallback | None = None,
    ) -> None:
        """Create the publisher and the 1 Hz timer.

        Args:
            node: the owning node.
            name: status name, e.g. "gyro_driver: KVH DSP-1760".
            hardware_id: port or serial number.
            expected_rate_hz: samples per second expected when active (0: no rate check).
            rate_tolerance: relative deviation of the rate that gives WARN.
            silence_timeout: s without a sample (while expecting them) that gives ERROR (0: off).
            period: s between publications.
            values: called at each publication for extra key/values (counters).
        """
        self._node = node
        self._name = name
        self._hardware_id = hardware_id
        self.expected_rate_hz = expected_rate_hz
        self._tolerance = rate_tolerance
        self._silence = silence_timeout
        self._values = values
        self._lock = threading.Lock()
        self._count = 0
        self._window_start = time.monotonic()
        self._last_sample = math.nan
        self._level = OK
        self._message = "starting"
        self._expecting = False
        self.silences = 0
        self._silent = False
        self.last_rate_hz = math.nan
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._timer = node.create_timer(period, self.publish)

    def expect_samples(self, expecting: bool) -> None:
        """Whether samples should be flowing now (True while active)."""
        with self._lock:
            self._expecting = expecting
            self._count = 0
            self._window_start = time.monotonic()
            self._last_sample = time.monotonic() if expecting else math.nan

    def tick(self, n: int = 1) -> None:
        """Count ``n`` samples (call from any thread)."""
        with self._lock:
            self._count += n
            self._last_sample = time.monotonic()

    def set_state(self, level: int, message: str) -> None:
        """Device state: level (OK, WARN, ERROR) and a one-line message."""
        with self._lock:
            self._level, self._message = level, message

    @property
    def state(self) -> tuple[int, str]:
        """(level, message) of the device state."""
        with self._lock:
            return self._level, self._message

    def status(self) -> DiagnosticStatus:
        """Build the current status (also advances the rate window)."""
        now = time.monotonic()
        with self._lock:
            span = now - self._window_start
            rate = self._count / span if span > 0 else math.nan
            self._count, self._window_start = 0, now
            level, message = int(self._level), self._message
            expecting, last = self._expecting, self._last_sample
        self.last_rate_hz = rate
        notes = []
        if expecting and self.expected_rate_hz > 0 and level == OK:
            off = abs(rate - self.expected_rate_hz) / self.expected_rate_hz
            if off > self._tolerance:
                level = WARN
                notes.append(f"rate {rate:.1f} Hz, expected {self.expected_rate_hz:.1f} Hz")
        silent = expecting and self._silence > 0 and now - last > self._silence
        if silent:
            level = ERROR
            notes.append(f"no data for {now - last:.1f} s")
            if not self._silent:
                self.silences += 1
        self._silent = silent
        status = DiagnosticStatus()
        status.level = bytes([max(0, min(level, 3))])
        status.name = self._name
        status.hardware_id = self._hardware_id
        status.message = "; ".join([message, *notes])
        pairs: dict[str, object] = {
            "rate_hz": f"{rate:.2f}",
            "expected_rate_hz": f"{self.expected_rate_hz:.2f}",
            "silences": self.silences,
        }
        if self._values is not None:
            pairs.update(self._values())
        status.values = [KeyValue(key=k, value=str(v)) for k, v in pairs.items()]
        return status

    def publish(self) -> None:
        """Publish one DiagnosticArray now."""
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._pub.publish(msg)

    def destroy(self) -> None:
        """Remove the timer and publisher from the node."""
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._pub)
