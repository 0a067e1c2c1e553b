"""The installed executables, started with exactly the command lines the launch file's
LifecycleNode actions produce (see launch_standins.py), read their parameters from those files
the way rcl does; read back from another process over the parameter services and the graph."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
from ament_index_python.packages import get_package_prefix
from launch_standins import LaunchedNode, launched_nodes, load_launch_description

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.node import Node

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "launch" / "bringup.launch.py"
DRIVERS = ("gyro_driver", "inclinometer_driver", "turntable")
TIMEOUT = 60.0  # s: four ROS processes starting on a loaded 2-core machine


@pytest.fixture
def launched(tmp_path: Path, ros_domain_id: int) -> Iterator[list[LaunchedNode]]:
    site = tmp_path / "site_orchestrator.yaml"
    # an integer for a double (what ROS users write) and a non-default string
    site.write_text(
        "/**/orchestrator:\n  ros__parameters:\n    dwell_time: 60\n    scheme: adaptive\n"
    )
    nodes = launched_nodes(
        load_launch_description(LAUNCH),
        namespace="nfs",
        autostart="false",
        orchestrator_params_file=str(site),
    )
    prefix = Path(get_package_prefix("nfs_ros")) / "lib" / "nfs_ros"
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain_id)}
    processes = []
    for node in nodes:
        extra = ["-p", "data_rate_hz:=500"] if node.name == "gyro_driver" else []
        processes.append(
            subprocess.Popen(
                [str(prefix / node.executable), *node.argv_tail, *extra],
                env=env,
                cwd=tmp_path,
                stdout=subprocess.DEVNULL,
                stderr=(tmp_path / f"{node.name}.log").open("w"),
            )
        )
    try:
        yield nodes
    finally:
        for process in processes:
            process.terminate()
        for process in processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()


def _call(node: Node, executor: Executor, srv_type: Any, name: str, request: Any) -> Any:
    client = node.create_client(srv_type, name)
    try:
        assert client.wait_for_service(timeout_sec=TIMEOUT), f"no service {name}"
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=TIMEOUT)
        assert future.done(), f"{name} did not answer"
        return future.result()
    finally:
        node.destroy_client(client)


def test_launch_command_lines_give_each_node_its_name_and_parameters(
    launched: list[LaunchedNode], ros_context: Context, tmp_path: Path
) -> None:
    from lifecycle_msgs.srv import GetState
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    probe = Node("probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(probe)
    try:
        wanted = {node.fqn for node in launched}
        deadline = time.monotonic() + TIMEOUT
        names: list[str] = []
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.2)
            names = [f"{ns.rstrip('/')}/{n}" for n, ns in probe.get_node_names_and_namespaces()]
            if wanted <= set(names):
                break
        logs = {p.name: p.read_text()[-2000:] for p in tmp_path.glob("*.log")}
        assert wanted <= set(names), (names, logs)

        def get(fqn: str, *params: str) -> list[Any]:
            response = _call(
                probe,
                executor,
                GetParameters,
                f"{fqn}/get_parameters",
                GetParameters.Request(names=list(params)),
            )
            return list(response.values)

        dwell, scheme = get("/nfs/orchestrator", "dwell_time", "scheme")
        assert dwell.type == ParameterType.PARAMETER_DOUBLE and dwell.double_value == 60.0
        assert scheme.string_value == "adaptive"
        (rate,) = get("/nfs/gyro_driver", "data_rate_hz")
        assert rate.integer_value == 500  # -p wins over the files
        for name in DRIVERS:
            autostart, frame = get(f"/nfs/{name}", "autostart", "frame_id")
            assert autostart.type == ParameterType.PARAMETER_BOOL and not autostart.bool_value
            assert frame.string_value.startswith("nfs_")  # from its own file
        for name in (*DRIVERS, "orchestrator"):  # autostart:=false: a lifecycle manager's
            state = _call(probe, executor, GetState, f"/nfs/{name}/get_state", GetState.Request())
            assert state.current_state.label == "unconfigured", name
        # -r __node:= too. A node of an earlier process on this domain (killed) stays in the graph
        # until its DDS lease ends: wait that out; a real duplicate stays.
        ours = sorted(name for name in names if name.startswith("/nfs/"))
        deadline = time.monotonic() + TIMEOUT
        while len(ours) != len(set(ours)) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.5)
            names = [f"{ns.rstrip('/')}/{n}" for n, ns in probe.get_node_names_and_namespaces()]
            ours = sorted(name for name in names if name.startswith("/nfs/"))
        assert len(ours) == len(set(ours)), f"duplicate node names: {ours}"
    finally:
        executor.shutdown()
        probe.destroy_node()
