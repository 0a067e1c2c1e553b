"""What the orchestrator publishes, in REP-103/105/145 terms: frames, covariance markers, the
boresight on the whole orientation, and no ambiguous or unreliable fix for a filter to fuse."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest

pytest.importorskip("rclpy")

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.types import BUDGET_KEYS, Fix
from nfs_ros.orchestration.vehicle import VehicleFix, to_vehicle

VARIANCE = math.radians(0.1) ** 2


def make_fix(azimuth: float, **changes: Any) -> Fix:
    fix = Fix(
        azimuth=azimuth,
        variance=VARIANCE,
        budget={key: VARIANCE / len(BUDGET_KEYS) for key in BUDGET_KEYS},
        gyro_bias=0.0,
        scheme="four_position",
        latitude=math.radians(45.0),
        ambiguous=False,
        azimuth_alternative=math.nan,
        positions=(0.0, math.pi / 2, math.pi, 3 * math.pi / 2),
        measuring_time=120.0,
        reliable=True,
        warning="",
    )
    return replace(fix, **changes)


def vehicle(fix: Fix, *, boresight: float = 0.0, roll: float = 0.0, pitch: float = 0.0,
            tilt_angle: float = 0.0, stamp: float = 100.0) -> VehicleFix:  # fmt: skip
    return to_vehicle(
        fix, boresight_offset=boresight, roll=roll, pitch=pitch, tilt_angle=tilt_angle,
        tilt_variance=1e-8, stamp=stamp, duration=130.0,
    )  # fmt: skip


def rotate(q: Any, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """v (body) rotated by the unit quaternion q into the world (ENU) frame."""
    w, x, y, z = q.w, q.x, q.y, q.z
    matrix = (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )
    a, b, c = (sum(row[i] * v[i] for i in range(3)) for row in matrix)
    return a, b, c


def test_boresight_turns_the_tilt_with_the_heading() -> None:
    """Vehicle axis 90 deg clockwise of the sensitive axis, platform pitched nose-down by p:
    the vehicle's x axis (the platform's -y) stays level and points at the vehicle azimuth; its
    y axis (the platform's x) dips by p. Geometry, not the code's formula."""
    from nfs_ros.nodes.fix_messages import heading_imu_message

    gamma0, p = math.radians(30.0), math.radians(2.0)
    msg = heading_imu_message(vehicle(make_fix(gamma0), boresight=math.pi / 2, pitch=p), "bl")
    x_world = rotate(msg.orientation, (1.0, 0.0, 0.0))
    y_world = rotate(msg.orientation, (0.0, 1.0, 0.0))
    assert x_world[2] == pytest.approx(0.0, abs=1e-12)
    azimuth = math.atan2(x_world[0], x_world[1])  # ENU: clockwise from north = atan2(e, n)
    assert math.degrees(azimuth) == pytest.approx(120.0, abs=1e-9)
    assert y_world[2] == pytest.approx(-math.sin(p), abs=1e-12)
    assert msg.orientation_covariance[8] == pytest.approx(VARIANCE)
    assert msg.header.frame_id == "bl"


def test_tilt_measured_at_another_turntable_angle_is_turned_back() -> None:
    """Roll r seen at theta = 90 deg is, at theta = 0 (boresight 0), a pitch: the platform's
    +y at 90 deg is the -x direction at 0 (right-hand: left side up -> nose down)."""
    r = math.radians(1.5)
    turned = vehicle(make_fix(0.3), roll=r, tilt_angle=math.pi / 2)
    assert turned.roll == pytest.approx(0.0, abs=1e-12)
    assert turned.pitch == pytest.approx(r, abs=1e-12)


def test_frames_and_not_measured_markers() -> None:
    from nfs_ros.nodes.convert import imu_from_rate
    from nfs_ros.nodes.fix_messages import heading_imu_message, heading_pose_message

    config = OrchestratorConfig.from_mapping({})
    assert config.world_frame_id == "map" and config.frame_id == "base_link"
    fix = vehicle(make_fix(1.0))
    pose = heading_pose_message(fix, config.world_frame_id)
    assert pose.header.frame_id == "map"
    assert pose.pose.covariance[35] == pytest.approx(VARIANCE)
    assert min(pose.pose.covariance[i] for i in (0, 7, 14)) >= 1e3  # position unknown
    imu = heading_imu_message(fix, config.frame_id)
    assert imu.angular_velocity_covariance[0] == -1 and imu.linear_acceleration_covariance[0] == -1
    rate = imu_from_rate(7e-5, 1e-12, 0, "nfs_gyro")
    assert rate.angular_velocity_covariance[0] == 1e-12
    assert min(rate.angular_velocity_covariance[4], rate.angular_velocity_covariance[8]) >= 1e3
    assert rate.orientation_covariance[0] == -1 and rate.linear_acceleration_covariance[0] == -1


def test_ambiguous_or_unreliable_fixes_reach_heading_only(ros_context: Any) -> None:
    """Published through real DDS: `heading` gets every fix with its flags; `heading/imu` and
    `heading/pose` only the fuseable one (the last of three)."""
    from geometry_msgs.msg import PoseWithCovarianceStamped
    from nfs_interfaces.msg import NorthFix
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import Imu

    from nfs_ros.nodes.qos import LATCHED_QOS
    from nfs_ros.orchestration.outputs import FixOutputs
    from nfs_ros.orchestration.requests import FixRequest
    from nfs_ros.orchestration.run import FixRun

    node = Node("orchestrator", namespace="nfs", context=ros_context)
    probe = Node("probe", namespace="nfs", context=ros_context)
    outputs = FixOutputs(node, ReentrantCallbackGroup())
    got: dict[str, list[Any]] = {"heading": [], "heading/imu": [], "heading/pose": []}
    types = {"heading": NorthFix, "heading/imu": Imu, "heading/pose": PoseWithCovarianceStamped}
    # the publishers' QoS with a deeper history: every message a topic gets is kept
    keep_all = QoSProfile(
        depth=10,
        reliability=LATCHED_QOS.reliability,
        durability=LATCHED_QOS.durability,
    )
    for topic, msg_type in types.items():
        probe.create_subscription(msg_type, topic, got[topic].append, keep_all)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(probe)

    def spin_until(predicate: Any, what: str) -> None:
        for _ in range(200):
            if predicate():
                return
            executor.spin_once(timeout_sec=0.05)
        pytest.fail(f"timed out waiting for {what}")

    try:
        spin_until(
            lambda: all(node.count_subscribers(f"/nfs/{t}") == 1 for t in types), "matching"
        )
        run = FixRun(
            OrchestratorConfig.from_mapping({"record": False}),
            FixRequest("four_position", 30.0, 0.8, "request"),
        )
        fixes = [
            make_fix(1.0, ambiguous=True, azimuth_alternative=2.0),
            make_fix(1.1, reliable=False, warning="first-order model fails near 0"),
            make_fix(1.2),
        ]
        for stamp, fix in enumerate(fixes, start=1):
            outputs.publish_fix(vehicle(fix, stamp=float(stamp)), run)
            spin_until(lambda n=stamp: len(got["heading"]) == n, f"heading {stamp}")
        spin_until(lambda: got["heading/imu"] and got["heading/pose"], "the fuseable fix")
        assert [m.ambiguous for m in got["heading"]] == [True, False, False]
        assert [m.reliable for m in got["heading"]] == [True, False, True]
        assert [m.header.stamp.sec for m in got["heading/imu"]] == [3]
        assert [m.header.stamp.sec for m in got["heading/pose"]] == [3]
        assert got["heading/pose"][0].header.frame_id == "map"
    finally:
        outputs.destroy()
        node.destroy_node()
        probe.destroy_node()
