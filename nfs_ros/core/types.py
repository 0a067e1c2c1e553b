"""Plain data exchanged between the core and the layers above (frozen dataclasses)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from nfs_ros.core.units import (
    deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s,
    deg_per_h_to_rad_per_s,
    deg_per_sqrt_h_to_rad_per_sqrt_s,
    ppm_to_fraction,
)

BUDGET_KEYS = ("noise", "drift", "scale_factor", "tilt", "indexing", "latitude")
SCHEMES = ("two_position", "symmetric_two_position", "four_position", "multi_position", "adaptive")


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
        roll: mean platform roll (rad).
        pitch: mean platform pitch (rad); the axis elevation is α = −pitch.
        tilt_variance: variance of the mean elevation from the data (rad²).
        rate_std: per-sample standard deviation of the rate (rad/s), NaN when unknown.
        role: why the position was visited ("main", "quadrant", "coarse", "fine", "" unknown).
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


@dataclass(frozen=True)
class ErrorModel:
    """1σ uncertainties of the error sources (SI): the parameters of CONTRACT.md §4.

    Attributes:
        latitude_sigma: rad.
        arw: angle random walk N, rad/√s (floor of the data's noise estimate).
        bias_instability: B, rad/s (flicker level; Allan floor ≈ 0.664·B).
        scale_factor_sigma: fraction.
        tilt_sigma: per-position error of the measured axis elevation, rad.
        index_sigma: per-position error of the encoder angle, rad.
        rate_random_walk: K, rad/s/√s (added field, default 0).
    """

    latitude_sigma: float
    arw: float
    bias_instability: float
    scale_factor_sigma: float
    tilt_sigma: float
    index_sigma: float
    rate_random_walk: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "latitude_sigma",
            "arw",
            "bias_instability",
            "scale_factor_sigma",
            "tilt_sigma",
            "index_sigma",
            "rate_random_walk",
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
    ) -> ErrorModel:
        """Build from the datasheet-unit parameters of CONTRACT.md §4."""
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
        reliable: false when the linearised error model does not hold (see ``warning``).
        warning: why the fix is not reliable, or "".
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
    gyro_drift: float = 0.0  # rad/s², estimated linear drift (0 when not estimated)
    linear_variance: float = field(default=math.nan)  # first-order variance before exact step


def vehicle_azimuths(fix: Fix, boresight_offset: float) -> tuple[float, float]:
    """The vehicle axis's azimuth and mirror solution (CONTRACT.md §1: γ0 + boresight_offset).

    Returns:
        (azimuth in [0, 2π), the alternative when the fix is ambiguous else NaN), rad.
    """
    from nfs_ros.core.units import wrap_2pi

    azimuth = float(wrap_2pi(fix.azimuth + boresight_offset))
    alternative = (
        float(wrap_2pi(fix.azimuth_alternative + boresight_offset))
        if fix.ambiguous and math.isfinite(fix.azimuth_alternative)
        else math.nan
    )
    return azimuth, alternative
