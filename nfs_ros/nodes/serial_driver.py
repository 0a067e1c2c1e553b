"""Shared pieces of the three serial-device lifecycle nodes and their Jazzy-style main().

``SerialDriverNode`` owns the transport, the diagnostics and the lifecycle transitions: open the
port on configure (FAILURE with the logged reason if it cannot), publish on activate, close on
cleanup and shutdown. Subclasses add their parameters, protocol and topics. ``run_node`` is the
``main()`` of every driver; ``create_node`` builds one in-process (the bringup).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from rcl_interfaces.msg import (
    SetParametersResult,
)
from rclpy.exceptions import InvalidHandle
from rclpy.executors import MultiThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter

from nfs_ros.core.config import ParamSpec
from nfs_ros.errors import ConfigError, NfsError, TransportError
from nfs_ros.nodes.diagnostics import ERROR, OK, DeviceDiagnostics
from nfs_ros.nodes.lifecycle import ManagedNode, run_managed_node
from nfs_ros.nodes.qos import STREAM_QOS
from nfs_ros.transport.serial_port import LinkState, SerialConfig, SerialTransport

PORT_WAIT_LOG_PERIOD = 5.0  # s between log lines while configure waits for a missing port


class SerialDriverNode(ManagedNode):
    """Base of gyro_driver, inclinometer_driver and turntable."""

    #: human-readable device name for diagnostics
    device_name = "device"
    #: message type and topic of the node's sample stream (published with STREAM_QOS)
    stream_type: Any = None
    stream_topic = ""

    def __init__(
        self,
        node_name: str,
        specs: Sequence[ParamSpec],
        *,
        parameter_overrides: Sequence[Parameter] | None = None,
        **kwargs: Any,
    ) -> None:
        """Declare the driver's table of parameters (nfs_ros/params/specs.py)."""
        super().__init__(node_name, parameter_overrides=list(parameter_overrides or []), **kwargs)
        self.declare_specs(specs)
        self._choices = {spec.name: tuple(spec.choices) for spec in specs if spec.choices}
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.transport: SerialTransport | None = None
        self.diagnostics: DeviceDiagnostics | None = None
        self.active = False
        self._pub: Any = None  # the stream publisher, between configure and cleanup
        self.samples = 0  # samples published

    # ---- parameters ----

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """`ros2 param set`: refused while configured (every driver parameter is read on
        configure), or outside the parameter's choices.

        Values given at start-up (overrides, parameter files) are being declared here; they are
        checked by configure, which fails with the reason.
        """
        state = self._state_machine.current_state[1]
        for parameter in parameters:
            if not self.has_parameter(parameter.name):
                continue  # being declared
            if state != "unconfigured":
                return SetParametersResult(
                    successful=False,
                    reason=(
                        f"{parameter.name} is read on configure and the node is {state}: "
                        "deactivate and clean up, set it, then configure again"
                    ),
                )
            allowed = self._choices.get(parameter.name)
            if allowed and parameter.value not in allowed:
                return SetParametersResult(
                    successful=False,
                    reason=f"{parameter.name}={parameter.value!r} not one of "
                    + ", ".join(map(str, allowed)),
                )
        return SetParametersResult(successful=True)

    def param(self, name: str) -> Any:
        """Current value of a declared parameter."""
        return self.get_parameter(name).value

    def choice(self, name: str, choices: Sequence[str]) -> str:
        """A string parameter that must be one of ``choices``.

        Raises:
            ConfigError: it is not.
        """
        value = str(self.param(name))
        if value not in map(str, choices):
            raise ConfigError(f"parameter {name}={value!r} not one of {list(choices)}")
        return value

    def serial_config(self) -> SerialConfig:
        """The transport settings from the parameters.

        Raises:
            ConfigError: no port given.
            TransportError: a value is out of range.
        """
        port = str(self.param("port"))
        if not port:
            raise ConfigError("parameter 'port' is empty: give a device path or pyserial URL")
        reconnect_max = float(self.param("reconnect_max"))
        return SerialConfig(
            port=port,
            baud=int(self.param("baud")),
            read_timeout=float(self.param("read_timeout")),
            batch_interval=float(self.param("batch_interval")),
            reconnect_min=min(0.05, reconnect_max),
            reconnect_max=reconnect_max,
        )

    # ---- hooks for subclasses ----

    def read_config(self) -> None:
        """Read the parameters into the subclass's frozen config (raise ConfigError if bad)."""

    def expected_rate_hz(self) -> float:
        """Samples per second expected while active."""
        return 0.0

    def on_bytes(self, data: bytes, t_monotonic: float) -> None:
        """Bytes from the device (reader thread)."""

    def configure_device(self, transport: SerialTransport) -> None:
        """Send set-up commands after (re)opening the port (raise TransportError on failure)."""

    def create_endpoints(self) -> None:
        """Create publishers, services, timers (on configure); here the stream publisher."""
        if self.stream_topic:
            self._pub = self.create_publisher(self.stream_type, self.stream_topic, STREAM_QOS)

    def destroy_endpoints(self) -> None:
        """Undo create_endpoints (on cleanup)."""
        if self._pub is not None:
            self.destroy_publisher(self._pub)
            self._pub = None

    def count_published(self, n: int) -> None:
        """Count ``n`` samples just published (the diagnostics' rate)."""
        if n:
            self.samples += n
            if self.diagnostics is not None:
                self.diagnostics.tick(n)

    def diagnostic_values(self) -> dict[str, object]:
        """Counters for /diagnostics."""
        return {}

    def silence_timeout(self) -> float:
        """s without samples while active that is an error."""
        return 1.0

    #: what a publish raises once the context or the publisher is gone (SIGINT, destroy)
    PUBLISH_ERRORS = (_rclpy.RCLError, InvalidHandle)

    def publish_failed(self, exc: Exception) -> None:
        """A publish from the dispatcher thread raised: fine during shutdown, else re-raise."""
        if self.context.ok() and self.active:
            raise exc

    # ---- transport callbacks ----

    def _on_link(self, state: LinkState, reason: str) -> None:
        if self.diagnostics is None:
            return
        if state is LinkState.RECONNECTING:
            self.get_logger().error(f"{reason}; reconnecting")
            self.diagnostics.set_state(ERROR, f"{reason}; reconnecting")
        elif state is LinkState.CONNECTED:
            self.diagnostics.set_state(OK, f"{reason}")

    def _on_reconnect(self, transport: SerialTransport) -> None:
        self.get_logger().info(f"{transport.config.port} is back")
        self.configure_device(transport)

    def link_values(self) -> dict[str, object]:
        """Transport counters for /diagnostics."""
        if self.transport is None:
            return {}
        s = self.transport.stats()
        return {
            "link": self.transport.state.value,
            "bytes_read": s.bytes_read,
            "reconnects": s.reconnects,
            "disconnects": s.disconnects,
            "failed_opens": s.failed_opens,
            "last_error": s.last_error,
        }

    # ---- lifecycle ----

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.read_config()
            cfg = self.serial_config()
            transport = SerialTransport(cfg, self.on_bytes, self._on_link, self._on_reconnect)
        except (NfsError, ValueError) as exc:
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.diagnostics = DeviceDiagnostics(
            self,
            name=f"{self.get_fully_qualified_name()}: {self.device_name}",
            hardware_id=cfg.port,
            expected_rate_hz=self.expected_rate_hz(),
            silence_timeout=self.silence_timeout(),
            values=lambda: {**self.diagnostic_values(), **self.link_values()},
        )
        try:
            self._open_waiting(transport, cfg)
        except NfsError as exc:
            self.get_logger().error(f"configure failed: {exc}")
            self.diagnostics.set_state(ERROR, f"configure failed: {exc}")
            self.diagnostics.publish()
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        self.transport = transport
        self.diagnostics.set_state(OK, f"opened {cfg.port}")
        try:
            self.create_endpoints()
            transport.start()
            self.configure_device(transport)
        except (NfsError, ValueError) as exc:
            self.get_logger().error(f"configure failed: {exc}")
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info(f"configured on {cfg.port}")
        return TransitionCallbackReturn.SUCCESS

    def _open_waiting(self, transport: SerialTransport, cfg: SerialConfig) -> None:
        """Open the port; while it is missing (udev may create it late at boot) retry with
        doubling waits up to ``reconnect_max``, for ``port_wait_timeout`` s at most, with an
        ERROR diagnostics status at every attempt.

        Raises:
            TransportError: still not open when the time is up (or at shutdown).
        """
        timeout = float(self.param("port_wait_timeout"))
        started = time.monotonic()
        wait = cfg.reconnect_min
        attempt = 0
        next_log = started
        while True:
            attempt += 1
            try:
                transport.open()
                if attempt > 1:
                    self.get_logger().info(f"{cfg.port} appeared after {attempt} attempts")
                return
            except TransportError as exc:
                waited = time.monotonic() - started
                if waited >= timeout or not self.context.ok():
                    if attempt > 1:
                        raise TransportError(
                            f"{exc} (waited {waited:.1f} s, port_wait_timeout {timeout:g} s)"
                        ) from exc
                    raise
                message = (
                    f"waiting for {cfg.port} ({waited:.1f} of {timeout:g} s, attempt {attempt}): "
                    f"{exc}"
                )
                assert self.diagnostics is not None
                self.diagnostics.set_state(ERROR, message)
                self.diagnostics.publish()
                if time.monotonic() >= next_log:  # one line every few seconds, not per attempt
                    self.get_logger().warning(message)
                    next_log = time.monotonic() + PORT_WAIT_LOG_PERIOD
                time.sleep(min(wait, max(timeout - waited, 0.0)))
                wait = min(2.0 * wait, cfg.reconnect_max)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        if self.diagnostics is not None:
            self.diagnostics.expect_samples(True)
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        if self.diagnostics is not None:
            self.diagnostics.expect_samples(False)
        return super().on_deactivate(state)

    def _teardown(self) -> None:
        self.active = False
        if self.transport is not None:
            self.transport.close()
            self.transport = None
        self.destroy_endpoints()
        if self.diagnostics is not None:
            self.diagnostics.destroy()
            self.diagnostics = None

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        """Close the port before the node goes."""
        self._teardown()
        super().destroy_node()


def run_node(node_cls: Callable[[], SerialDriverNode], args: Sequence[str] | None = None) -> int:
    """The main() of a driver: its callbacks (serial reader hand-off, services, timers) may
    block briefly, so several threads serve them."""
    return run_managed_node(node_cls, MultiThreadedExecutor, args)


def finite(name: str, value: float) -> float:
    """``value`` as float, or ConfigError naming the parameter when NaN/inf."""
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"parameter {name}={value} must be finite")
    return value


__all__ = ["SerialDriverNode", "TransportError", "finite", "run_node"]
