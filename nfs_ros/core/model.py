"""The measurement model (exact on a tilted base) and the statistics of the drifting bias.

The Earth rate sensed by the gyro at turntable angle θ, with the base attitude of
core.geometry (heading γ0, base roll r0 and pitch p0), is exactly

    ω(θ) = a(θ)·cos γ0 + b(θ)·sin γ0 + c(θ),
    (a, b, c) = Ω·(cos φ·q_x, cos φ·q_y, sin φ·q_z),  q = geometry.axis_in_level(θ, r0, p0),

because the Earth rate in the yawed level frame is Ω·(cos φ·cos γ0, cos φ·sin γ0, sin φ).
A gyro axis tilted out of the turntable plane only adds a constant (it enters the bias).

Bias instability is represented everywhere (simulation *and* covariance) by the same bank of
first-order Gauss–Markov processes whose summed spectrum approximates flicker noise
S(f) = B²/(2π f) between 1/(2π τ_max) and 1/(2π τ_min); its Allan deviation is flat at
≈ 0.664·B (IEEE Std 952) for τ_min ≲ τ ≲ τ_max/5.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.core.geometry import (
    axis_in_level,
    axis_in_level_derivatives,
    tilt_of,
    tilt_of_jacobian,
)
from nfs_ros.core.units import EARTH_RATE

FloatOrArray = float | NDArray[np.float64]

#: Default band of the flicker approximation (s); see flicker_bank.
FLICKER_TAU_MIN = 0.1
FLICKER_TAU_MAX = 5.0e4
FLICKER_PER_DECADE = 3
#: Allan deviation floor of flicker noise per unit bias instability, √(2 ln 2 / π).
FLICKER_ALLAN_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)


def rate_coefficients(
    theta: ArrayLike, latitude: ArrayLike, base_roll: ArrayLike, base_pitch: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(a, b, c) with sensed Earth rate a·cos γ0 + b·sin γ0 + c at θ (rad/s), exact in 3-D.

    Args broadcast: θ (rad, CCW encoder angle), latitude φ, base roll r0 and pitch p0 (rad, the
    platform's ZYX roll and pitch at θ = 0).
    """
    q = axis_in_level(np.asarray(theta), np.asarray(base_roll), np.asarray(base_pitch))
    phi = np.asarray(latitude, dtype=float)
    h = EARTH_RATE * np.cos(phi)
    return h * q[..., 0], h * q[..., 1], EARTH_RATE * np.sin(phi) * q[..., 2]


def rate_sensitivities(
    theta: NDArray[np.float64],
    up_xy: NDArray[np.float64],
    latitude: NDArray[np.float64],
    gamma0: NDArray[np.float64],
) -> dict[str, NDArray[np.float64]]:
    """Analytic derivatives of the sensed Earth rate ω = a·cos γ0 + b·sin γ0 + c of R fixes'
    dwells (θ: (R, n); base up vector (R, 2); φ, γ0: (R,)), each (R, n) unless noted:

    - ``gamma0``, ``latitude``, ``theta`` (dwell i's rate by its own θ_i);
    - ``up``: (R, n, 2), by the base up vector's horizontal components (through the base roll
      and pitch, core.geometry.tilt_of).

    Exact where central differences lose digits to cancellation (sources whose first-order
    effect nearly vanishes for a balanced schedule).
    """
    roll, pitch = tilt_of(up_xy)
    r, p = roll[:, None], pitch[:, None]
    q = axis_in_level(theta, r, p)
    d_theta, d_roll, d_pitch = axis_in_level_derivatives(theta, r, p)
    phi = latitude[:, None]
    cg, sg = np.cos(gamma0)[:, None], np.sin(gamma0)[:, None]
    horizontal, vertical = EARTH_RATE * np.cos(phi), EARTH_RATE * np.sin(phi)

    def rate_of(dq: NDArray[np.float64]) -> NDArray[np.float64]:
        return horizontal * (dq[..., 0] * cg + dq[..., 1] * sg) + vertical * dq[..., 2]

    jacobian = tilt_of_jacobian(up_xy)  # (R, 2 roll/pitch, 2 x/y)
    by_roll, by_pitch = rate_of(d_roll), rate_of(d_pitch)
    up = by_roll[..., None] * jacobian[:, None, 0] + by_pitch[..., None] * jacobian[:, None, 1]
    return {
        "gamma0": horizontal * (q[..., 1] * cg - q[..., 0] * sg),
        "latitude": vertical * -(q[..., 0] * cg + q[..., 1] * sg) + horizontal * q[..., 2],
        "theta": rate_of(d_theta),
        "up": up,
    }


def sensed_earth_rate(
    gamma0: ArrayLike,
    theta: ArrayLike,
    latitude: ArrayLike,
    alpha: ArrayLike,
    scale_error: ArrayLike = 0.0,
) -> FloatOrArray:
    """Earth rate seen by the sensitive axis: CONTRACT.md §1's small-tilt form (the axis
    azimuth taken as γ0 − θ, α its elevation). The estimator uses rate_coefficients instead.

    Args:
        gamma0: azimuth of the axis at θ = 0, clockwise from true north (rad).
        theta: turntable angle, counter-clockwise (rad).
        latitude: geodetic latitude φ (rad).
        alpha: elevation of the sensitive axis, positive up (rad).
        scale_error: scale-factor error s (fraction).

    Returns:
        (1+s)·Ω·(cos φ·cos α·cos(γ0 − θ) + sin φ·sin α) in rad/s.
    """
    g, th, phi, a, s = (
        np.asarray(v, dtype=float) for v in (gamma0, theta, latitude, alpha, scale_error)
    )
    r = (
        (1.0 + s)
        * EARTH_RATE
        * (np.cos(phi) * np.cos(a) * np.cos(g - th) + np.sin(phi) * np.sin(a))
    )
    return float(r) if r.ndim == 0 else r


def axis_elevation(roll: ArrayLike, pitch: ArrayLike) -> FloatOrArray:
    """Elevation α of the sensitive (x) axis from the platform roll/pitch: α = −pitch."""
    del roll  # the x axis elevation does not depend on the roll about x
    a = -np.asarray(pitch, dtype=float)
    return float(a) if a.ndim == 0 else a


def flicker_bank(
    bias_instability: float,
    tau_min: float = FLICKER_TAU_MIN,
    tau_max: float = FLICKER_TAU_MAX,
    per_decade: int = FLICKER_PER_DECADE,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss–Markov bank approximating flicker noise of bias instability B (rad/s).

    Correlation times are log-spaced, at least ``per_decade`` per decade; each process has
    variance σ_k² = B²·Δ/π with Δ = ln(τ_{k+1}/τ_k) the spacing the taus actually have (the
    count is rounded up, so Δ ≤ ln 10 / per_decade). A process's one-sided PSD is
    4σ²τ/(1 + (2πfτ)²); σ²/Δ per unit of ln τ sums to (σ²/Δ)/f, so the bank's one-sided PSD is
    B²/(πf) (two-sided B²/(2πf)) and its Allan floor √(2 ln 2/π)·B (IEEE Std 952).

    Returns:
        (taus, sigmas) in s and rad/s; empty arrays when B = 0.
    """
    if bias_instability <= 0.0:
        return np.zeros(0), np.zeros(0)
    count = math.ceil(per_decade * math.log10(tau_max / tau_min)) + 1
    taus = np.logspace(math.log10(tau_min), math.log10(tau_max), count)
    delta = math.log(tau_max / tau_min) / (count - 1)
    sigmas = np.full(count, bias_instability * math.sqrt(delta / math.pi))
    return taus, sigmas


def _exp_kernel_integral(x: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
    ax = np.abs(x)
    return tau * tau * (np.exp(-ax / tau) + ax / tau - 1.0)


def _double_integral(
    a: NDArray[np.float64], b: NDArray[np.float64], h: object
) -> NDArray[np.float64]:
    """∫_{a_i}^{b_i} ∫_{a_j}^{b_j} k(t − s) ds dt for a kernel with H'' = k (H given as h)."""
    fn = h  # callable H
    ai, aj = a[:, None], a[None, :]
    bi, bj = b[:, None], b[None, :]
    return fn(bi - aj) - fn(ai - aj) - fn(bi - bj) + fn(ai - bj)  # type: ignore[operator]


def bias_mean_covariance(
    t_start: ArrayLike,
    t_end: ArrayLike,
    bias_instability: float,
    rate_random_walk: float = 0.0,
    *,
    tau_min: float = FLICKER_TAU_MIN,
    tau_max: float = FLICKER_TAU_MAX,
) -> NDArray[np.float64]:
    """Covariance of the dwell means of the drifting bias (no white noise, no constant bias).

    Bias instability uses the same Gauss–Markov bank as the simulator (flicker_bank); rate
    random walk K (rad/s/√s) starts at the earliest t_start (its initial value is part of the
    unknown constant bias, which every estimator cancels).

    Args:
        t_start: start time of each dwell (s).
        t_end: end time of each dwell (s), > t_start.
        bias_instability: B (rad/s).
        rate_random_walk: K (rad/s/√s).

    Returns:
        (n, n) covariance matrix of the dwell means in (rad/s)².
    """
    a = np.atleast_1d(np.asarray(t_start, dtype=float))
    b = np.atleast_1d(np.asarray(t_end, dtype=float))
    length = b - a
    if np.any(length <= 0.0):
        raise ValueError("every dwell needs t_end > t_start")
    norm = np.outer(length, length)
    cov = np.zeros((a.size, a.size))
    taus, sigmas = flicker_bank(bias_instability, tau_min, tau_max)
    for tau, sig in zip(taus, sigmas, strict=True):
        t = float(tau)
        cov += sig * sig * _double_integral(a, b, lambda x, t=t: _exp_kernel_integral(x, t))
    if rate_random_walk > 0.0:
        t0 = float(a.min())
        aa, bb = a - t0, b - t0
        # min(t, s) = (t + s − |t − s|) / 2
        sum_t = np.outer((bb**2 - aa**2) / 2.0, length)
        sum_s = sum_t.T
        absd = _double_integral(aa, bb, lambda x: np.abs(x) ** 3 / 6.0)
        cov += rate_random_walk**2 * (sum_t + sum_s - absd) / 2.0
    return np.asarray(cov / norm)
