"""Plain core results <-> nfs_interfaces / sensor_msgs / geometry_msgs messages.

The only place that knows both sides: the orchestrator publishes what these build, and tests
check the conventions of CONTRACT.md section 1 here once.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseWithCovarianceStamped, Quaternion
from nfs_interfaces.msg import NorthFix
from sensor_msgs.msg import Imu

from nfs_ros.nodes.convert import quaternion_from_roll_pitch
from nfs_ros.orchestration.vehicle import VehicleFix

#: Variance reported for what is not measured (position of the pose, a yaw-free tilt).
UNKNOWN_VARIANCE = 1e6


def stamp_to_time(seconds: float) -> Time:
    """Seconds (float) to builtin_interfaces/Time."""
    sec = math.floor(seconds)
    nanosec = round((seconds - sec) * 1e9)
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=int(nanosec))


def quaternion_from_rpy(roll: float, pitch: float, yaw: float) -> Quaternion:
    """REP-103 roll-pitch-yaw (fixed axes x, y, z) to a quaternion."""
    x, y, z, w = quaternion_from_roll_pitch(roll, pitch, yaw)
    return Quaternion(x=x, y=y, z=z, w=w)


def fuseable(vehicle: VehicleFix) -> str:
    """Why the fix must not reach a filter as a unimodal Gaussian (ambiguous, unreliable), or ''.

    `heading` carries every fix with its flags; `heading/imu` and `heading/pose` only these.
    """
    fix = vehicle.fix
    if fix.ambiguous:
        return "ambiguous (mirror solution possible)"
    if not fix.reliable:
        return f"flagged unreliable: {fix.warning}"
    return ""


def north_fix_message(vehicle: VehicleFix, frame_id: str) -> NorthFix:
    """The `heading` message."""
    fix = vehicle.fix
    msg = NorthFix()
    msg.header.stamp = stamp_to_time(vehicle.stamp)
    msg.header.frame_id = frame_id
    msg.azimuth = vehicle.azimuth
    msg.variance = fix.variance
    msg.yaw_enu = vehicle.yaw_enu
    msg.latitude = fix.latitude
    msg.scheme = fix.scheme
    msg.ambiguous = fix.ambiguous
    msg.azimuth_alternative = vehicle.azimuth_alternative
    msg.variance_noise = fix.budget["noise"]
    msg.variance_drift = fix.budget["drift"]
    msg.variance_scale_factor = fix.budget["scale_factor"]
    msg.variance_tilt = fix.budget["tilt"]
    msg.variance_indexing = fix.budget["indexing"]
    msg.variance_latitude = fix.budget["latitude"]
    msg.gyro_bias = fix.gyro_bias
    msg.duration = vehicle.duration
    msg.positions = [float(a) for a in fix.positions]
    msg.dwell_times = [float(t) for t in vehicle.dwell_times]
    msg.measuring_time = fix.measuring_time
    msg.reliable = fix.reliable
    msg.warning = fix.warning
    return msg


def heading_imu_message(vehicle: VehicleFix, frame_id: str) -> Imu:
    """The `heading/imu` message for robot_localization: the vehicle's orientation relative to
    ENU (REP-145: an IMU's orientation is world-referenced, its frame_id the body's), with
    its covariance; angular velocity and acceleration marked not measured."""
    msg = Imu()
    msg.header.stamp = stamp_to_time(vehicle.stamp)
    msg.header.frame_id = frame_id
    msg.orientation = quaternion_from_rpy(vehicle.roll, vehicle.pitch, vehicle.yaw_enu)
    covariance = [0.0] * 9
    covariance[0] = covariance[4] = max(vehicle.tilt_variance, 1e-12)
    covariance[8] = vehicle.fix.variance
    msg.orientation_covariance = covariance
    msg.angular_velocity_covariance[0] = -1.0  # not measured
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def heading_pose_message(vehicle: VehicleFix, world_frame_id: str) -> PoseWithCovarianceStamped:
    """The `heading/pose` message: the vehicle's orientation as above, expressed in the
    world-fixed ENU-aligned frame ``world_frame_id`` (REP-105: `map`); position unknown."""
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = stamp_to_time(vehicle.stamp)
    msg.header.frame_id = world_frame_id
    msg.pose.pose.orientation = quaternion_from_rpy(vehicle.roll, vehicle.pitch, vehicle.yaw_enu)
    covariance = [0.0] * 36
    for i in (0, 7, 14):
        covariance[i] = UNKNOWN_VARIANCE
    covariance[21] = covariance[28] = max(vehicle.tilt_variance, 1e-12)
    covariance[35] = vehicle.fix.variance
    msg.pose.covariance = covariance
    return msg


def north_fix_summary(msg: NorthFix) -> dict[str, object]:
    """A NorthFix as the JSON object of CONTRACT.md section 5 (degrees, 1σ per source)."""
    budget = {
        key: math.degrees(math.sqrt(max(getattr(msg, f"variance_{key}"), 0.0)))
        for key in ("noise", "drift", "scale_factor", "tilt", "indexing", "latitude")
    }
    return {
        "azimuth_deg": math.degrees(msg.azimuth),
        "sigma_deg": math.degrees(math.sqrt(msg.variance)),
        "yaw_enu_deg": math.degrees(msg.yaw_enu),
        "scheme": msg.scheme,
        "ambiguous": bool(msg.ambiguous),
        "azimuth_alternative_deg": (
            math.degrees(msg.azimuth_alternative) if msg.ambiguous else None
        ),
        "latitude_deg": math.degrees(msg.latitude),
        "positions_deg": [math.degrees(a) for a in msg.positions],
        "budget_deg": budget,
        "gyro_bias_deg_per_h": math.degrees(msg.gyro_bias) * 3600.0,
        "measuring_time_s": msg.measuring_time,
        "duration_s": msg.duration,
        "reliable": bool(msg.reliable),
        "warning": msg.warning,
        "stamp": msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
    }


def format_fix(summary: dict[str, object]) -> str:
    """One human line of a fix summary."""
    text = (
        f"heading {summary['azimuth_deg']:.3f} deg +- {summary['sigma_deg']:.3f} deg (1 sigma), "
        f"{summary['scheme']}, latitude {summary['latitude_deg']:.4f} deg"
    )
    if summary["ambiguous"]:
        text += f"; AMBIGUOUS, mirror solution {summary['azimuth_alternative_deg']:.3f} deg"
    if not summary["reliable"]:
        text += f"; flagged: {summary['warning']}"
    ended = summary.get("stop_reason")
    if ended and ended != "plan":  # a fix on demand: what ended its measuring
        text += f"; ended by {ended}"
    return text
