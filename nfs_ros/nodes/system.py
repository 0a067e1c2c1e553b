"""The whole north finder in one process: the robot's bringup, the demo, system tests.

Every node of the package on one MultiThreadedExecutor (in-process composition), the drivers'
lifecycle transitions driven here, optionally in front of the simulated devices on ptys.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import NavSatFix, NavSatStatus

from nfs_ros.core.config import load_params_file
from nfs_ros.errors import ConfigError, DeviceError
from nfs_ros.nodes.gyro_driver import GyroDriver
from nfs_ros.nodes.inclinometer_driver import InclinometerDriver
from nfs_ros.nodes.orchestrator import Orchestrator
from nfs_ros.nodes.serial_driver import SerialDriverNode
from nfs_ros.nodes.turntable import Turntable
from nfs_ros.resources import config_dir

DRIVER_NODES = ("gyro_driver", "inclinometer_driver", "turntable")
ALL_NODES = (*DRIVER_NODES, "orchestrator")
DEFAULT_NAMESPACE = "nfs"


def default_params_files(sim: bool) -> list[Path]:
    """The package's own YAML files: one per node, plus sim.yaml for the simulator."""
    names = [f"{name}.yaml" for name in (*DRIVER_NODES, "orchestrator")]
    if sim:
        names.append("sim.yaml")
    config = config_dir()
    return [config / name for name in names if (config / name).exists()]


def node_parameters(files: list[Path], node_name: str) -> dict[str, Any]:
    """The merged dotted parameters of one node across files (later files win)."""
    merged: dict[str, Any] = {}
    for path in files:
        try:
            merged.update(load_params_file(path, node_name))
        except ConfigError as exc:
            if "no '" not in str(exc):  # a file without this node's section is fine
                raise
    return merged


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
        sim_navsat: with ``sim``, publish the simulated site's latitude on ``fix`` at 1 Hz.
        nodes: which of ALL_NODES to run here (others may run in other processes).
    """

    sim: bool = False
    params_files: list[Path] = field(default_factory=list)
    namespace: str = DEFAULT_NAMESPACE
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    sim_navsat: bool = True
    nodes: tuple[str, ...] = ALL_NODES


class NorthFinderSystem:
    """Drivers, turntable and orchestrator (and the simulated rig) in this process."""

    def __init__(self, options: SystemOptions, context: Context | None = None) -> None:
        self.options = options
        self.context = context
        files = list(options.params_files) or default_params_files(options.sim)
        self.rig: Any = None
        self._navsat_node: Node | None = None
        self._executor: MultiThreadedExecutor | None = None
        self._thread: threading.Thread | None = None
        params = {name: node_parameters(files, name) for name in (*DRIVER_NODES, "orchestrator")}
        for name, values in options.overrides.items():
            params.setdefault(name, {}).update(values)
        if options.sim:
            from nfs_ros.sim.rig import SimRig
            from nfs_ros.sim.world import SimParams

            sim_values: dict[str, Any] = {}
            for path in files:
                sim_values.update(
                    {k: v for k, v in _all_parameters(path).items() if k.startswith("sim.")}
                )
            sim_values.update(options.overrides.get("sim", {}))
            self.rig = SimRig(SimParams.from_parameters(sim_values))
            for name, port in self.rig.ports().items():
                params.setdefault(name, {})["port"] = port
        self.params = params
        unknown = set(options.nodes) - set(ALL_NODES)
        if unknown:
            raise ConfigError(f"unknown node(s) {sorted(unknown)}; known: {', '.join(ALL_NODES)}")
        kwargs: dict[str, Any] = {"namespace": options.namespace, "context": context}
        classes = {
            "gyro_driver": GyroDriver,
            "inclinometer_driver": InclinometerDriver,
            "turntable": Turntable,
        }
        self.drivers: list[SerialDriverNode] = [
            classes[name](parameter_overrides=as_overrides(params[name]), **kwargs)
            for name in DRIVER_NODES
            if name in options.nodes
        ]
        self.orchestrator: Orchestrator | None = (
            Orchestrator(parameter_overrides=as_overrides(params["orchestrator"]), **kwargs)
            if "orchestrator" in options.nodes
            else None
        )

    @property
    def nodes(self) -> list[Node]:
        extra = [self._navsat_node] if self._navsat_node is not None else []
        main = [self.orchestrator] if self.orchestrator is not None else []
        return [*self.drivers, *main, *extra]

    def driver(self, name: str) -> SerialDriverNode:
        """The driver node of that name (raises KeyError when it does not run here)."""
        return {node.get_name(): node for node in self.drivers}[name]

    def start(self) -> None:
        """Start the rig, configure and activate the drivers, spin in a background thread.

        Raises:
            DeviceError: a driver failed to configure or activate (its reason is logged).
        """
        if self.rig is not None:
            self.rig.start()
            if self.options.sim_navsat:
                self._navsat_node = self._make_navsat_node()
        self._executor = MultiThreadedExecutor(num_threads=6, context=self.context)
        for node in self.nodes:
            self._executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, name="nfs-executor", daemon=True)
        self._thread.start()
        failed = [node.get_name() for node in self.drivers if not node.start()]
        if failed:
            raise DeviceError(f"{', '.join(failed)} failed to start (see the log for the reason)")

    def _spin(self) -> None:
        assert self._executor is not None
        with contextlib.suppress(ExternalShutdownException):
            self._executor.spin()

    def _make_navsat_node(self) -> Node:
        """A stand-in GNSS receiver: the simulated site's latitude on `fix` at 1 Hz."""
        node = Node("sim_gnss", namespace=self.options.namespace, context=self.context)
        publisher = node.create_publisher(NavSatFix, "fix", 10)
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
        """Deactivate and clean up the drivers, stop spinning, close the rig. Idempotent."""
        for node in self.drivers:
            try:
                node.destroy_node()  # closes the port first (SerialDriverNode)
            except Exception as exc:  # shutdown must go on for the other nodes
                print(f"nfs: closing {node.get_name()}: {exc}")
        self.drivers = []
        if self._executor is not None:
            self._executor.shutdown(timeout_sec=5.0)
            self._executor = None
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.orchestrator is not None:
            self.orchestrator.destroy_node()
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
        """The simulated γ0 plus the orchestrator's boresight: what the fix should say."""
        if self.rig is None:
            return math.nan
        config = self.orchestrator.config if self.orchestrator is not None else None
        boresight = float(config.boresight_offset_deg) if config is not None else 0.0
        return (float(self.rig.params.azimuth_deg) + boresight) % 360.0


def _all_parameters(path: Path) -> dict[str, Any]:
    """Every ros__parameters entry of a file, dotted, whatever the node key."""
    import yaml

    from nfs_ros.core.config import flatten

    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read {path}: {exc}") from exc
    values: dict[str, Any] = {}
    for section in (document or {}).values():
        if isinstance(section, Mapping) and isinstance(section.get("ros__parameters"), Mapping):
            values.update(flatten(section["ros__parameters"]))
    return values


def init_context(domain_id: int | None = None) -> Context:
    """A fresh initialised rclpy Context (optionally on a given domain)."""
    context = Context()
    if domain_id is None:
        rclpy.init(context=context)
    else:
        rclpy.init(context=context, domain_id=domain_id)
    return context
