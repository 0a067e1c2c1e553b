"""Bring up nfs_ros on a full ROS 2 Jazzy install: `ros2 launch nfs_ros bringup.launch.py`.

Thin and declarative: the four node executables as lifecycle nodes in one namespace, each with
its own parameter file (the package's config/<node>.yaml unless overridden), the drivers
respawned if their process exits. Every node configures and activates itself unless launched
with autostart:=false (then a lifecycle manager drives them; README "Use it in your robot").

Arguments:
    namespace: of every node (default nfs).
    autostart: configure and activate at start-up (default true).
    <node>_params_file: the parameter file of that node (default: the package's own),
        e.g. orchestrator_params_file:=/etc/robot/nfs_orchestrator.yaml.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode

PACKAGE = "nfs_ros"
# executable (= node name) -> respawn: a driver whose process dies (a USB port gone) comes back
NODES = {
    "gyro_driver": True,
    "inclinometer_driver": True,
    "turntable": True,
    "orchestrator": False,
}
RESPAWN_DELAY = 2.0  # s between a driver's exit and its restart


def generate_launch_description() -> LaunchDescription:
    config = Path(get_package_share_directory(PACKAGE)) / "config"
    namespace = LaunchConfiguration("namespace")
    autostart = LaunchConfiguration("autostart")
    actions: list = [
        DeclareLaunchArgument("namespace", default_value="nfs", description="of every node"),
        DeclareLaunchArgument(
            "autostart",
            default_value="true",
            description="configure and activate at start-up (false: a lifecycle manager does)",
        ),
    ]
    for name, respawn in NODES.items():
        actions.append(
            DeclareLaunchArgument(
                f"{name}_params_file",
                default_value=str(config / f"{name}.yaml"),
                description=f"parameter file of {name} (keyed /**/{name})",
            )
        )
        actions.append(
            LifecycleNode(
                package=PACKAGE,
                executable=name,
                name=name,
                namespace=namespace,
                parameters=[LaunchConfiguration(f"{name}_params_file"), {"autostart": autostart}],
                respawn=respawn,
                respawn_delay=RESPAWN_DELAY if respawn else None,
                output="screen",
            )
        )
    return LaunchDescription(actions)
