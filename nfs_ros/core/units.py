"""Physical constants and unit conversions (SI inside, datasheet units at the edges)."""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

EARTH_RATE = 7.2921150e-5  # rad/s, WGS84

_DEG = math.pi / 180.0
_HOUR = 3600.0

Num = TypeVar("Num", float, NDArray[np.float64])


def deg_per_sqrt_h_to_rad_per_sqrt_s(x: Num) -> Num:
    """Angle random walk: °/√h → rad/√s (1 °/√h = (π/180)/60 rad/√s)."""
    return x * _DEG / 60.0


def rad_per_sqrt_s_to_deg_per_sqrt_h(x: Num) -> Num:
    """Angle random walk: rad/√s → °/√h."""
    return x * 60.0 / _DEG


def deg_per_h_to_rad_per_s(x: Num) -> Num:
    """Rate: °/h → rad/s."""
    return x * _DEG / _HOUR


def rad_per_s_to_deg_per_h(x: Num) -> Num:
    """Rate: rad/s → °/h."""
    return x * _HOUR / _DEG


def deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s(x: Num) -> Num:
    """Rate random walk: °/h/√h → rad/s/√s."""
    return x * _DEG / _HOUR / 60.0


def ppm_to_fraction(x: Num) -> Num:
    """Scale-factor error: ppm → fraction."""
    return x * 1e-6


def wrap_2pi(a: Num) -> Num:
    """Wrap an angle to [0, 2π)."""
    w = np.mod(a, 2.0 * math.pi)
    # np.mod can return exactly 2π for tiny negative inputs after rounding
    w = np.where(w >= 2.0 * math.pi, 0.0, w)
    return float(w) if np.ndim(w) == 0 else w  # type: ignore[return-value]


def wrap_pi(a: Num) -> Num:
    """Wrap an angle to (-π, π]."""
    w = math.pi - np.mod(math.pi - np.asarray(a, dtype=float), 2.0 * math.pi)
    return float(w) if np.ndim(w) == 0 else w  # type: ignore[return-value]


def angle_between(a: float, b: float) -> float:
    """The shortest way round from angle ``a`` to ``b`` (rad, in [0, π])."""
    return abs(math.remainder(b - a, 2.0 * math.pi))


def azimuth_to_yaw_enu(azimuth: Num) -> Num:
    """Azimuth (clockwise from north) → REP-103 yaw (counter-clockwise from east), (-π, π]."""
    return wrap_pi(math.pi / 2.0 - azimuth)
