"""Bring up nfs_ros on a full ROS 2 Jazzy install: `ros2 launch nfs_ros bringup.launch.py`.

Thin and declarative: the same four executables and YAML files that `./nfs bringup` uses (there
they run in one process). The drivers are lifecycle nodes that configure and activate themselves
(parameter `autostart`, default true); set it false to drive them with a lifecycle manager.
Arguments: namespace (default nfs), params_file (extra YAML, applied to every node after the
package's own files).
"""

from pathlib import Path
from typing import Any

import yaml
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# executable -> the package's parameter file for it (config/<name>.yaml)
NODES = ("gyro_driver", "inclinometer_driver", "turntable", "orchestrator")


def node_parameters(path: Path, name: str) -> dict[str, Any]:
    """The node's section of a package YAML (`/**` first, then the node name), as a dict:
    rcl matches a file's keys against the namespaced name, which a bare node name would miss."""
    document = yaml.safe_load(path.read_text()) or {}
    values: dict[str, Any] = {}
    for key in ("/**", name):
        values.update((document.get(key) or {}).get("ros__parameters") or {})
    return values


def generate_launch_description() -> LaunchDescription:
    share = Path(get_package_share_directory("nfs_ros"))
    namespace = LaunchConfiguration("namespace")
    extra = LaunchConfiguration("params_file")
    arguments = [
        DeclareLaunchArgument("namespace", default_value="nfs", description="of every node"),
        DeclareLaunchArgument(
            "params_file",
            default_value=str(share / "config" / "orchestrator.yaml"),
            description="extra parameter YAML applied after the package's own",
        ),
    ]
    nodes = [
        Node(
            package="nfs_ros",
            executable=name,
            name=name,
            namespace=namespace,
            parameters=[node_parameters(share / "config" / f"{name}.yaml", name), extra],
            output="screen",
        )
        for name in NODES
    ]
    return LaunchDescription([*arguments, *nodes])
