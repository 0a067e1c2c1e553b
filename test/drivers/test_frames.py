"""The nfs frames a robot description ties to base_link (urdf/), and the turntable's joint
states remapped to what robot_state_publisher reads."""

from __future__ import annotations

import threading
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("rclpy")

from driver_harness import Collector
from sensor_msgs.msg import JointState

from nfs_ros.params.specs import (
    GYRO_DRIVER_PARAMS,
    INCLINOMETER_DRIVER_PARAMS,
    ORCHESTRATOR_PARAMS,
    TURNTABLE_PARAMS,
)
from nfs_ros.sim.rig import SimRig
from nfs_ros.sim.world import SimParams

URDF = Path(__file__).resolve().parents[2] / "urdf"
XACRO = "{http://www.ros.org/wiki/xacro}"


def default(specs: Any, name: str) -> str:
    return str(next(spec.default for spec in specs if spec.name == name))


def joints(root: ET.Element) -> dict[str, tuple[str, str, str, str]]:
    """joint name -> (type, parent link, child link, axis)."""
    out = {}
    for joint in root.iter("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        assert parent is not None and child is not None
        axis = joint.find("axis")
        out[joint.attrib["name"]] = (
            joint.attrib["type"],
            parent.attrib["link"],
            child.attrib["link"],
            axis.attrib["xyz"] if axis is not None else "",
        )
    return out


@pytest.mark.parametrize("name", ["nfs_ros.urdf.xacro", "nfs_ros_standalone.urdf"])
def test_urdf_ties_the_driver_frames_to_base_link(name: str) -> None:
    root = ET.parse(URDF / name).getroot()
    tree = joints(root)
    base = "${parent}" if name.endswith(".xacro") else default(ORCHESTRATOR_PARAMS, "frame_id")
    table = default(TURNTABLE_PARAMS, "frame_id")
    platform = default(INCLINOMETER_DRIVER_PARAMS, "frame_id")
    gyro = default(GYRO_DRIVER_PARAMS, "frame_id")
    assert tree["nfs_turntable_mount"][:3] == ("fixed", base, table)
    joint = default(TURNTABLE_PARAMS, "joint_name")
    assert tree[joint] == ("continuous", table, platform, "0 0 1")  # theta, CCW about +z
    assert tree["nfs_gyro_mount"][:3] == ("fixed", platform, gyro)
    gyro_mount = next(j for j in root.iter("joint") if j.attrib["name"] == "nfs_gyro_mount")
    origin = gyro_mount.find("origin")
    assert origin is not None and origin.attrib["rpy"] == "0 0 0"  # sensitive axis = x
    links = {link.attrib["name"] for link in root.iter("link")}
    assert {table, platform, gyro} <= links
    if name.endswith(".xacro"):
        macro = root.find(f"{XACRO}macro")
        assert macro is not None and macro.attrib["name"] == "nfs_north_finder"


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[SimRig]:
    with SimRig(SimParams(), tmp_path) as r:
        yield r


def test_joint_states_remap_to_robot_state_publishers_topic(
    ros_domain_id: int, rig: SimRig
) -> None:
    """`-r turntable/joint_states:=joint_states` (a launch remapping) moves the stream to the
    topic robot_state_publisher subscribes in the namespace, with the URDF's joint name."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from nfs_ros.nodes.turntable import Turntable

    context = Context()
    argv = ["turntable", "--ros-args", "-r", "__ns:=/nfs"]
    argv += ["-r", "turntable/joint_states:=joint_states"]
    rclpy.init(context=context, domain_id=ros_domain_id, args=argv)
    table = Turntable(
        context=context, parameter_overrides=[Parameter("port", value=rig.turntable.path)]
    )
    probe = Node("probe", namespace="nfs", context=context)
    states = Collector(probe, JointState, "/nfs/joint_states")
    executor = MultiThreadedExecutor(context=context)
    executor.add_node(table)
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        assert table.start()
        assert states.wait_for(lambda m: len(m) >= 3)
        assert list(states.messages[-1].name) == [default(TURNTABLE_PARAMS, "joint_name")]
        assert probe.count_publishers("/nfs/turntable/joint_states") == 0
    finally:
        table.destroy_node()
        probe.destroy_node()
        executor.shutdown(timeout_sec=5.0)
        rclpy.try_shutdown(context=context)
