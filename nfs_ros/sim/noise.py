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

Slow Gauss–Markov processes are advanced on a coarser grid (``_KNOTS_PER_TAU`` knots per
correlation time) and linearly interpolated; that loses under 1 % of their variance and makes a
10-minute 1 kHz record cost a few tens of milliseconds.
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


class _GaussMarkov:
    """One AR(1) process for R runs, on knots every ``step`` samples, interpolated between."""

    def __init__(self, tau: float, sigma: float, dt: float, runs: int, rng: np.random.Generator):
        self.step = max(1, int(tau / (_KNOTS_PER_TAU * dt)))
        self.a = math.exp(-self.step * dt / tau)
        self.c = sigma * math.sqrt(1.0 - self.a**2)
        self.rng = rng
        self.knot = 0  # index of the knot at or before the next sample
        x0 = rng.standard_normal(runs) * sigma  # stationary start
        self.x = np.stack([x0, self.a * x0 + self.c * rng.standard_normal(runs)], axis=1)

    def run(self, k0: int, n: int) -> Array:
        """Samples k0 .. k0+n-1 (k0 = samples already emitted), shape (R, n)."""
        last = (k0 + n) // self.step  # knot at or before the sample after this block
        new = last - self.knot
        if new > 0:
            w = self.rng.standard_normal((self.x.shape[0], new)) * self.c
            more, _ = lfilter([1.0], [1.0, -self.a], w, axis=1, zi=self.a * self.x[:, 1:2])
            knots = np.concatenate([self.x, more], axis=1)
        else:
            knots = self.x
        if self.step == 1:
            out = knots[:, :n]
        else:
            offset = k0 - self.knot * self.step  # position of sample k0 after the first knot
            j_lo, j_hi = offset // self.step, (offset + n - 1) // self.step + 1
            if knots.shape[0] == 1 or j_hi - j_lo <= 2:
                where = np.arange(offset, offset + n) / self.step
                grid = np.arange(knots.shape[1], dtype=float)
                out = np.stack([np.interp(where, grid, row) for row in knots])
            else:  # many runs: one ramp broadcast over every knot interval in the window
                ramp = np.arange(self.step) / self.step
                lo = knots[:, j_lo:j_hi]
                hi = knots[:, j_lo + 1 : j_hi + 1]
                fine = (lo[:, :, None] + (hi - lo)[:, :, None] * ramp).reshape(lo.shape[0], -1)
                start = offset - j_lo * self.step
                out = fine[:, start : start + n]
        self.x = knots[:, new : new + 2]
        self.knot = last
        return np.asarray(out)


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
        self._bank = [
            _GaussMarkov(float(t), float(s), self.dt, runs, rng)
            for t, s in zip(taus, sigmas, strict=True)
        ]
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
        for process in self._bank:
            out += process.run(k0, n)
        if cfg.rate_random_walk > 0.0:
            steps = cfg.rate_random_walk * math.sqrt(self.dt) * self._rng.standard_normal(
                (self.runs, n)
            )
            walk = self._walk[:, None] + np.cumsum(steps, axis=1)
            self._walk = walk[:, -1].copy()
            out += walk
        self._generated += n
        return np.asarray(out)
