"""A core Fix expressed for the vehicle's reference axis (CONTRACT.md section 1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from nfs_ros.core.types import Fix, vehicle_azimuths
from nfs_ros.core.units import azimuth_to_yaw_enu


@dataclass(frozen=True)
class VehicleFix:
    """A core Fix expressed for the vehicle's reference axis (boresight applied)."""

    fix: Fix
    azimuth: float  # rad, [0, 2π), vehicle axis, clockwise from true north
    azimuth_alternative: float  # rad or NaN
    yaw_enu: float  # rad, (−π, π]
    roll: float  # rad, platform roll at θ ≈ 0 (the vehicle's, for a level mount)
    pitch: float  # rad
    tilt_variance: float  # rad², of roll and pitch
    stamp: float  # s, end of the last dwell
    duration: float  # s, first move to fix
    dwell_times: tuple[float, ...] = ()  # s, of each dwell used (same order as fix.positions)


def to_vehicle(
    fix: Fix,
    *,
    boresight_offset: float,
    roll: float,
    pitch: float,
    tilt_angle: float = 0.0,
    tilt_variance: float,
    stamp: float,
    duration: float,
    dwell_times: tuple[float, ...] = (),
) -> VehicleFix:
    """Apply the boresight (CONTRACT.md section 1: azimuth = γ0 + boresight_offset) to the
    azimuth and to the tilt alike.

    ``roll`` and ``pitch`` are the platform's, measured at turntable angle ``tilt_angle``; the
    vehicle frame is the platform's at θ = 0 turned by the boresight about the turntable axis,
    so the vehicle's roll and pitch are that same tilt seen from axes turned by
    −(``tilt_angle`` + ``boresight_offset``) (yaw counter-clockwise, azimuth clockwise).
    """
    azimuth, alternative = vehicle_azimuths(fix, boresight_offset)
    vehicle_roll, vehicle_pitch = tilt_in_turned_axes(roll, pitch, -tilt_angle - boresight_offset)
    return VehicleFix(
        fix=fix,
        azimuth=azimuth,
        azimuth_alternative=alternative,
        yaw_enu=float(azimuth_to_yaw_enu(azimuth)),
        roll=vehicle_roll,
        pitch=vehicle_pitch,
        tilt_variance=tilt_variance,
        stamp=stamp,
        duration=duration,
        dwell_times=dwell_times,
    )


def tilt_in_turned_axes(roll: float, pitch: float, yaw: float) -> tuple[float, float]:
    """Roll and pitch (REP-103) of a frame turned by ``yaw`` (rad, counter-clockwise about z)
    from one with ``roll`` and ``pitch``: the up vector is re-expressed, exactly."""
    # up in the first frame, as an accelerometer sees it: (-sin p, sin r cos p, cos r cos p)
    ux, uy, uz = (
        -math.sin(pitch),
        math.sin(roll) * math.cos(pitch),
        math.cos(roll) * math.cos(pitch),
    )
    c, s = math.cos(yaw), math.sin(yaw)
    vx, vy = c * ux + s * uy, -s * ux + c * uy
    return math.atan2(vy, uz), math.atan2(-vx, math.hypot(vy, uz))
