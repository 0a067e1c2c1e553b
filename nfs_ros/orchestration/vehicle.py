"""A core Fix expressed for the vehicle's reference axis (CONTRACT.md section 1)."""

from __future__ import annotations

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
    tilt_variance: float,
    stamp: float,
    duration: float,
    dwell_times: tuple[float, ...] = (),
) -> VehicleFix:
    """Apply the boresight (CONTRACT.md section 1: azimuth = γ0 + boresight_offset)."""
    azimuth, alternative = vehicle_azimuths(fix, boresight_offset)
    return VehicleFix(
        fix=fix,
        azimuth=azimuth,
        azimuth_alternative=alternative,
        yaw_enu=float(azimuth_to_yaw_enu(azimuth)),
        roll=roll,
        pitch=pitch,
        tilt_variance=tilt_variance,
        stamp=stamp,
        duration=duration,
        dwell_times=dwell_times,
    )
