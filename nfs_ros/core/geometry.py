"""The 3-D frames of the north finder and the base normal estimated from the inclinometer.

Frames (docs/core.md): world ENU; the base (vehicle) frame B with attitude
R_WB = Rz(π/2 − γ0)·Ry(p0)·Rx(r0) (ZYX yaw, pitch, roll), so γ0 is the azimuth of the horizontal
projection of the base x axis, clockwise from north; the turntable turns the platform about the
base z axis (the base normal, tilted with the base): R_WP(θ) = R_WB·Rz(θ); the gyro's sensitive
axis is the platform x axis; the inclinometer reports the platform's ZYX roll and pitch.

The base normal is carried as the up vector u_B = R_WBᵀ·e_z expressed in B. At turntable angle θ
the inclinometer sees u_P = Rz(θ)ᵀ·u_B plus its own bias, which is fixed in the platform frame;
with readings at several angles both separate (the horizontal components are linear in them).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: Floor of a tilt-reading variance (rad²): keeps noise-free data solvable.
_MIN_TILT_VARIANCE = 1e-20


def up_vector(roll: Array | float, pitch: Array | float) -> Array:
    """Up (−gravity) in a frame of ZYX roll r, pitch p: (−sin p, sin r·cos p, cos r·cos p)."""
    r = np.asarray(roll, dtype=float)
    p = np.asarray(pitch, dtype=float)
    return np.stack([-np.sin(p), np.sin(r) * np.cos(p), np.cos(r) * np.cos(p)], axis=-1)


def tilt_of(up_xy: Array) -> tuple[Array, Array]:
    """ZYX (roll, pitch) of a frame whose up vector has these horizontal components (…, 2)."""
    x, y = up_xy[..., 0], up_xy[..., 1]
    z = np.sqrt(np.clip(1.0 - x * x - y * y, 0.0, None))
    return np.arctan2(y, z), -np.arcsin(np.clip(x, -1.0, 1.0))


def axis_in_level(
    theta: Array | float, base_roll: Array | float, base_pitch: Array | float
) -> Array:
    """The sensitive axis at turntable angle θ in the yawed level frame (…, 3).

    That frame has x along the horizontal projection of the base x axis, y to its left, z up:
    q = Ry(p0)·Rx(r0)·(cos θ, sin θ, 0). q_z is the sine of the axis elevation.
    """
    th = np.asarray(theta, dtype=float)
    r = np.asarray(base_roll, dtype=float)
    p = np.asarray(base_pitch, dtype=float)
    ct, st = np.cos(th), np.sin(th)
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    return np.stack([cp * ct + sp * sr * st, cr * st, -sp * ct + cp * sr * st], axis=-1)


def axis_in_level_derivatives(
    theta: Array | float, base_roll: Array | float, base_pitch: Array | float
) -> tuple[Array, Array, Array]:
    """∂q/∂θ, ∂q/∂r0, ∂q/∂p0 of :func:`axis_in_level` (each …, 3), analytic."""
    th = np.asarray(theta, dtype=float)
    r = np.asarray(base_roll, dtype=float)
    p = np.asarray(base_pitch, dtype=float)
    ct, st = np.cos(th), np.sin(th)
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    zero = np.zeros(np.broadcast(th, r, p).shape)
    d_theta = np.stack([-cp * st + sp * sr * ct, cr * ct, sp * st + cp * sr * ct], axis=-1)
    d_roll = np.stack([sp * cr * st, -sr * st, cp * cr * st], axis=-1)
    d_pitch = np.stack([-sp * ct + cp * sr * st, zero, -cp * ct - sp * sr * st], axis=-1)
    return d_theta, d_roll, d_pitch


def tilt_of_jacobian(up_xy: Array) -> Array:
    """∂(roll, pitch)/∂(up_x, up_y) of :func:`tilt_of` (…, 2, 2), analytic."""
    x, y = up_xy[..., 0], up_xy[..., 1]
    z = np.sqrt(np.clip(1.0 - x * x - y * y, 1e-300, None))
    out = np.zeros((*np.shape(x), 2, 2))
    out[..., 0, 0] = x * y / (z * (y * y + z * z))
    out[..., 0, 1] = 1.0 / z
    out[..., 1, 0] = -1.0 / np.sqrt(np.clip(1.0 - x * x, 1e-300, None))
    return out


def vehicle_azimuth(
    gamma0: Array | float, boresight: Array | float, base_roll: Array | float,
    base_pitch: Array | float,
) -> Array:
    """Azimuth of the vehicle axis (rad, [0, 2π)): the base x axis turned by the boresight
    about the base normal (clockwise seen from above, as azimuths turn), then projected on the
    horizontal (ZYX yaw). On a level base it is γ0 + boresight; on a tilted one the turn about
    the tilted normal is not a turn of the horizontal projection by the same angle."""
    q = axis_in_level(-np.asarray(boresight, dtype=float), base_roll, base_pitch)
    az = np.asarray(gamma0, dtype=float) - np.arctan2(q[..., 1], q[..., 0])
    return np.asarray(np.mod(az, 2 * np.pi))


@dataclass(frozen=True)
class BaseNormal:
    """Base normal of R fixes from their inclinometer readings (arrays over the fixes).

    Attributes:
        up_xy: horizontal components of the up vector in the base frame (R, 2).
        covariance: their covariance (R, 2, 2), reading noise and the bias prior included.
        bias_xy: the inclinometer bias estimated with it, as an up-vector offset (R, 2).
    """

    up_xy: Array
    covariance: Array
    bias_xy: Array

    @property
    def roll(self) -> Array:
        """ZYX roll of the base (= the platform at θ = 0), rad."""
        return tilt_of(self.up_xy)[0]

    @property
    def pitch(self) -> Array:
        """ZYX pitch of the base, rad."""
        return tilt_of(self.up_xy)[1]


def rotate_xy(v: Array, angle: Array) -> Array:
    """Rotate the (…, 2) vectors by ``angle`` (…) counter-clockwise."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def estimate_base_normal(
    theta: Array,
    roll: Array,
    pitch: Array,
    roll_variance: Array,
    pitch_variance: Array,
    bias_sigma: float,
) -> BaseNormal:
    """Base normal and inclinometer bias from the mean readings of every dwell (R, n arrays).

    Least squares of m_i = Rz(θ_i)ᵀ·u_B + β over the dwells (m_i the horizontal components of the
    measured up vector, β the inclinometer bias), with the prior β ~ N(0, bias_sigma²) per axis:
    opposite positions determine β exactly, a single angle falls back on the prior.

    Args:
        theta: encoder angle of each dwell (rad).
        roll, pitch: mean platform roll and pitch of each dwell (rad).
        roll_variance, pitch_variance: variance of each mean reading (rad²), > 0.
        bias_sigma: 1σ prior of the inclinometer bias per axis (rad); 0 = no bias.
    """
    m = up_vector(roll, pitch)[..., :2]
    # x = −sin p follows pitch, y = sin r·cos p follows roll (to first order)
    wx = 1.0 / np.maximum(pitch_variance, _MIN_TILT_VARIANCE)
    wy = 1.0 / np.maximum(roll_variance, _MIN_TILT_VARIANCE)
    c, s = np.cos(theta), np.sin(theta)
    # rows of A_i (2 × 4): [Rz(θ)ᵀ | I]: x row (c, s, 1, 0), y row (−s, c, 0, 1)
    ax = np.stack([c, s, np.ones_like(c), np.zeros_like(c)], axis=-1)
    ay = np.stack([-s, c, np.zeros_like(c), np.ones_like(c)], axis=-1)
    normal = np.einsum("rni,rnj->rij", ax * wx[..., None], ax) + np.einsum(
        "rni,rnj->rij", ay * wy[..., None], ay
    )
    rhs = np.einsum("rni,rn->ri", ax * wx[..., None], m[..., 0]) + np.einsum(
        "rni,rn->ri", ay * wy[..., None], m[..., 1]
    )
    if bias_sigma > 0.0:
        normal = normal + np.diag([0.0, 0.0, 1.0, 1.0]) / bias_sigma**2
        cov = np.linalg.inv(normal)
        sol = np.einsum("rij,rj->ri", cov, rhs)
        return BaseNormal(sol[:, :2], cov[:, :2, :2], sol[:, 2:])
    cov = np.linalg.inv(normal[:, :2, :2])
    sol = np.einsum("rij,rj->ri", cov, rhs[:, :2])
    return BaseNormal(sol, cov, np.zeros_like(sol))
