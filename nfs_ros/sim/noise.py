"""The gyro's own errors: bias, drift and coloured noise, streamed sample by sample for many runs.

Noise terms (all SI; f = rate_hz, dt = 1/f), each named by its Allan signature (IEEE Std 952):
- angle random walk N (rad/√s): white rate noise of std N·√f per sample; Allan N/√τ.
- bias instability B (rad/s): flicker noise, one-sided PSD B²/(π f), approximated by a bank of
  first-order Gauss–Markov processes, ``FLICKER_PER_DECADE`` per decade of correlation time over
  [flicker_tau_min, flicker_tau_max]. A process of variance σ² and correlation time τ has the
  one-sided PSD 4σ²τ / (1 + (2π f τ)²); spreading the variance evenly in ln τ, σ²/Δ per unit
  of ln τ, gives ∫ 4(σ²/Δ)/(1 + (2π f τ)²) dτ = (σ²/Δ)/f, so σ² = B²·Δ/π makes the bank's PSD
  B²/(π f), whose Allan variance is 2·ln 2·B²/π: a flat floor of 0.664·B.
- rate random walk K (rad/s/√s): the bias integrates white noise of density K; Allan K·√(τ/3).
- drift (rad/s²): a deterministic linear change of the bias (warm-up, temperature).
- constant bias (rad/s).
Quantisation and scale factor act on the whole output, so they live with the sensor
(``physics.GyroOutput``).

Slow Gauss–Markov processes are advanced on coarser knot grids (at least ``_KNOTS_PER_TAU``
knots per correlation time, grids of 4ⁿ samples shared by several processes) and linearly
interpolated; that loses under 1 % of their variance and makes a 10-minute 1 kHz record cost
tens of milliseconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import lfilter

from nfs_ros.errors import ConfigError

Array = NDArray[np.float64]

FLICKER_PER_DECADE = 4
#: Flicker band (s): real flicker has no band; this one is wider than any fix or Allan record.
FLICKER_TAU_MIN = 0.05
FLICKER_TAU_MAX = 2.0e5
_KNOTS_PER_TAU = 50
#: Samples generated at once when asked for fewer (a device asks 10 at a time at 1 kHz).
_CHUNK = 2048


@dataclass(frozen=True)
class GyroSimConfig:
    """Gyro grade and errors (SI).

    Attributes:
        arw: angle random walk N, rad/√s.
        bias: constant bias, rad/s.
        bias_instability: B, rad/s (Allan floor 0.664·B).
        rate_random_walk: K, rad/s/√s.
        scale_factor_error: s, fraction (output = (1 + s)·true rate).
        quantization: output quantum, rad/s (angle increments of q·dt; 0 = off).
        rate_hz: sample rate, Hz.
        flicker_tau_min: shortest correlation time of the flicker bank, s.
        flicker_tau_max: longest, s.
        drift: linear bias drift, rad/s².
    """

    arw: float = 0.0
    bias: float = 0.0
    bias_instability: float = 0.0
    rate_random_walk: float = 0.0
    scale_factor_error: float = 0.0
    quantization: float = 0.0
    rate_hz: float = 100.0
    flicker_tau_min: float = FLICKER_TAU_MIN
    flicker_tau_max: float = FLICKER_TAU_MAX
    drift: float = 0.0

    def __post_init__(self) -> None:
        for name in ("arw", "bias_instability", "rate_random_walk", "quantization"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"GyroSimConfig.{name} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ConfigError(f"GyroSimConfig.rate_hz must be > 0, got {self.rate_hz!r}")
        for name in ("bias", "scale_factor_error", "drift"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"GyroSimConfig.{name} must be finite")
        if not 0.0 < self.flicker_tau_min < self.flicker_tau_max:
            raise ConfigError("need 0 < flicker_tau_min < flicker_tau_max")


def flicker_processes(
    bias_instability: float, tau_min: float, tau_max: float
) -> tuple[Array, Array]:
    """Correlation times (s) and standard deviations (rad/s) of the flicker bank (module doc)."""
    if bias_instability <= 0.0:
        return np.zeros(0), np.zeros(0)
    decades = math.log10(tau_max / tau_min)
    count = max(2, math.ceil(FLICKER_PER_DECADE * decades) + 1)
    taus = np.logspace(math.log10(tau_min), math.log10(tau_max), count)
    spacing = math.log(tau_max / tau_min) / (count - 1)  # Δ in ln τ
    return taus, np.full(count, bias_instability * math.sqrt(spacing / math.pi))


class _KnotLevel:
    """Gauss–Markov processes for R runs that share one knot grid (every ``step`` samples):
    each advances as its own AR(1) on the knots, their sum is interpolated linearly between."""

    def __init__(
        self, step: int, taus: Array, sigmas: Array, dt: float, runs: int,
        rng: np.random.Generator,
    ) -> None:
        self.step = step
        self.a = np.exp(-step * dt / taus)
        self.c = sigmas * np.sqrt(1.0 - self.a**2)
        self.rng = rng
        self.knot = 0  # index of the knot at or before the next sample
        x0 = rng.standard_normal((taus.size, runs)) * sigmas[:, None]  # stationary start
        x1 = self.a[:, None] * x0 + self.c[:, None] * rng.standard_normal((taus.size, runs))
        self.x = np.stack([x0, x1], axis=2)  # (P, R, 2): the knot before and after

    def advance(self, k0: int, n: int) -> tuple[Array, int]:
        """The summed processes on this grid's knots covering samples k0 .. k0+n (R, K), and the
        index of the first of them (its sample is index · step)."""
        last = (k0 + n) // self.step  # knot at or before the sample after this block
        new, first = last - self.knot, self.knot
        if new > 0:
            parts = []
            for p in range(self.a.size):
                w = self.rng.standard_normal((self.x.shape[1], new)) * self.c[p]
                zi = self.a[p] * self.x[p, :, 1:2]
                more, _ = lfilter([1.0], [1.0, -self.a[p]], w, axis=1, zi=zi)
                parts.append(np.concatenate([self.x[p], more], axis=1))
            knots = np.stack(parts)
        else:
            knots = self.x
        self.x = knots[:, :, new : new + 2]
        self.knot = last
        return knots.sum(axis=0), first


def _at(values: Array, first: int, step: int, positions: Array) -> Array:
    """Piecewise-linear interpolation of knots (R, K) (knot i at sample (first + i)·step) at
    sample positions, one index and weight per position shared by the runs."""
    where = positions / step - first
    j = np.minimum(where.astype(np.int64), values.shape[1] - 2)
    frac = where - j
    return np.asarray(values[:, j] + (values[:, j + 1] - values[:, j]) * frac)


def _to_samples(values: Array, first: int, step: int, k0: int, n: int) -> Array:
    """Samples k0 .. k0+n-1 of the interpolated knots; a ramp broadcast over the knot intervals
    when there are many (cheaper than an index per sample)."""
    if step == 1:
        return values[:, k0 - first : k0 - first + n]
    j_lo = k0 // step - first
    j_hi = (k0 + n - 1) // step + 1 - first
    if j_hi - j_lo <= 2:
        return _at(values, first, step, np.arange(k0, k0 + n, dtype=float))
    lo, hi = values[:, j_lo:j_hi], values[:, j_lo + 1 : j_hi + 1]
    ramp = np.arange(step) / step
    fine = (lo[:, :, None] + (hi - lo)[:, :, None] * ramp).reshape(lo.shape[0], -1)
    start = k0 - (first + j_lo) * step
    return np.asarray(fine[:, start : start + n])


class _FlickerBank:
    """The knot grids, coarsest first: each grid's sum is interpolated onto the next finer grid
    and added there, so only the finest grid is interpolated to the samples."""

    def __init__(self, levels: list[_KnotLevel]) -> None:
        self.levels = sorted(levels, key=lambda lv: -lv.step)

    def run(self, k0: int, n: int) -> Array | None:
        acc: tuple[Array, int, int] | None = None  # (values, first knot, step)
        for level in self.levels:
            values, first = level.advance(k0, n)
            if acc is not None:
                positions = np.arange(first, first + values.shape[1], dtype=float) * level.step
                values = np.asarray(values + _at(acc[0], acc[1], acc[2], positions))
            acc = (values, first, level.step)
        return None if acc is None else _to_samples(acc[0], acc[1], acc[2], k0, n)


def _levels(
    taus: Array, sigmas: Array, dt: float, runs: int, rng: np.random.Generator
) -> list[_KnotLevel]:
    """Processes grouped on knot grids of 1, 4, 16, ... samples, at least _KNOTS_PER_TAU knots
    per correlation time, so the interpolation runs once per grid, not once per process."""
    raw = np.maximum(1.0, taus / (_KNOTS_PER_TAU * dt))
    steps = (4 ** np.floor(np.log(raw) / math.log(4.0))).astype(np.int64)
    return [
        _KnotLevel(int(step), taus[steps == step], sigmas[steps == step], dt, runs, rng)
        for step in np.unique(steps)
    ]


class GyroNoise:
    """Bias, drift and noise of R gyros (one per run), continuous across calls of ``run``."""

    def __init__(
        self,
        config: GyroSimConfig,
        rng: np.random.Generator,
        *,
        runs: int = 1,
        bias: ArrayLike | None = None,
        drift: ArrayLike | None = None,
    ) -> None:
        """Start at t = 0.

        Args:
            config: the grade (its bias and drift unless given here).
            rng: the random stream (the output is deterministic from its state).
            runs: number of independent gyros.
            bias: constant bias per run, rad/s (default config.bias).
            drift: linear drift per run, rad/s² (default config.drift).
        """
        self.config = config
        self.runs = runs
        self.dt = 1.0 / config.rate_hz
        self._rng = rng
        self._bias = np.broadcast_to(
            np.asarray(config.bias if bias is None else bias, dtype=float), (runs,)
        )
        self._drift = np.broadcast_to(
            np.asarray(config.drift if drift is None else drift, dtype=float), (runs,)
        )
        taus, sigmas = flicker_processes(
            config.bias_instability, config.flicker_tau_min, config.flicker_tau_max
        )
        self._bank = _FlickerBank(_levels(taus, sigmas, self.dt, runs, rng))
        self._walk = np.zeros(runs)
        self._generated = 0
        self._buffer = np.zeros((runs, 0))
        self.samples = 0

    @property
    def time(self) -> float:
        """Time of the next sample (s)."""
        return self.samples * self.dt

    def run(self, n: int) -> Array:
        """The next n samples of bias + noise, shape (R, n), rad/s."""
        if self._buffer.shape[1] < n:
            more = self._generate(max(n - self._buffer.shape[1], _CHUNK))
            self._buffer = np.concatenate([self._buffer, more], axis=1)
        out, self._buffer = self._buffer[:, :n], self._buffer[:, n:]
        self.samples += n
        return out

    def _generate(self, n: int) -> Array:
        cfg = self.config
        k0 = self._generated
        t = (k0 + np.arange(n)) * self.dt
        out = self._bias[:, None] + self._drift[:, None] * t[None, :]
        if cfg.arw > 0.0:
            out += cfg.arw * math.sqrt(cfg.rate_hz) * self._rng.standard_normal((self.runs, n))
        flicker = self._bank.run(k0, n)
        if flicker is not None:
            out += flicker
        if cfg.rate_random_walk > 0.0:
            steps = cfg.rate_random_walk * math.sqrt(self.dt) * self._rng.standard_normal(
                (self.runs, n)
            )
            walk = self._walk[:, None] + np.cumsum(steps, axis=1)
            self._walk = walk[:, -1].copy()
            out += walk
        self._generated += n
        return np.asarray(out)
