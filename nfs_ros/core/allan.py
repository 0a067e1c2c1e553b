"""Allan deviation of a static gyro recording and the noise terms read from it (pure numpy).

Rate samples y[k] (rad/s) at a fixed rate are integrated to angle (phase) x, and the overlapping
Allan variance at τ = m·τ0 is the mean square of the second difference of x (NIST SP 1065 eq. 11):

    σ²(τ) = Σ_{i=0}^{N-2m-1} (x[i+2m] − 2·x[i+m] + x[i])² / (2·m²·(N − 2m)),   N = n + 1,

with x in "sample units" (cumulative sum of the rate, τ0 cancels). At octave τ the second
differences come from window sums doubled in place (W_2m[i] = W_m[i] + W_m[i+m]); at other τ
from the phase, the mean rate removed first so it stays small. Either way the mean removal keeps
the Allan variance unchanged and saves digits, the sums run in cache-sized chunks, and the only
large allocation is one float64 work array the size of the input.

Confidence intervals use the equivalent degrees of freedom of NIST SP 1065 Table 5 with the noise
type identified per τ by the lag-1 autocorrelation (Riley & Greenhall 2004, SP 1065 §5.6), and
chi-squared quantiles (SP 1065 eq. 45).

The noise terms are a weighted, non-negative least-squares fit of the IEEE Std 952 model
(quantisation, angle random walk, bias instability, rate random walk, rate ramp), each with a
confidence interval, and a term the data do not need is 0 with an upper bound. The graphical
IEEE 952 Annex C readings (−½ line at τ = 1 s, flat minimum / 0.664, +½ line at τ = 3 s) are
the cross-check; they are upper bounds wherever the terms' regions overlap.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.core.units import EARTH_RATE
from nfs_ros.errors import ConfigError, EstimationError

TAU_SPACINGS = ("octave", "decade", "all")
ONE_SIGMA = math.erf(1.0 / math.sqrt(2.0))  # 0.682689...: the 1σ confidence level
BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)  # 0.664, IEEE 952 C.1.3
LINE_TOLERANCE = 0.10  # a τ "is on" a line when the curve lies within 10 % of it
ALL_TAUS_MAX_SAMPLES = 200_000  # "all" costs O(n²): refuse it beyond this
_CHUNK = 1 << 15  # 256 KiB of float64: the work buffer stays in cache
_NOISE_ID_MAX_POINTS = 1 << 17  # enough averages to identify a noise type, bounded work
_NOISE_ID_MIN_POINTS = 30  # SP 1065: the lag-1 ACF needs about 30 averages
# the flat minimum and the +½ line are read only from points this well determined (σ known to
# ±10 %, 1/√(2·50)) when there are any: picking the lowest of noisy points would bias them low
_READ_MIN_EDF = 50.0

# schemes predicted by predict_heading_sigma (names as nfs_ros.core.types.SCHEMES)
PREDICTED_SCHEMES = (
    "two_position",
    "symmetric_two_position",
    "four_position",
    "multi_position",
    "adaptive",
)
ADAPTIVE_FINE_FRACTION = 0.8  # the adaptive scheme's time east–west: 2 of 2.5 dwell_time
MULTI_POSITIONS = 8


@dataclass(frozen=True, eq=False)
class AllanCurve:
    """Overlapping Allan deviation with its 1σ (or other) confidence interval.

    Attributes:
        tau: averaging times, s.
        adev: overlapping Allan deviation, in the units of the input rate (rad/s).
        m: averaging factors, tau = m / rate_hz.
        terms: number of second differences summed at each τ (N − 2m).
        alpha: identified power-law noise type per τ (S_y ∝ f^α: 2 white PM/quantisation,
            0 white rate = angle random walk, −1 flicker = bias instability, −2 rate random walk).
        edf: equivalent degrees of freedom (NIST SP 1065 Table 5).
        adev_lo: lower bound of the confidence interval.
        adev_hi: upper bound of the confidence interval.
        confidence: confidence level of the interval (0.6827 for 1σ).
        n_samples: number of rate samples.
        rate_hz: sample rate, Hz.
    """

    tau: NDArray[np.float64]
    adev: NDArray[np.float64]
    m: NDArray[np.int64]
    terms: NDArray[np.int64]
    alpha: NDArray[np.int64]
    edf: NDArray[np.float64]
    adev_lo: NDArray[np.float64]
    adev_hi: NDArray[np.float64]
    confidence: float
    n_samples: int
    rate_hz: float


@dataclass(frozen=True)
class LineReading:
    """One IEEE 952 reading of the Allan curve.

    Attributes:
        value: the term in SI (ARW rad/√s, bias instability rad/s, RRW rad/s/√s); nan when the
            curve has no point to read it from.
        tau: τ (s) of the point the line was placed on (tangent point or flat minimum).
        tau_range: (first, last) τ (s) over which the curve lies within 10 % of the line.
        slope: local log-log slope of the curve at ``tau``.
        observed: True when the curve shows the term's own slope there (−½, 0, +½ within 0.2);
            otherwise ``value`` is only an upper bound.
    """

    value: float
    tau: float
    tau_range: tuple[float, float]
    slope: float
    observed: bool


@dataclass(frozen=True)
class TermEstimate:
    """One term of the noise-model fit with its confidence interval (SI units).

    Attributes:
        value: the fitted value; 0 for a term the data do not show (``detected`` False).
        lo: lower end of the interval (0 for a term not detected).
        hi: upper end of the interval; for a term not detected, the upper bound the data
            allow (the most that could hide in the curve at the fit's confidence level).
        detected: the fit needs the term: its variance coefficient is at least
            ``DETECTION_SIGMAS`` standard errors above 0. Otherwise the term is a bound.
    """

    value: float
    lo: float
    hi: float
    detected: bool


FIT_TERMS = ("quantization", "arw", "bias_instability", "rate_random_walk", "rate_ramp")
DETECTION_SIGMAS = 2.0  # a term is "measured" when its coefficient is ≥ 2 standard errors
# The ADEV points share data, so their errors are correlated and a fit that treats them as
# independent overstates its precision. Each term's variance is inflated by these factors,
# calibrated on simulated records (standard scores of 16 seeds per record type: ×2 gives unit
# spread for Q, N and B; the long-τ terms, read from a few strongly correlated octaves, need ×6).
# `./nfs bench allan` reports the resulting interval coverage.
POINT_CORRELATION_INFLATION = {
    "quantization": 2.0,
    "arw": 2.0,
    "bias_instability": 2.0,
    "rate_random_walk": 6.0,
    "rate_ramp": 6.0,
}


@dataclass(frozen=True)
class NoiseFit:
    """Weighted fit of σ²(τ) = 3Q²/τ² + N²/τ + 0.664²B² + K²τ/3 + R²τ²/2 (IEEE 952).

    Attributes:
        quantization: Q, rad (angle quantisation).
        arw: N, rad/√s.
        bias_instability: B, rad/s.
        rate_random_walk: K, rad/s/√s.
        rate_ramp: R, rad/s².
        rms_relative_residual: EDF-weighted rms of σ²_fit/σ² − 1 over the curve.
        estimates: term name (``FIT_TERMS``) → value with its interval and whether detected.
        confidence: two-sided confidence level of the intervals.
        reduced_chi2: weighted residual χ² per degree of freedom (≈ 1 when the model fits
            within the curve's own scatter; above 1 the intervals are widened by it).
    """

    quantization: float
    arw: float
    bias_instability: float
    rate_random_walk: float
    rate_ramp: float
    rms_relative_residual: float
    estimates: Mapping[str, TermEstimate] = field(default_factory=dict)
    confidence: float = ONE_SIGMA
    reduced_chi2: float = math.nan

    def adev(self, tau: ArrayLike) -> NDArray[np.float64]:
        """Allan deviation of the fitted model at ``tau`` (s)."""
        t = np.asarray(tau, dtype=np.float64)
        return np.sqrt(_design(t) @ np.array(self._coefficients()))

    def term_adev(
        self, name: str, tau: ArrayLike, value: float | None = None
    ) -> NDArray[np.float64]:
        """Allan deviation of one term alone (its fitted value, or ``value``) at ``tau``."""
        t = np.asarray(tau, dtype=np.float64)
        v = getattr(self, name) if value is None else value
        return np.sqrt(_design(t)[..., FIT_TERMS.index(name)] * v * v)

    def _coefficients(self) -> tuple[float, float, float, float, float]:
        return (
            self.quantization**2,
            self.arw**2,
            self.bias_instability**2,
            self.rate_random_walk**2,
            self.rate_ramp**2,
        )


@dataclass(frozen=True)
class NoiseTerms:
    """The IEEE 952 readings and the model fit of one Allan curve."""

    arw: LineReading
    bias_instability: LineReading
    rate_random_walk: LineReading
    fit: NoiseFit


@dataclass(frozen=True)
class SamplingReport:
    """Regularity of a recording's time stamps.

    Attributes:
        n_samples: number of stamps.
        duration: last minus first stamp, s.
        rate_hz: 1 / median positive interval.
        non_monotonic: intervals ≤ 0 (repeated or backwards stamps).
        gaps: intervals longer than 1.5 nominal intervals.
        missing_samples: samples those gaps would have held.
        largest_gap: longest interval, s.
        irregular: intervals (gaps excluded) more than 10 % away from the nominal interval.
        jitter_rms: rms deviation of the intervals (gaps excluded), as a fraction of nominal.
    """

    n_samples: int
    duration: float
    rate_hz: float
    non_monotonic: int
    gaps: int
    missing_samples: int
    largest_gap: float
    irregular: int
    jitter_rms: float

    @property
    def regular(self) -> bool:
        """True when the stamps are uniform enough for an Allan analysis as they are."""
        return self.non_monotonic == 0 and self.gaps == 0 and self.irregular == 0


@dataclass(frozen=True, eq=False)
class HeadingPrediction:
    """Predicted 1σ heading error against total measuring time, per scheme.

    Attributes:
        total_time: total measuring time T (dwell time summed over positions), s.
        sigma: scheme → heading σ (rad) at each T, from the fitted noise model.
        two_position_from_curve: two-position σ read straight from the measured curve,
            σ_A(T/2)/(√2·Ω_h), nan where T/2 is outside the measured τ.
        best_time: scheme → T (s) of the smallest σ on the grid.
        best_sigma: scheme → that smallest σ (rad).
        latitude: rad.
    """

    total_time: NDArray[np.float64]
    sigma: Mapping[str, NDArray[np.float64]]
    two_position_from_curve: NDArray[np.float64]
    best_time: Mapping[str, float] = field(default_factory=dict)
    best_sigma: Mapping[str, float] = field(default_factory=dict)
    latitude: float = 0.0


# ---------------------------------------------------------------------------------------------
# Allan deviation


def averaging_factors(n_samples: int, spacing: str = "octave") -> NDArray[np.int64]:
    """Averaging factors m for ``n_samples`` rate samples (so N = n_samples + 1 phase points).

    Args:
        n_samples: number of rate samples.
        spacing: "octave" (1, 2, 4, …), "decade" (1, 2, 4 per decade, as Stable32 and allantools),
            or "all" (every m; O(n²) work, refused beyond ``ALL_TAUS_MAX_SAMPLES``).

    Returns:
        Increasing m with 1 ≤ m ≤ n_samples // 2 (at least one overlapping second difference).

    Raises:
        ConfigError: unknown spacing, or "all" on a long record.
        EstimationError: fewer than two samples.
    """
    if spacing not in TAU_SPACINGS:
        raise ConfigError(f"unknown τ spacing '{spacing}' (choose from {', '.join(TAU_SPACINGS)})")
    if n_samples < 2:
        raise EstimationError(f"an Allan deviation needs at least 2 samples, got {n_samples}")
    m_max = n_samples // 2
    if spacing == "all":
        if n_samples > ALL_TAUS_MAX_SAMPLES:
            raise ConfigError(
                f"τ spacing 'all' costs O(n²): {n_samples} samples exceed "
                f"{ALL_TAUS_MAX_SAMPLES}; use octave or decade"
            )
        return np.arange(1, m_max + 1, dtype=np.int64)
    if spacing == "octave":
        values = [1 << k for k in range(m_max.bit_length())]
    else:
        values = [d * 10**k for k in range(len(str(m_max))) for d in (1, 2, 4)]
    return np.array([v for v in values if v <= m_max], dtype=np.int64)


def _rate_array(rate: ArrayLike) -> NDArray[np.float64]:
    y = np.asarray(rate, dtype=np.float64)
    if y.ndim != 1:
        raise EstimationError(f"rate samples must be one-dimensional, got shape {y.shape}")
    return y


def phase_from_rate(rate: ArrayLike) -> NDArray[np.float64]:
    """Integrated, mean-removed rate in sample units: x[0] = 0, x[k] = Σ_{j<k} (y[j] − ȳ).

    Raises:
        EstimationError: NaN or inf among the samples (or values so large that they overflow).
    """
    y = _rate_array(rate)
    mean = float(np.mean(y)) if y.size else 0.0
    if not math.isfinite(mean):  # one NaN or inf anywhere makes the mean non-finite
        raise EstimationError("rate samples contain NaN or inf (or overflow float64)")
    x = np.empty(y.size + 1, dtype=np.float64)
    x[0] = 0.0
    np.subtract(y, mean, out=x[1:])
    np.cumsum(x[1:], out=x[1:])
    return x


def oadev_from_phase(
    x: NDArray[np.float64], m_values: Sequence[int] | NDArray[np.int64]
) -> NDArray[np.float64]:
    """Overlapping Allan deviation from phase in sample units (see ``phase_from_rate``).

    Args:
        x: phase, N points.
        m_values: averaging factors, each with 1 ≤ m ≤ (N − 1) // 2.

    Returns:
        σ(m·τ0) in the units of the rate that ``x`` was integrated from.
    """
    n_phase = x.size
    buf = np.empty(_CHUNK, dtype=np.float64)
    out = np.empty(len(m_values), dtype=np.float64)
    for k, m in enumerate(int(v) for v in m_values):
        terms = n_phase - 2 * m
        if m < 1 or terms < 1:
            raise ConfigError(f"averaging factor {m} does not fit {n_phase - 1} samples")
        total = 0.0
        for start in range(0, terms, _CHUNK):
            stop = min(start + _CHUNK, terms)
            b = buf[: stop - start]
            mid = x[start + m : stop + m]
            np.subtract(x[start + 2 * m : stop + 2 * m], mid, out=b)
            np.subtract(b, mid, out=b)
            np.add(b, x[start:stop], out=b)
            total += _sum_squares(b)
        out[k] = math.sqrt(total / (2.0 * m * m * terms))
    return out


def _sum_squares(b: NDArray[np.float64]) -> float:
    # einsum's own loop, not BLAS: no thread pool to wake per chunk, 3x faster than np.dot here
    return float(np.einsum("i,i->", b, b))


def _is_octave(m_values: NDArray[np.int64]) -> bool:
    return bool(np.all((m_values & (m_values - 1)) == 0) and np.all(np.diff(m_values) > 0))


def _oadev_octave(
    rate: NDArray[np.float64], m_values: NDArray[np.int64], keep_averages: bool
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """Overlapping ADEV at power-of-two m by doubling window sums in place.

    W_m[i] = Σ_{j<m} (y[i+j] − ȳ) holds the overlapping window sums; the second difference is
    W_m[i+m] − W_m[i], and W_2m[i] = W_m[i] + W_m[i+m] is made in the same chunked pass. One
    work array (a mean-removed copy of the input), two reads and one write per octave, and no
    long cumulative sum whose rounding the second differences would have to cancel.
    """
    n = rate.size
    mean = float(np.mean(rate))
    if not math.isfinite(mean):
        raise EstimationError("rate samples contain NaN or inf (or overflow float64)")
    w = np.subtract(rate, mean)
    length = n  # valid entries of w: W_m for i < length = n − m + 1
    m = 1
    out = np.empty(m_values.size, dtype=np.float64)
    averages: list[NDArray[np.float64]] = []
    buf = np.empty(_CHUNK, dtype=np.float64)
    targets = [int(v) for v in m_values]
    last = targets[-1]
    k = 0
    while m <= last:
        terms = length - m  # second differences at this m (N − 2m)
        wanted = m == targets[k]
        if wanted and keep_averages:
            count = min(n // m, _NOISE_ID_MAX_POINTS)
            averages.append(w[: count * m : m] / m)
        total = 0.0
        double = m < last
        for start in range(0, terms, _CHUNK):
            stop = min(start + _CHUNK, terms)
            b = buf[: stop - start]
            ahead = w[start + m : stop + m]
            if wanted:
                np.subtract(ahead, w[start:stop], out=b)
                total += _sum_squares(b)
            if double:
                np.add(w[start:stop], ahead, out=w[start:stop])
        if wanted:
            out[k] = math.sqrt(total / (2.0 * m * m * terms))
            k += 1
        length -= m
        m *= 2
    return out, averages


def _adev_and_averages(
    y: NDArray[np.float64], m: NDArray[np.int64], keep_averages: bool
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    if _is_octave(m):
        return _oadev_octave(y, m, keep_averages)
    x = phase_from_rate(y)
    averages = []
    if keep_averages:
        for mi in (int(v) for v in m):
            count = min((x.size - 1) // mi, _NOISE_ID_MAX_POINTS)
            averages.append(np.diff(x[: count * mi + 1 : mi]) / mi)
    return oadev_from_phase(x, m), averages


def oadev(
    rate: ArrayLike, rate_hz: float, *, taus: str = "octave"
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Overlapping Allan deviation of rate samples, without confidence intervals (fast path).

    Args:
        rate: rate samples (any unit; the result has the same unit).
        rate_hz: sample rate, Hz.
        taus: "octave", "decade" or "all".

    Returns:
        (tau in s, adev).
    """
    _check_rate_hz(rate_hz)
    y = _rate_array(rate)
    m = averaging_factors(y.size, taus)
    return m / rate_hz, _adev_and_averages(y, m, False)[0]


def allan_deviation(
    rate: ArrayLike,
    rate_hz: float,
    *,
    taus: str = "octave",
    confidence: float = ONE_SIGMA,
) -> AllanCurve:
    """Overlapping Allan deviation with noise identification, EDF and confidence intervals.

    Args:
        rate: rate samples, rad/s (any unit works; results carry it).
        rate_hz: sample rate, Hz.
        taus: "octave", "decade" or "all".
        confidence: two-sided confidence level of the interval, in (0, 1).

    Returns:
        The curve; see ``AllanCurve``.

    Raises:
        ConfigError: bad rate, spacing or confidence.
        EstimationError: too few samples, NaN or inf.
    """
    _check_rate_hz(rate_hz)
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"confidence must be in (0, 1), got {confidence}")
    y = _rate_array(rate)
    m = averaging_factors(y.size, taus)
    adev, averages = _adev_and_averages(y, m, True)
    n_phase = y.size + 1
    # a gyro's noise types follow each other in τ (quantisation α=2, angle random walk 0, bias
    # instability −1, rate random walk −2): α never rises with τ. A rise is a misidentification
    # from few averages (white PM there would give the point an EDF of N/2 at any τ and let it
    # outweigh the whole curve in the fit), so it is held at the shorter τ's type.
    alpha = np.minimum.accumulate(identify_noise(averages, m, adev))
    edf = np.array([edf_oadev(n_phase, int(mi), int(ai)) for mi, ai in zip(m, alpha, strict=True)])
    p_lo = (1.0 - confidence) / 2.0
    chi_hi = np.array([chi2_ppf(1.0 - p_lo, e) for e in edf])
    chi_lo = np.array([chi2_ppf(p_lo, e) for e in edf])
    return AllanCurve(
        tau=m / rate_hz,
        adev=adev,
        m=m,
        terms=n_phase - 2 * m,
        alpha=alpha,
        edf=edf,
        adev_lo=adev * np.sqrt(edf / chi_hi),  # SP 1065 eq. 45
        adev_hi=adev * np.sqrt(edf / chi_lo),
        confidence=confidence,
        n_samples=y.size,
        rate_hz=float(rate_hz),
    )


def _check_rate_hz(rate_hz: float) -> None:
    if not (math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ConfigError(f"sample rate must be a positive finite number of Hz, got {rate_hz}")


# ---------------------------------------------------------------------------------------------
# Noise identification, EDF, chi-squared


def lag1_noise_alpha(averages: NDArray[np.float64]) -> int | None:
    """Power-law noise type α of averaged rate data by the lag-1 autocorrelation method.

    Riley & Greenhall, "Power law noise identification using the lag 1 autocorrelation" (2004),
    as in NIST SP 1065 §5.6 / Stable32: remove a linear trend, then difference until
    δ = r1/(1 + r1) < 0.25 (at most twice); α = −round(2δ) − 2d.

    Returns:
        α in {2, 1, 0, −1, −2}, or None with fewer than 30 averages.
    """
    z = np.asarray(averages, dtype=np.float64)
    if z.size < _NOISE_ID_MIN_POINTS:
        return None
    t = np.arange(z.size, dtype=np.float64)
    t -= t.mean()
    z = z - z.mean()
    z = z - t * (np.dot(t, z) / np.dot(t, t))
    d = 0
    while True:
        zc = z - z.mean()
        denom = float(np.dot(zc, zc))
        r1 = float(np.dot(zc[:-1], zc[1:])) / denom if denom > 0.0 else 0.0
        delta = r1 / (1.0 + r1) if r1 > -1.0 else -1.0
        if delta < 0.25 or d >= 2:
            return int(np.clip(-round(2.0 * delta) - 2 * d, -2, 2))
        z = np.diff(z)
        d += 1


def identify_noise(
    averages: Sequence[NDArray[np.float64]], m_values: NDArray[np.int64], adev: NDArray[np.float64]
) -> NDArray[np.int64]:
    """Noise type α per averaging factor from the non-overlapping m-averages of the rate.

    The lag-1 ACF runs on up to 131072 averages per τ; where fewer than 30 exist, the type of
    the longest identified τ is carried on; with none at all, the local slope μ of σ²(τ) gives
    α = −μ − 1 (clipped to [−2, 0]; white PM cannot be told from flicker PM by the slope alone).
    """
    alpha = np.zeros(m_values.size, dtype=np.int64)
    last: int | None = None
    for k, z in enumerate(averages):
        found = lag1_noise_alpha(z)
        if found is not None:
            last = found
            alpha[k] = found
        elif last is not None:
            alpha[k] = last
        else:
            mu = 2.0 * _local_slopes(m_values.astype(np.float64), adev)[k]
            alpha[k] = int(np.clip(round(-mu - 1.0), -2, 0))
    return alpha


def edf_oadev(n_phase: int, m: int, alpha: int) -> float:
    """Equivalent degrees of freedom of the overlapping Allan variance, NIST SP 1065 Table 5.

    (Simple approximations of Howe, Allan & Barnes; N = number of phase points, m = averaging
    factor.) At least 1 is returned: the approximations degrade at the longest τ.
    """
    n = float(n_phase)
    mf = float(m)
    if alpha == 2:
        edf = (n + 1.0) * (n - 2.0 * mf) / (2.0 * (n - mf))
    elif alpha == 1:
        edf = math.exp(
            math.sqrt(
                math.log((n - 1.0) / (2.0 * mf)) * math.log((2.0 * mf + 1.0) * (n - 1.0) / 4.0)
            )
        )
    elif alpha == 0:
        edf = (3.0 * (n - 1.0) / (2.0 * mf) - 2.0 * (n - 2.0) / n) * (
            4.0 * mf * mf / (4.0 * mf * mf + 5.0)
        )
    elif alpha == -1:
        if m == 1:
            edf = 2.0 * (n - 2.0) ** 2 / (2.3 * n - 4.9)
        else:
            edf = 5.0 * n * n / (4.0 * mf * (n + 3.0 * mf))
    elif alpha == -2:
        edf = (
            (n - 2.0)
            / (mf * (n - 3.0) ** 2)
            * ((n - 1.0) ** 2 - 3.0 * mf * (n - 1.0) + 4.0 * mf * mf)
        )
    else:
        raise ConfigError(f"noise type α must be one of 2, 1, 0, -1, -2, got {alpha}")
    return max(1.0, edf) if math.isfinite(edf) else 1.0


def _gammainc_lower(a: float, x: float) -> float:
    """Regularised lower incomplete gamma P(a, x) (series / Lentz continued fraction)."""
    if x <= 0.0:
        return 0.0
    log_front = a * math.log(x) - x - math.lgamma(a)
    if x < a + 1.0:
        term = 1.0 / a
        total = term
        ap = a
        for _ in range(100_000):
            ap += 1.0
            term *= x / ap
            total += term
            if abs(term) < abs(total) * 1e-16:
                break
        return min(1.0, total * math.exp(log_front))
    tiny = 1e-300
    b = x + 1.0 - a
    c = 1.0 / tiny
    d = 1.0 / b
    h = d
    for i in range(1, 100_000):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = tiny if abs(d) < tiny else d
        c = b + an / c
        c = tiny if abs(c) < tiny else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-16:
            break
    return max(0.0, 1.0 - math.exp(log_front) * h)


def chi2_ppf(p: float, df: float) -> float:
    """Quantile of the chi-squared distribution (no scipy): P(χ²_df ≤ q) = p.

    Newton iterations on the regularised incomplete gamma, safeguarded by bisection, from the
    Wilson–Hilferty start; beyond 1e5 degrees of freedom Wilson–Hilferty alone (error < 1e-7).
    """
    if not (0.0 < p < 1.0) or not (df > 0.0 and math.isfinite(df)):
        raise ConfigError(f"chi2_ppf needs 0 < p < 1 and df > 0, got p={p}, df={df}")
    z = _normal_ppf(p)
    h = 2.0 / (9.0 * df)
    guess = df * max(1.0 - h + z * math.sqrt(h), 1e-3) ** 3
    if df > 1e5:
        return guess
    a = df / 2.0
    lo, hi = 0.0, max(guess, 1.0)
    while _gammainc_lower(a, hi / 2.0) < p:
        hi *= 2.0
    q = min(max(guess, lo), hi)
    for _ in range(200):
        f = _gammainc_lower(a, q / 2.0) - p
        if f < 0.0:
            lo = q
        else:
            hi = q
        log_pdf = (a - 1.0) * math.log(q / 2.0) - q / 2.0 - math.lgamma(a) - math.log(2.0)
        step = f / math.exp(log_pdf) if log_pdf > -700.0 else math.inf
        new = q - step
        if not lo < new < hi:
            new = 0.5 * (lo + hi)
        if abs(new - q) <= 1e-14 * max(q, 1e-300):
            return new
        q = new
    return q


def _normal_ppf(p: float) -> float:
    """Standard normal quantile (Acklam's rational approximation, then one Halley step)."""
    a = (-39.69683028665376, 220.9460984245205, -275.9285104469687, 138.3577518672690,
         -30.66479806614716, 2.506628277459239)  # fmt: skip
    b = (-54.47609879822406, 161.5858368580409, -155.6989798598866, 66.80131188771972,
         -13.28068155288572)  # fmt: skip
    c = (-7.784894002430293e-03, -0.3223964580411365, -2.400758277161838, -2.549732539343734,
         4.374664141464968, 2.938163982698783)  # fmt: skip
    d = (7.784695709041462e-03, 0.3224671290700398, 2.445134137142996, 3.754408661907416)
    if p < 0.02425:
        q = math.sqrt(-2.0 * math.log(p))
        x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
            (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0
        )
    elif p > 1.0 - 0.02425:
        return -_normal_ppf(1.0 - p)
    else:
        q = p - 0.5
        r = q * q
        x = ((((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q) / (
            ((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0
        )
    e = 0.5 * math.erfc(-x / math.sqrt(2.0)) - p
    u = e * math.sqrt(2.0 * math.pi) * math.exp(x * x / 2.0)
    return x - u / (1.0 + x * u / 2.0)


# ---------------------------------------------------------------------------------------------
# IEEE 952 readings and the model fit


def _local_slopes(tau: NDArray[np.float64], adev: NDArray[np.float64]) -> NDArray[np.float64]:
    """d log σ / d log τ at each point (central differences, one-sided at the ends)."""
    if tau.size < 2:
        return np.full(tau.size, math.nan)
    return np.gradient(np.log(adev), np.log(tau))


def _contiguous_range(ok: NDArray[np.bool_], k: int) -> tuple[int, int]:
    lo = k
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = k
    while hi < ok.size - 1 and ok[hi + 1]:
        hi += 1
    return lo, hi


def _line_reading(
    curve: AllanCurve, values: NDArray[np.float64], candidates: NDArray[np.bool_], slope: float
) -> LineReading:
    """Place a line of the given slope as the lower tangent of the curve among ``candidates``.

    ``values`` is the line's value implied by each point (e.g. σ·√τ for the −½ line); every
    noise term adds variance, so the curve lies above each line and the tangent (smallest value)
    is the reading.
    """
    idx = np.flatnonzero(candidates & np.isfinite(values) & (values > 0.0))
    if idx.size == 0:
        return LineReading(math.nan, math.nan, (math.nan, math.nan), math.nan, False)
    k = int(idx[np.argmin(values[idx])])
    best = float(values[k])
    lo, hi = _contiguous_range(values <= best * (1.0 + LINE_TOLERANCE), k)
    local = float(_local_slopes(curve.tau, curve.adev)[k])
    return LineReading(
        value=best,
        tau=float(curve.tau[k]),
        tau_range=(float(curve.tau[lo]), float(curve.tau[hi])),
        slope=local,
        observed=bool(abs(local - slope) <= 0.2),
    )


def read_noise_terms(curve: AllanCurve) -> NoiseTerms:
    """IEEE Std 952 readings of an Allan curve (rate in rad/s), plus the model fit.

    - ARW N: the −½ line tangent to the curve left of its minimum, read at τ = 1 s
      (N = σ(τ)·√τ at the tangent point).
    - Bias instability B: the minimum of the curve / 0.664.
    - RRW K: the +½ line tangent to the curve right of its minimum, read at τ = 3 s
      (K = σ(τ)·√(3/τ)).

    All three are read among points with EDF ≥ 50 when there are any.
    Every other noise adds variance, so where the terms' regions overlap these readings are
    upper bounds; a reading is ``observed`` only where the model fit confirms its term
    dominates there. The fit (``NoiseTerms.fit``) is the better figure and what gets written.
    """
    if curve.tau.size < 2:
        raise EstimationError("reading noise terms needs an Allan curve of at least 2 points")
    tau, adev = curve.tau, curve.adev
    index = np.arange(tau.size)
    solid = curve.edf >= _READ_MIN_EDF
    if not np.any(solid):
        solid = np.ones(tau.size, dtype=bool)
    k_min = int(index[solid][np.argmin(adev[solid])])
    arw = _line_reading(curve, adev * np.sqrt(tau), (index <= k_min) & solid, -0.5)
    bias = _line_reading(curve, adev / BIAS_INSTABILITY_FACTOR, index == k_min, 0.0)
    bias = LineReading(
        value=bias.value,
        tau=bias.tau,
        tau_range=bias.tau_range,
        slope=bias.slope,
        observed=bias.observed and 0 < k_min < tau.size - 1,
    )
    right = index >= k_min
    if np.any(right & solid):
        right &= solid
    rrw = _line_reading(curve, adev * np.sqrt(3.0 / tau), right, 0.5)
    fit = fit_noise_model(curve)
    return NoiseTerms(
        arw=_confirmed(arw, "arw", fit),
        bias_instability=_confirmed(bias, "bias_instability", fit),
        rate_random_walk=_confirmed(rrw, "rate_random_walk", fit),
        fit=fit,
    )


def _confirmed(reading: LineReading, name: str, fit: NoiseFit) -> LineReading:
    """The reading, ``observed`` only if the fit also finds the term and the term makes up at
    least half of the fitted σ² where the line was read (else it is an upper bound).

    The slope alone cannot tell: where angle and rate random walk cross, the curve has a flat
    minimum of slope 0 with no bias instability at all.
    """
    if not (reading.observed and math.isfinite(reading.tau)):
        return reading
    total = float(fit.adev(reading.tau) ** 2)
    share = float(fit.term_adev(name, reading.tau) ** 2) / total if total > 0.0 else 0.0
    observed = fit.estimates[name].detected and share >= 0.5
    return LineReading(reading.value, reading.tau, reading.tau_range, reading.slope, observed)


def _design(tau: NDArray[np.float64]) -> NDArray[np.float64]:
    """Columns of σ² for unit Q², N², B², K², R² (IEEE 952 Table C.1)."""
    t = np.asarray(tau, dtype=np.float64)
    return np.stack(
        [3.0 / t**2, 1.0 / t, np.full_like(t, BIAS_INSTABILITY_FACTOR**2), t / 3.0, t**2 / 2.0],
        axis=-1,
    )


def _nnls(
    aw: NDArray[np.float64], bw: NDArray[np.float64], cols: Sequence[int]
) -> NDArray[np.float64]:
    """Exact non-negative least squares over the columns ``cols``: every subset is solved and
    the best feasible one kept (at most 32 small solves)."""
    best_cost = math.inf
    best = np.zeros(aw.shape[1])
    for size in range(1, len(cols) + 1):
        for subset in itertools.combinations(cols, size):
            if len(subset) > aw.shape[0]:
                continue
            sub = aw[:, subset]
            scale = np.linalg.norm(sub, axis=0)
            sol, *_ = np.linalg.lstsq(sub / scale, bw, rcond=None)
            coef = sol / scale
            if np.any(coef <= 0.0):
                continue
            cost = float(np.sum((sub @ coef - bw) ** 2))
            if cost < best_cost * (1.0 - 1e-12):
                best_cost = cost
                best = np.zeros(aw.shape[1])
                best[list(subset)] = coef
    return best


def _ls_covariance(aw: NDArray[np.float64], cols: Sequence[int]) -> NDArray[np.float64]:
    """Covariance of the weighted least-squares coefficients of ``cols`` (unit weights)."""
    sub = aw[:, list(cols)]
    scale = np.linalg.norm(sub, axis=0)
    inv = np.linalg.pinv((sub / scale).T @ (sub / scale))
    return inv / np.outer(scale, scale)


def fit_noise_model(curve: AllanCurve) -> NoiseFit:
    """Weighted fit of the five-term noise model on σ²(τ), with a confidence interval per term.

    - Weights: var σ² ≈ 2σ⁴/EDF, with σ the model's own (iterated), so a point that scatters low
      does not pull the fit down; non-negative least squares, exact (every subset of terms).
    - Terms the data do not need are dropped one at a time (the least significant first, while
      its coefficient is below ``DETECTION_SIGMAS`` standard errors) and the rest refitted: a
      rate ramp or a flicker floor that only trades variance with its neighbours would otherwise
      take some of theirs. A dropped term is reported as 0 with the upper bound the data allow.
    - Intervals: from the coefficients' covariance, inflated by ``POINT_CORRELATION_INFLATION``
      (the points are correlated) and by the reduced χ² when the model fits worse than the
      curve's scatter; two-sided at the curve's confidence level, on the variance coefficient,
      then square-rooted.
    """
    s2 = curve.adev**2
    ok = np.isfinite(s2) & (s2 > 0.0) & np.isfinite(curve.edf)
    if np.count_nonzero(ok) < 1:
        raise EstimationError("no usable Allan deviation points to fit a noise model to")
    a = _design(curve.tau[ok])
    y = s2[ok]
    edf = curve.edf[ok]
    z = -_normal_ppf((1.0 - curve.confidence) / 2.0)
    active = list(range(len(FIT_TERMS)))
    model = y.copy()
    while True:
        for _ in range(20):  # iteratively reweighted: weights from the model, not the data
            w = np.sqrt(edf / 2.0) / model
            coef = _nnls(a * w[:, None], y * w, active)
            fitted = a @ coef
            if not np.all(fitted > 0.0):
                break
            new_model = np.maximum(fitted, 1e-3 * y)
            if np.allclose(new_model, model, rtol=1e-6, atol=0.0):
                break
            model = new_model
        w = np.sqrt(edf / 2.0) / model
        aw = a * w[:, None]
        used = [j for j in active if coef[j] > 0.0]
        dof = max(1, y.size - len(used))
        chi2 = float(np.sum(((a @ coef - y) * w) ** 2)) / dof
        inflation = np.array([POINT_CORRELATION_INFLATION[FIT_TERMS[j]] for j in used])
        inflation *= max(1.0, chi2)
        cov = _ls_covariance(aw, used) * np.sqrt(np.outer(inflation, inflation))
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        significance = [coef[j] / sd[i] if sd[i] > 0.0 else math.inf for i, j in enumerate(used)]
        if len(used) < len(active) or (used and min(significance) < DETECTION_SIGMAS):
            drop = [j for j in active if j not in used]
            if not drop:
                drop = [used[int(np.argmin(significance))]]
            if len(active) - len(drop) >= 1:
                active = [j for j in active if j not in drop]
                continue
        break
    estimates: dict[str, TermEstimate] = {}
    for j, name in enumerate(FIT_TERMS):
        if j in used:
            i = used.index(j)
            lo, hi = coef[j] - z * sd[i], coef[j] + z * sd[i]
            estimates[name] = TermEstimate(
                math.sqrt(coef[j]), math.sqrt(max(lo, 0.0)), math.sqrt(hi), True
            )
        else:  # the most of it the data allow: fit it back in, unconstrained
            cols = [*used, j]
            sol, *_ = np.linalg.lstsq(aw[:, cols], y * w, rcond=None)
            var_j = float(_ls_covariance(aw, cols)[-1, -1]) * max(1.0, chi2)
            var_j *= POINT_CORRELATION_INFLATION[name]
            hi = max(float(sol[-1]), 0.0) + z * math.sqrt(max(var_j, 0.0))
            estimates[name] = TermEstimate(0.0, 0.0, math.sqrt(hi), False)
    rel = a @ coef / y - 1.0
    rms = math.sqrt(float(np.sum(edf * rel**2) / np.sum(edf)))
    q, n, b, k, r = (math.sqrt(v) for v in coef)
    return NoiseFit(q, n, b, k, r, rms, estimates, curve.confidence, chi2)


# ---------------------------------------------------------------------------------------------
# Sampling regularity


def check_sampling(stamps: ArrayLike) -> SamplingReport:
    """Detect repeated/backwards stamps, gaps and jitter in a recording's time stamps (s).

    Raises:
        EstimationError: fewer than 2 stamps, non-finite stamps, or no positive interval.
    """
    t = np.asarray(stamps, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise EstimationError("checking the sampling needs at least 2 time stamps")
    if not np.all(np.isfinite(t)):
        raise EstimationError("time stamps contain NaN or inf")
    dt = np.diff(t)
    positive = dt[dt > 0.0]
    if positive.size == 0:
        raise EstimationError("time stamps never increase")
    nominal = float(np.median(positive))
    gap = dt > 1.5 * nominal
    normal = (dt > 0.0) & ~gap
    missing = int(np.sum(np.round(dt[gap] / nominal)) - np.count_nonzero(gap))
    dev = (dt[normal] - nominal) / nominal
    return SamplingReport(
        n_samples=int(t.size),
        duration=float(t[-1] - t[0]),
        rate_hz=1.0 / nominal,
        non_monotonic=int(np.count_nonzero(dt <= 0.0)),
        gaps=int(np.count_nonzero(gap)),
        missing_samples=missing,
        largest_gap=float(dt.max()),
        irregular=int(np.count_nonzero(np.abs(dev) > 0.1)),
        jitter_rms=float(np.sqrt(np.mean(dev**2))) if dev.size else 0.0,
    )


STEP_THRESHOLD = 8.0  # a block-mean change this many robust σ away from the others is a step
_STEP_BLOCKS = (64, 512)  # two scales: a long move and a short excursion both show


@dataclass(frozen=True)
class RateStep:
    """A jump of the mean rate between two adjacent blocks of a record.

    Attributes:
        time: seconds from the start of the record to the boundary of the two blocks.
        size: change of the block mean, rad/s.
        score: the change in robust standard deviations of the record's block-mean changes.
    """

    time: float
    size: float
    score: float


def find_rate_steps(
    rate: ArrayLike, rate_hz: float, threshold: float = STEP_THRESHOLD
) -> list[RateStep]:
    """Jumps of the mean rate: a record that is not static (turntable moved, base bumped).

    The record is cut into 64 and into 512 blocks; the changes between adjacent block means of
    a static gyro are stationary (white noise, flicker and rate random walk all have
    stationary increments), so a change ``threshold`` robust σ (1.4826·MAD, never below the
    white-noise figure) away from the median change is a step. One step per block boundary,
    the largest score kept; sorted by time.
    """
    _check_rate_hz(rate_hz)
    y = _rate_array(rate)
    if y.size < 16:
        return []
    white = float(np.std(np.diff(y))) / math.sqrt(2.0)  # per-sample white part (upper bound)
    found: dict[float, RateStep] = {}
    for blocks in _STEP_BLOCKS:
        length = y.size // blocks
        if length < 8:
            continue
        means = y[: blocks * length].reshape(blocks, length).mean(axis=1)
        d = np.diff(means)
        centre = float(np.median(d))
        spread = 1.4826 * float(np.median(np.abs(d - centre)))
        scale = max(spread, white * math.sqrt(2.0 / length) / 4.0, 1e-300)
        for k in np.flatnonzero(np.abs(d - centre) > threshold * scale):
            t = round((k + 1) * length / rate_hz, 9)
            step = RateStep(t, float(d[k]), float(abs(d[k] - centre) / scale))
            if t not in found or step.score > found[t].score:
                found[t] = step
    return [found[t] for t in sorted(found)]


# ---------------------------------------------------------------------------------------------
# Heading accuracy to expect


def _generalized_covariance(h: NDArray[np.float64], fit: NoiseFit) -> NDArray[np.float64]:
    """Generalised covariance of the angle x(t) for the fitted noise (intrinsic order 1).

    For phase coefficients c with Σc = 0 and Σc·t = 0, Var(Σ c_i x(t_i)) = Σ_ij c_i c_j G(t_i−t_j)
    with G(h) = Q²·[h = 0] − N²|h|/2 + (B²/2π)·h²·ln|h| + K²|h|³/12. Each term reproduces its
    Allan variance exactly (3Q²/τ², N²/τ, 0.664²B², K²τ/3).
    """
    a = np.abs(h)
    with np.errstate(divide="ignore", invalid="ignore"):
        flicker = np.where(a > 0.0, a * a * np.log(np.where(a > 0.0, a, 1.0)), 0.0)
    return (
        np.where(a == 0.0, fit.quantization**2, 0.0)
        - fit.arw**2 * a / 2.0
        + fit.bias_instability**2 / (2.0 * math.pi) * flicker
        + fit.rate_random_walk**2 * a**3 / 12.0
    )


def _dwell_contrast(
    times: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Phase coefficients of Σ_k w_k·U_k where U_k = (x(t_{k+1}) − x(t_k))/(t_{k+1} − t_k)."""
    d = np.diff(times)
    c = np.zeros(times.size)
    c[1:] += weights / d
    c[:-1] -= weights / d
    return times, c


def _contrast_variance(times: NDArray[np.float64], c: NDArray[np.float64], fit: NoiseFit) -> float:
    g = _generalized_covariance(times[:, None] - times[None, :], fit)
    ramp = float(np.dot(c, fit.rate_ramp * times**2 / 2.0))  # deterministic drift response
    return max(0.0, float(c @ g @ c)) + ramp * ramp


def _scheme_variance(scheme: str, total: float, fit: NoiseFit) -> float:
    """Variance of the rate contrast per unit (2·Ω_h) heading sensitivity, best geometry."""
    if scheme in ("two_position", "adaptive"):
        span = total if scheme == "two_position" else total * ADAPTIVE_FINE_FRACTION
        t = np.array([0.0, span / 2.0, span])
        return _contrast_variance(*_dwell_contrast(t, np.array([1.0, -1.0])), fit) / 4.0
    if scheme == "symmetric_two_position":
        t = np.array([0.0, total / 4.0, 3.0 * total / 4.0, total])
        return _contrast_variance(*_dwell_contrast(t, np.array([0.5, -1.0, 0.5])), fit) / 4.0
    n = 4 if scheme == "four_position" else MULTI_POSITIONS
    t = np.linspace(0.0, total, n + 1)
    theta = 2.0 * math.pi * np.arange(n) / n
    var_c = _contrast_variance(*_dwell_contrast(t, 2.0 / n * np.cos(theta)), fit)
    var_s = _contrast_variance(*_dwell_contrast(t, 2.0 / n * np.sin(theta)), fit)
    return (var_c + var_s) / 2.0  # averaged over the heading


def predict_heading_sigma(
    curve: AllanCurve,
    fit: NoiseFit,
    latitude: float,
    total_time: ArrayLike | None = None,
    schemes: Sequence[str] = PREDICTED_SCHEMES,
) -> HeadingPrediction:
    """Heading 1σ to expect from this gyro against total measuring time T, per scheme.

    From the noise model fitted to the Allan curve, through the generalised covariance of the
    angle, for the best geometry (axis east–west for two-position schemes, |sin γ| = 1):
    two_position (0/180°, T/2 each) reduces exactly to THEORY.md's σ_A(T/2)/(√2·Ω_h) for any
    noise mix; symmetric_two_position is 0-180-0 with T/4, T/2, T/4; four_position and
    multi_position (8 positions) use equal dwells in turn, averaged over the heading; adaptive is
    two-position east–west for 75 % of T (its coarse stage only picks the geometry). Moves and
    settling are not counted. ``two_position_from_curve`` is the same two-position figure read
    from the measured curve itself.

    Args:
        curve: the measured Allan curve (rate in rad/s).
        fit: the noise model fitted to it.
        latitude: rad.
        total_time: grid of T (s); default 60 points from 4·τ_min to 4·τ_max of the curve.
        schemes: names out of ``PREDICTED_SCHEMES``.

    Raises:
        ConfigError: latitude within 0.1° of a pole or not finite, unknown scheme, T ≤ 0.
    """
    if not math.isfinite(latitude) or abs(latitude) > math.radians(89.9):
        raise ConfigError(
            f"latitude {latitude} rad: heading is undefined within 0.1° of a pole (Ω_h → 0)"
        )
    for s in schemes:
        if s not in PREDICTED_SCHEMES:
            raise ConfigError(f"unknown scheme '{s}' (choose from {', '.join(PREDICTED_SCHEMES)})")
    if total_time is None:
        grid = np.geomspace(4.0 * curve.tau[0], 4.0 * curve.tau[-1], 60)
    else:
        grid = np.asarray(total_time, dtype=np.float64)
        if grid.ndim != 1 or grid.size == 0 or not np.all(np.isfinite(grid) & (grid > 0.0)):
            raise ConfigError("total measuring times must be positive finite numbers")
    omega_h = EARTH_RATE * math.cos(latitude)
    sigma = {
        s: np.array([math.sqrt(_scheme_variance(s, float(t), fit)) / omega_h for t in grid])
        for s in schemes
    }
    half = grid / 2.0
    inside = (half >= curve.tau[0]) & (half <= curve.tau[-1])
    from_curve = np.full(grid.size, math.nan)
    from_curve[inside] = np.exp(
        np.interp(np.log(half[inside]), np.log(curve.tau), np.log(curve.adev))
    ) / (math.sqrt(2.0) * omega_h)
    best_time = {s: float(grid[int(np.argmin(v))]) for s, v in sigma.items()}
    best_sigma = {s: float(np.min(v)) for s, v in sigma.items()}
    return HeadingPrediction(
        total_time=grid,
        sigma=sigma,
        two_position_from_curve=from_curve,
        best_time=best_time,
        best_sigma=best_sigma,
        latitude=latitude,
    )
