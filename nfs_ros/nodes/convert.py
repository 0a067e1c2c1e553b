"""Plain data <-> ROS messages (sensor_msgs Imu and JointState), CONTRACT.md §2.

The only module of the drivers that builds or reads these message types, so the conventions
(covariance markers, quaternion of roll and pitch) live in one place.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from sensor_msgs.msg import Imu, JointState

from nfs_ros.core.types import joint_motion
from nfs_ros.errors import ConfigError

#: Variance put on the yaw of a tilt-only orientation ("not measured").
UNKNOWN_YAW_VARIANCE = 1e6
#: (rad/s)², of the gyro's unmeasured y and z rates in `gyro/rate` (not measured).
UNMEASURED_RATE_VARIANCE = 1e6


def stamp_from_ns(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds from builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def quaternion_from_roll_pitch(roll: float, pitch: float, yaw: float = 0.0) -> tuple[float, ...]:
    """(x, y, z, w) of the ZYX rotation yaw·pitch·roll."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def roll_pitch_from_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float]:
    """(roll, pitch) of a ZYX quaternion."""
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch


def imu_from_rate(rate: float, variance: float, stamp_ns: int, frame_id: str) -> Imu:
    """``gyro/rate``: rate about the sensitive axis in angular_velocity.x, rad/s.

    Raises:
        ConfigError: rate or variance not finite, or variance negative.
    """
    if not math.isfinite(rate) or not math.isfinite(variance) or variance < 0:
        raise ConfigError(f"gyro rate {rate} / variance {variance} must be finite, variance >= 0")
    msg = Imu()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.angular_velocity.x = rate
    cov = [0.0] * 9
    cov[0] = variance
    # y and z are not measured (one sensitive axis): their zeros carry no information, and a
    # generic consumer must not fuse them (REP-145: unknown elements get a large variance)
    cov[4] = cov[8] = UNMEASURED_RATE_VARIANCE
    msg.angular_velocity_covariance = cov
    msg.orientation_covariance[0] = -1.0
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


class RateMessage:
    """One reusable ``gyro/rate`` message for a stream of samples (no allocation per sample).

    ``publish`` copies the message into the middleware, so refilling the same object for the
    next sample is safe; at 1 kHz this saves the construction of a fresh Imu (about 12 µs).
    """

    def __init__(self, variance: float, frame_id: str) -> None:
        """Fill the constant fields (covariances, frame_id).

        Raises:
            ConfigError: variance not finite or negative.
        """
        self.msg = imu_from_rate(0.0, variance, 0, frame_id)
        self._stamp = self.msg.header.stamp
        self._rate = self.msg.angular_velocity

    def fill(self, rate: float, stamp_ns: int) -> Imu:
        """The message with ``rate`` rad/s and the stamp set (rate must be finite)."""
        self._stamp.sec, self._stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        self._rate.x = rate
        return self.msg


def rate_from_imu(msg: Imu) -> tuple[int, float, float]:
    """(stamp ns, rate rad/s, per-sample variance) of a ``gyro/rate`` message."""
    return (
        ns_from_stamp(msg.header.stamp),
        msg.angular_velocity.x,
        msg.angular_velocity_covariance[0],
    )


def imu_from_tilt(
    roll: float,
    pitch: float,
    roll_variance: float,
    pitch_variance: float,
    stamp_ns: int,
    frame_id: str,
) -> Imu:
    """``inclinometer/tilt``: orientation of roll and pitch (yaw 0, its variance large).

    Raises:
        ConfigError: an input is not finite.
    """
    values = (roll, pitch, roll_variance, pitch_variance)
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"tilt {values} must be finite")
    msg = Imu()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    x, y, z, w = quaternion_from_roll_pitch(roll, pitch)
    msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w = x, y, z, w
    cov = [0.0] * 9
    cov[0], cov[4], cov[8] = roll_variance, pitch_variance, UNKNOWN_YAW_VARIANCE
    msg.orientation_covariance = cov
    msg.angular_velocity_covariance[0] = -1.0
    msg.linear_acceleration_covariance[0] = -1.0
    return msg


def tilt_from_imu(msg: Imu) -> tuple[int, float, float]:
    """(stamp ns, roll, pitch) of an ``inclinometer/tilt`` message."""
    o = msg.orientation
    roll, pitch = roll_pitch_from_quaternion(o.x, o.y, o.z, o.w)
    return ns_from_stamp(msg.header.stamp), roll, pitch


def joint_state(
    name: str, position: float, stamp_ns: int, velocity: float | None = None
) -> JointState:
    """``turntable/joint_states``: one joint at ``position`` rad (velocity rad/s if known)."""
    msg = JointState()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.name = [name]
    msg.position = [float(position)]
    if velocity is not None:
        msg.velocity = [float(velocity)]
    return msg


def motion_from_joint_state(msg: JointState, index: int = 0) -> int:
    """What joint ``index``'s velocity says of the turntable controller
    (nfs_ros.core.types.joint_motion: at rest, in motion, unknown when there is none)."""
    return joint_motion(float(msg.velocity[index]) if len(msg.velocity) > index else None)
