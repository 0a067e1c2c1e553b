"""The whole north finder in one process: the robot's bringup, the demo, system tests.

Every node of the package on one MultiThreadedExecutor (in-process composition), the drivers'
lifecycle transitions driven here, optionally in front of the simulated devices on ptys.
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import NavSatFix, NavSatStatus

from nfs_ros.errors import ConfigError, DeviceError
from nfs_ros.nodes.context import DEFAULT_NAMESPACE
from nfs_ros.nodes.gyro_driver import GyroDriver
from nfs_ros.nodes.inclinometer_driver import InclinometerDriver
from nfs_ros.nodes.orchestrator import Orchestrator
from nfs_ros.nodes.serial_driver import SerialDriverNode
from nfs_ros.nodes.turntable import Turntable
from nfs_ros.params.files import CheckedFiles, check_files, node_fqn
from nfs_ros.params.specs import NODE_PARAMS
from nfs_ros.resources import config_dir

DRIVER_NODES = ("gyro_driver", "inclinometer_driver", "turntable")
ALL_NODES = (*DRIVER_NODES, "orchestrator")


def default_params_files(sim: bool) -> list[Path]:
    """The package's own YAML files: one per node, plus sim.yaml for the simulator."""
    names = [f"{name}.yaml" for name in (*DRIVER_NODES, "orchestrator")]
    if sim:
        names.append("sim.yaml")
    config = config_dir()
    return [config / name for name in names if (config / name).exists()]


def check_params_files(
    files: list[Path], namespace: str, nodes: tuple[str, ...], *, sim: bool, strict: bool = False
) -> CheckedFiles:
    """The files checked against the nodes that will read them (nfs_ros/params/files.py).

    Raises:
        ConfigError: a problem in a file (one line each), or an unknown node name.
    """
    unknown = set(nodes) - set(ALL_NODES)
    if unknown:
        raise ConfigError(f"unknown node(s) {sorted(unknown)}; known: {', '.join(ALL_NODES)}")
    specs = {node_fqn(namespace, name): NODE_PARAMS[name] for name in nodes}
    return check_files(files, specs, strict=strict, accept_prefixes=("sim.",) if sim else ())


def as_overrides(values: Mapping[str, Any]) -> list[Parameter]:
    return [Parameter(name, value=value) for name, value in values.items()]


@dataclass
class SystemOptions:
    """How to bring the system up.

    Attributes:
        sim: put the simulated devices behind the real drivers.
        params_files: ROS parameter YAML files (node-name or ``/**`` keys); later files win.
        namespace: of every node (topics are relative, so it prefixes them all).
        overrides: per node name, parameters that win over the files (tests, demo).
        strict: unknown keys in the files are errors, not warnings.
        sim_navsat: with ``sim``, publish the simulated site's latitude on ``fix`` at 1 Hz.
        nodes: which of ALL_NODES to run here (others may run in other processes).
    """

    sim: bool = False
    params_files: list[Path] = field(default_factory=list)
    namespace: str = DEFAULT_NAMESPACE
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    sim_navsat: bool = True
    nodes: tuple[str, ...] = ALL_NODES
    strict: bool = False


class NorthFinderSystem:
    """Drivers, turntable and orchestrator (and the simulated rig) in this process."""

    def __init__(self, options: SystemOptions, context: Context | None = None) -> None:
        self.options = options
        self.context = context
        files = list(options.params_files) or default_params_files(options.sim)
        # rcl reads the files, as with `ros2 launch`: --params-file per node (cli_args), after
        # the check that turns a bad value into one line instead of a declare_parameter trace
        checked = check_params_files(
            files, options.namespace, options.nodes, sim=options.sim, strict=options.strict
        )
        for warning in checked.warnings:
            print(f"nfs: warning: {warning}", file=sys.stderr)
        self.params_files = checked.paths
        self.rig: Any = None
        self._navsat_node: Node | None = None
        self._executor: MultiThreadedExecutor | None = None
        self._thread: threading.Thread | None = None
        overrides: dict[str, dict[str, Any]] = {
            name: dict(values) for name, values in options.overrides.items()
        }
        if options.sim:
            from nfs_ros.sim.rig import SimRig
            from nfs_ros.sim.world import SimParams

            sim_values = {
                key: value
                for values in checked.values.values()
                for key, value in values.items()
                if key.startswith("sim.")
            }
            sim_values.update(options.overrides.get("sim", {}))
            self.rig = SimRig(SimParams.from_parameters(sim_values))
            for name, port in self.rig.ports().items():
                overrides.setdefault(name, {})["port"] = port
        kwargs: dict[str, Any] = {
            "namespace": options.namespace,
            "context": context,
            "cli_args": checked.ros_args(),
        }
        classes = {
            "gyro_driver": GyroDriver,
            "inclinometer_driver": InclinometerDriver,
            "turntable": Turntable,
        }
        try:
            self.drivers: list[SerialDriverNode] = [
                classes[name](parameter_overrides=as_overrides(overrides.get(name, {})), **kwargs)
                for name in DRIVER_NODES
                if name in options.nodes
            ]
            self.orchestrator: Orchestrator | None = (
                Orchestrator(
                    parameter_overrides=as_overrides(overrides.get("orchestrator", {})), **kwargs
                )
                if "orchestrator" in options.nodes
                else None
            )
        except ParameterException as exc:  # what the check above did not foresee
            raise ConfigError(f"parameters refused by a node: {exc}") from None

    @property
    def nodes(self) -> list[Node]:
        extra = [self._navsat_node] if self._navsat_node is not None else []
        main = [self.orchestrator] if self.orchestrator is not None else []
        return [*self.drivers, *main, *extra]

    @property
    def managed(self) -> list[SerialDriverNode | Orchestrator]:
        """The lifecycle nodes, in start-up order (the orchestrator last)."""
        main = [self.orchestrator] if self.orchestrator is not None else []
        return [*self.drivers, *main]

    def driver(self, name: str) -> SerialDriverNode:
        """The driver node of that name (raises KeyError when it does not run here)."""
        return {node.get_name(): node for node in self.drivers}[name]

    def start(self) -> None:
        """Start the rig, spin in a background thread, configure and activate the nodes.

        Raises:
            DeviceError: a node failed to configure or activate (its reason is logged).
        """
        if self.rig is not None:
            self.rig.start()
        self._executor = MultiThreadedExecutor(num_threads=6, context=self.context)
        for node in self.nodes:
            self._executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, name="nfs-executor", daemon=True)
        self._thread.start()
        # The same rule as each node's own main(): autostart (default true) configures and
        # activates it; false leaves it unconfigured for a lifecycle manager.
        failed = [
            node.get_name()
            for node in self.managed
            if node.get_parameter("autostart").value and not node.start()
        ]
        if failed:
            raise DeviceError(f"{', '.join(failed)} failed to start (see the log for the reason)")
        if self.rig is not None and self.options.sim_navsat:
            # after the orchestrator subscribed: its first fix arrives at once
            self._navsat_node = self._make_navsat_node()
            self._executor.add_node(self._navsat_node)

    def _spin(self) -> None:
        assert self._executor is not None
        with contextlib.suppress(ExternalShutdownException):
            self._executor.spin()

    def _make_navsat_node(self) -> Node:
        """A stand-in GNSS receiver: the simulated site's latitude at 1 Hz, on the orchestrator's
        ``navsat_topic`` (default ``/fix``, where a GNSS driver publishes)."""
        node = Node("sim_gnss", namespace=self.options.namespace, context=self.context)
        topic = (
            self.orchestrator.config.navsat_topic if self.orchestrator is not None else "/fix"
        )
        publisher = node.create_publisher(NavSatFix, topic, 10)
        latitude = float(self.rig.params.latitude_deg)

        def publish() -> None:
            msg = NavSatFix(latitude=latitude, longitude=0.0, altitude=0.0)
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.header.frame_id = "gnss"
            msg.status.status = NavSatStatus.STATUS_FIX
            msg.position_covariance_type = NavSatFix.COVARIANCE_TYPE_UNKNOWN
            publisher.publish(msg)

        publish()
        node.create_timer(1.0, publish)
        return node

    def wait(self) -> None:
        """Block until the executor stops (Ctrl-C or shutdown of the context)."""
        if self._thread is not None:
            while self._thread.is_alive():
                self._thread.join(timeout=0.5)

    def stop(self) -> None:
        """Stop spinning, then close every node (ports, bags) and the rig. Idempotent.

        The executor goes first so that no callback runs into a node being destroyed.
        """
        if self._executor is not None:
            if self.orchestrator is not None and self._thread is not None:
                self.orchestrator.end_fix(timeout=10.0)  # the move home included
            self._executor.shutdown(timeout_sec=5.0)
            self._executor = None
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for node in self.managed:
            try:
                node.destroy_node()  # closes the port or the bag first
            except Exception as exc:  # shutdown must go on for the other nodes
                print(f"nfs: closing {node.get_name()}: {exc}")
        self.drivers = []
        self.orchestrator = None
        if self._navsat_node is not None:
            self._navsat_node.destroy_node()
        self._navsat_node = None
        if self.rig is not None:
            self.rig.close()
            self.rig = None

    def __enter__(self) -> NorthFinderSystem:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def truth_azimuth_deg(self) -> float:
        """The simulated vehicle axis's azimuth (γ0 turned by the orchestrator's boresight
        about the simulated base normal): what the fix should say."""
        if self.rig is None:
            return math.nan
        config = self.orchestrator.config if self.orchestrator is not None else None
        boresight = float(config.boresight_offset_deg) if config is not None else 0.0
        return math.degrees(float(self.rig.world.rig.vehicle_azimuth(math.radians(boresight))))


