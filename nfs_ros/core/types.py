"""Plain data exchanged between the core and the layers above (frozen dataclasses)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core.geometry import vehicle_azimuth
from nfs_ros.core.units import (
    deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s,
    deg_per_h_to_rad_per_s,
    deg_per_sqrt_h_to_rad_per_sqrt_s,
    ppm_to_fraction,
)

BUDGET_KEYS = ("noise", "drift", "scale_factor", "tilt", "indexing", "latitude")
SCHEMES = ("two_position", "symmetric_two_position", "four_position", "multi_position", "adaptive")

#: What a turntable joint state says of its controller, from JointState ``velocity`` (the
#: segmenter ends a dwell on it, nfs_ros/core/segmenter.py): at rest (a velocity of exactly 0:
#: nfs_ros's turntable while the controller answers IDLE), in motion (NaN: nfs_ros's turntable
#: while it answers BUSY, moving or settling), or unknown (no velocity: a bag recorded before
#: the field; or a finite non-zero one: another driver's measured velocity, which a servo
#: holding its position dithers by a count now and then, so it cannot say a move began: the
#: angle decides).
JOINT_AT_REST, JOINT_IN_MOTION, JOINT_UNKNOWN = 1, 0, -1


def joint_motion(velocity: float | None) -> int:
    """JOINT_AT_REST, JOINT_IN_MOTION or JOINT_UNKNOWN for a joint's velocity (None: absent)."""
    if velocity is None:
        return JOINT_UNKNOWN
    return int(joint_motions(np.array([velocity]))[0])


def joint_motions(velocity: NDArray[np.float64]) -> NDArray[np.int8]:
    """:func:`joint_motion` of each velocity (all present)."""
    moving = np.where(np.isnan(velocity), JOINT_IN_MOTION, JOINT_UNKNOWN)
    return np.where(velocity == 0.0, JOINT_AT_REST, moving).astype(np.int8)


@dataclass(frozen=True)
class Dwell:
    """Statistics of the gyro while the turntable stood still at one angle.

    Attributes:
        angle: encoder angle θ during the dwell (rad, CCW).
        mean_rate: mean gyro rate (rad/s).
        mean_rate_variance: variance of that mean (rad/s)², sample correlation accounted for.
        duration: length of the dwell (s).
        t_start: time of the first sample (s).
        t_end: time of the last sample (s).
        sample_count: number of gyro samples.
        roll: mean platform roll (rad, ZYX).
        pitch: mean platform pitch (rad, ZYX); the axis elevation is α = −pitch.
        tilt_variance: variance of the mean pitch from the data (rad²).
        rate_std: per-sample standard deviation of the rate (rad/s), NaN when unknown.
        role: why the position was visited ("main", "quadrant", "coarse", "fine", "" unknown).
        roll_variance: variance of the mean roll from the data (rad²).
        parts: contiguous parts of the dwell (more than 1 when disturbed spans were cut out
            inside it, core.guards).
        t_mid: mean stamp of the samples of a dwell in parts (s), NaN for one part.
        cut_time: s of samples cut out of the dwell as disturbed.
        batch_variance: the batch-means estimate of the mean's variance before the ARW floor
            ((rad/s)²; ``mean_rate_variance`` is at least N²/T), what the noise test pools
            (estimators.noise_level); NaN when not known: the test then pools
            ``mean_rate_variance``, floored, so it calls white noise noisier more often (a
            dwell made by DwellAccumulator.finish always knows it).
        batch_dof: degrees of freedom of that estimate (0: not known, BATCH_DOF assumed).
    """

    angle: float
    mean_rate: float
    mean_rate_variance: float
    duration: float
    t_start: float
    t_end: float
    sample_count: int
    roll: float = 0.0
    pitch: float = 0.0
    tilt_variance: float = 0.0
    rate_std: float = math.nan
    role: str = ""
    roll_variance: float = 0.0
    parts: int = 1
    t_mid: float = math.nan
    cut_time: float = 0.0
    batch_variance: float = math.nan
    batch_dof: int = 0

    @property
    def span(self) -> tuple[float, float]:
        """The one contiguous span (start, end) s the error model takes the dwell for.

        One part: [t_start, t_start + duration]. A dwell in parts: the span of its counted
        duration centred on its samples' mean stamp t_mid. What that keeps exact and what it
        approximates (docs/theory.md, "A dwell in parts"):
        - white noise (the noise term): the variance of the mean is N²/T of the counted time
          T, however the samples are spread: exact;
        - a linear drift (the drift term and column): the mean of a drift over the samples is
          its value at their mean stamp, which the centred span has: exact;
        - bias instability and rate random walk (the correlated part of the drift term): the
          covariance of a mean over two parts against that over one span of the same length
          at the same mean time differs by a fraction of the order of gap/correlation time of
          each component (the components far shorter or far longer than the gap see no
          difference): an approximation, checked by `./nfs bench bumps`.
        """
        if self.parts > 1 and math.isfinite(self.t_mid):
            half = 0.5 * self.duration
            return self.t_mid - half, self.t_mid + half
        return self.t_start, self.t_start + self.duration


#: The pooled-noise test (estimators.noise_level): the dwells' own estimates against the pool's
#: quantile at the 3σ false-alarm rate, or the test of bags recorded before the parameter
#: `gyro.noise_test`: floored estimates against 1 + 3·√(2/ν) (white noise passes it ~4x as often).
NOISE_TEST_CHI2 = "chi2"
NOISE_TEST_NORMAL = "normal"
NOISE_TESTS = (NOISE_TEST_CHI2, NOISE_TEST_NORMAL)


@dataclass(frozen=True)
class ErrorModel:
    """1σ uncertainties of the error sources (SI): the parameters of CONTRACT.md §4.

    Attributes:
        latitude_sigma: rad.
        arw: angle random walk N, rad/√s (floor of the data's noise estimate).
        bias_instability: B, rad/s (flicker level; Allan floor ≈ 0.664·B).
        scale_factor_sigma: fraction.
        tilt_sigma: per-position error of the inclinometer's mean roll and pitch, rad.
        index_sigma: per-position error of the encoder angle, rad.
        rate_random_walk: K, rad/s/√s (added field, default 0).
        tilt_bias_sigma: constant inclinometer bias per axis, rad (prior of its estimate).
        tilt_scale_sigma: inclinometer scale-factor error, fraction (scales the base tilt).
        tilt_misalignment_sigma: inclinometer axes vs the gyro axis about the normal, rad.
        zero_sigma: encoder zero (and the gyro axis in the turntable plane) vs the vehicle
            axis, rad: a 1:1 heading error.
        drift_rate_sigma: deterministic linear bias drift over a fix, rad/s² (1σ).
        bias_sigma: constant (turn-on) gyro bias, rad/s (1σ). Every fix solves the bias; only
            the adaptive scheme's plan uses this (schemes.adaptive_coarse_positions).
        noise_test: how the data's pooled noise is judged above the ARW (estimators.noise_level):
            NOISE_TEST_CHI2, or NOISE_TEST_NORMAL for bags recorded before the parameter.
    """

    latitude_sigma: float
    arw: float
    bias_instability: float
    scale_factor_sigma: float
    tilt_sigma: float
    index_sigma: float
    rate_random_walk: float = 0.0
    tilt_bias_sigma: float = 0.0
    tilt_scale_sigma: float = 0.0
    tilt_misalignment_sigma: float = 0.0
    zero_sigma: float = 0.0
    drift_rate_sigma: float = 0.0
    bias_sigma: float = 0.0
    noise_test: str = "chi2"

    def __post_init__(self) -> None:
        if self.noise_test not in NOISE_TESTS:
            raise ValueError(
                f"ErrorModel.noise_test must be one of {NOISE_TESTS}, got {self.noise_test!r}"
            )
        for name in (
            "latitude_sigma",
            "arw",
            "bias_instability",
            "scale_factor_sigma",
            "tilt_sigma",
            "index_sigma",
            "rate_random_walk",
            "tilt_bias_sigma",
            "tilt_scale_sigma",
            "tilt_misalignment_sigma",
            "zero_sigma",
            "drift_rate_sigma",
            "bias_sigma",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"ErrorModel.{name} must be finite and >= 0, got {value!r}")

    @classmethod
    def from_params(
        cls,
        latitude_sigma_deg: float,
        arw_deg_per_sqrt_h: float,
        bias_instability_deg_per_h: float,
        scale_factor_error_ppm: float,
        tilt_sigma_deg: float,
        index_sigma_deg: float,
        rate_random_walk_deg_per_h_per_sqrt_h: float = 0.0,
        *,
        tilt_bias_sigma_deg: float = 0.0,
        tilt_scale_factor_error_ppm: float = 0.0,
        tilt_misalignment_deg: float = 0.0,
        zero_sigma_deg: float = 0.0,
        drift_rate_sigma_deg_per_h_per_h: float = 0.0,
        bias_sigma_deg_per_h: float = 0.0,
        noise_test: str = "chi2",
    ) -> ErrorModel:
        """Build from the datasheet-unit parameters of CONTRACT.md §4 (and core/config.py)."""
        return cls(
            latitude_sigma=math.radians(latitude_sigma_deg),
            arw=deg_per_sqrt_h_to_rad_per_sqrt_s(arw_deg_per_sqrt_h),
            bias_instability=deg_per_h_to_rad_per_s(bias_instability_deg_per_h),
            scale_factor_sigma=ppm_to_fraction(scale_factor_error_ppm),
            tilt_sigma=math.radians(tilt_sigma_deg),
            index_sigma=math.radians(index_sigma_deg),
            rate_random_walk=deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s(
                rate_random_walk_deg_per_h_per_sqrt_h
            ),
            tilt_bias_sigma=math.radians(tilt_bias_sigma_deg),
            tilt_scale_sigma=ppm_to_fraction(tilt_scale_factor_error_ppm),
            tilt_misalignment_sigma=math.radians(tilt_misalignment_deg),
            zero_sigma=math.radians(zero_sigma_deg),
            drift_rate_sigma=deg_per_h_to_rad_per_s(drift_rate_sigma_deg_per_h_per_h) / 3600.0,
            bias_sigma=deg_per_h_to_rad_per_s(bias_sigma_deg_per_h),
            noise_test=noise_test,
        )


@dataclass(frozen=True)
class Fix:
    """A heading solution.

    Attributes:
        azimuth: γ0 of the sensitive axis at θ = 0, clockwise from true north, [0, 2π).
        variance: total variance (rad²), > 0.
        budget: variance per source, keys exactly BUDGET_KEYS, summing to ``variance``.
        gyro_bias: estimated gyro bias (rad/s).
        scheme: the estimator used.
        latitude: latitude used (rad).
        ambiguous: true when the data cannot tell the azimuth from its mirror image.
        azimuth_alternative: the mirror solution when ambiguous, else NaN.
        positions: the turntable angles used (rad).
        measuring_time: summed dwell durations (s).
        reliable: false when any reliability condition fails (estimators.py: the likelihood is
            Gaussian in the heading, no second solution, the positions see the heading, the
            latitude is not near a pole); ``warning`` says which.
        warning: why the fix is not reliable ("; "-joined), or "".
        gyro_drift: estimated linear bias drift (rad/s², 0 when not estimated).
        linear_variance: first-order variance of the gyro-noise part (rad²); the reported one
            comes from the exact posterior.
        base_roll, base_pitch: ZYX roll and pitch of the base (the platform at θ = 0) from the
            inclinometer over all positions (rad), with their variances (rad²).
        inclinometer_bias_roll, inclinometer_bias_pitch: the inclinometer bias estimated with
            them (rad).
    """

    azimuth: float
    variance: float
    budget: Mapping[str, float]
    gyro_bias: float
    scheme: str
    latitude: float
    ambiguous: bool
    azimuth_alternative: float
    positions: tuple[float, ...]
    measuring_time: float
    reliable: bool
    warning: str
    gyro_drift: float = 0.0
    linear_variance: float = field(default=math.nan)
    base_roll: float = 0.0
    base_pitch: float = 0.0
    base_roll_variance: float = 0.0
    base_pitch_variance: float = 0.0
    inclinometer_bias_roll: float = 0.0
    inclinometer_bias_pitch: float = 0.0

    @property
    def base_tilt(self) -> float:
        """Angle between the base normal and the vertical (rad)."""
        c = math.cos(self.base_roll) * math.cos(self.base_pitch)
        return math.acos(max(-1.0, min(1.0, c)))


def vehicle_azimuths(fix: Fix, boresight_offset: float) -> tuple[float, float]:
    """The vehicle axis's azimuth and mirror solution (CONTRACT.md §1: γ0 + boresight_offset
    on a level base; exact in 3-D, the boresight a turn about the base normal of the fix,
    core.geometry.vehicle_azimuth).

    Returns:
        (azimuth in [0, 2π), the alternative when the fix is ambiguous else NaN), rad.
    """
    def turned(gamma0: float) -> float:
        return float(vehicle_azimuth(gamma0, boresight_offset, fix.base_roll, fix.base_pitch))

    azimuth = turned(fix.azimuth)
    alternative = (
        turned(fix.azimuth_alternative)
        if fix.ambiguous and math.isfinite(fix.azimuth_alternative)
        else math.nan
    )
    return azimuth, alternative
