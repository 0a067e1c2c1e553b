"""Frames and rotations of the simulated world (CONTRACT.md §1), built from rotation matrices.

World frame W: local ENU (x east, y north, z up). Body frames are REP-103 FLU (x forward, y
left, z up). Attitudes are intrinsic ZYX: R = Rz(yaw)·Ry(pitch)·Rx(roll), so that
v_W = R·v_body; yaw is ENU (counter-clockwise from east) and the azimuth of a heading is
π/2 − yaw (clockwise from north). Pitch is positive nose down (REP-103), so the elevation of
the body x axis is −pitch.

Vectors are tuples of three arrays (x, y, z) that broadcast against each other, so a field of
many samples and many runs is rotated element by element without building 3×3 matrices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.core.units import EARTH_RATE

Array = NDArray[np.float64]
Vec = tuple[Array, Array, Array]


def vec(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> Vec:
    """A vector field from its components (broadcast to one shape)."""
    bx, by, bz = np.broadcast_arrays(
        np.asarray(x, dtype=float), np.asarray(y, dtype=float), np.asarray(z, dtype=float)
    )
    return bx, by, bz


def rot_x(v: Vec, angle: ArrayLike) -> Vec:
    """Rx(angle)·v (right-handed, about x)."""
    c, s = np.cos(angle), np.sin(angle)
    return vec(v[0], c * v[1] - s * v[2], s * v[1] + c * v[2])


def rot_y(v: Vec, angle: ArrayLike) -> Vec:
    """Ry(angle)·v (right-handed, about y)."""
    c, s = np.cos(angle), np.sin(angle)
    return vec(c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2])


def rot_z(v: Vec, angle: ArrayLike) -> Vec:
    """Rz(angle)·v (right-handed, about z)."""
    c, s = np.cos(angle), np.sin(angle)
    return vec(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])


def matrix_zyx(yaw: float, pitch: float, roll: float) -> Array:
    """The 3×3 matrix Rz(yaw)·Ry(pitch)·Rx(roll) (for tests and one-off geometry)."""
    cols = [rot_z(rot_y(rot_x(e, roll), pitch), yaw) for e in _UNIT]
    return np.array([[float(c[i]) for c in cols] for i in range(3)])


_UNIT: tuple[Vec, Vec, Vec] = (vec(1, 0, 0), vec(0, 1, 0), vec(0, 0, 1))


def dot(a: Vec, b: Vec) -> Array:
    """Component-wise dot product of two vector fields."""
    return np.asarray(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def earth_rate_enu(latitude: ArrayLike) -> Vec:
    """The Earth's rotation vector in ENU at geodetic latitude φ, rad/s: Ω·(0, cos φ, sin φ)."""
    phi = np.asarray(latitude, dtype=float)
    return vec(np.zeros_like(phi), EARTH_RATE * np.cos(phi), EARTH_RATE * np.sin(phi))


def enu_yaw(azimuth: ArrayLike) -> Array:
    """ENU yaw (CCW from east) of a heading given as azimuth (clockwise from north)."""
    return np.asarray(math.pi / 2 - np.asarray(azimuth, dtype=float))


def azimuth_of(v: Vec) -> Array:
    """Azimuth (clockwise from north, [0, 2π)) of the horizontal projection of an ENU vector."""
    return np.asarray(np.mod(np.arctan2(v[0], v[1]), 2 * math.pi))


def elevation_of(v: Vec) -> Array:
    """Elevation (rad, positive up) of an ENU vector."""
    return np.asarray(np.arctan2(v[2], np.hypot(v[0], v[1])))


def roll_pitch_from_up(up: Vec) -> tuple[Array, Array]:
    """ZYX roll and pitch of a body frame from the world's up vector expressed in that frame.

    For R = Rz·Ry(p)·Rx(r), Rᵀ·e_z = (−sin p, sin r·cos p, cos r·cos p): what a resting
    accelerometer triad measures (the specific force points up).
    """
    return (
        np.asarray(np.arctan2(up[1], up[2])),
        np.asarray(np.arctan2(-up[0], np.hypot(up[1], up[2]))),
    )
