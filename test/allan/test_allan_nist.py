"""Overlapping ADEV against the published NBS14 reference values, and the statistics around it."""

import math

import numpy as np
import pytest

from nfs_ros.core import allan
from nfs_ros.errors import ConfigError, EstimationError

# NBS14 10-point frequency data set and its overlapping ADEV at τ = 1, 2 (Stable32), from
# NIST SP 1065 "Handbook of Frequency Stability Analysis" p. 107 and W. J. Riley's test suite,
# as also used in allantools' tests/nbs14/test_nbs14_10point.py.
NBS14_10 = [892.0, 809.0, 823.0, 798.0, 671.0, 644.0, 883.0, 903.0, 677.0]
NBS14_10_OADEV = {1: 91.22945, 2: 85.95287}

# 1000-point set: OADEV at τ = 1, 10, 100 from NIST SP 1065 p. 108 (Riley, "The calculation of
# time domain frequency stability", Table III; allantools tests/nbs14/test_nbs14_1000point.py).
NBS14_1000_OADEV = {1: 2.922319e-01, 10: 9.159953e-02, 100: 3.241343e-02}


def nbs14_1000() -> np.ndarray:
    """SP 1065 generator: n[0] = 1234567890, n[i+1] = 16807·n[i] mod (2³¹ − 1), / (2³¹ − 1)."""
    n = [1234567890]
    for _ in range(999):
        n.append((16807 * n[-1]) % 2147483647)
    assert n[1:4] == [395529916, 1209410747, 633705974]  # the three values SP 1065 prints
    return np.array(n, dtype=np.float64) / 2147483647.0


def _check(tau: np.ndarray, adev: np.ndarray, reference: dict[int, float]) -> None:
    for t, ref in reference.items():
        (k,) = np.flatnonzero(np.isclose(tau, t))
        assert adev[k] == pytest.approx(ref, rel=1e-6), f"τ={t}"


@pytest.mark.parametrize("taus", ["octave", "decade", "all"])
def test_nbs14_10_point(taus: str) -> None:
    tau, adev = allan.oadev(NBS14_10, 1.0, taus=taus)
    _check(tau, adev, NBS14_10_OADEV)


@pytest.mark.parametrize("taus", ["decade", "all"])
def test_nbs14_1000_point_phase_path(taus: str) -> None:
    tau, adev = allan.oadev(nbs14_1000(), 1.0, taus=taus)
    _check(tau, adev, NBS14_1000_OADEV)


def test_nbs14_1000_point_octave_path_matches_phase_path() -> None:
    y = nbs14_1000()
    tau_o, adev_o = allan.oadev(y, 1.0, taus="octave")
    tau_a, adev_a = allan.oadev(y, 1.0, taus="all")
    _check(tau_o, adev_o, {1: NBS14_1000_OADEV[1]})
    idx = np.searchsorted(tau_a, tau_o)
    np.testing.assert_allclose(adev_o, adev_a[idx], rtol=1e-12)


def test_curve_with_confidence_brackets_the_estimate() -> None:
    curve = allan.allan_deviation(nbs14_1000(), 1.0)
    _check(curve.tau, curve.adev, {1: NBS14_1000_OADEV[1]})
    assert np.all(curve.adev_lo < curve.adev) and np.all(curve.adev < curve.adev_hi)
    assert np.all(np.diff(curve.edf) < 0)  # fewer degrees of freedom at longer τ
    # uniform random numbers are white: lag-1 ACF says α = 0 where it has 30 averages
    assert set(curve.alpha[curve.n_samples // curve.m >= 30].tolist()) == {0}


def test_chi2_quantiles_match_tables() -> None:
    # textbook table values (e.g. NIST/SEMATECH e-Handbook 1.3.6.7.4)
    assert allan.chi2_ppf(0.05, 10) == pytest.approx(3.940, abs=5e-4)
    assert allan.chi2_ppf(0.95, 10) == pytest.approx(18.307, abs=5e-4)
    assert allan.chi2_ppf(0.975, 1) == pytest.approx(5.024, abs=5e-4)
    assert allan.chi2_ppf(0.01, 100) == pytest.approx(70.065, abs=5e-4)


def test_chi2_against_scipy_when_available() -> None:
    stats = pytest.importorskip("scipy.stats")
    for p in (1e-4, 0.1587, 0.5, 0.8413, 0.999):
        for df in (0.5, 1.0, 2.7, 30.0, 1234.5, 5e4, 3e5):
            assert allan.chi2_ppf(p, df) == pytest.approx(stats.chi2.ppf(p, df), rel=1e-7)


def test_edf_white_fm_formula() -> None:
    # SP 1065 Table 5, white FM, N = 1001, m = 10
    n, m = 1001, 10
    expected = (3 * (n - 1) / (2 * m) - 2 * (n - 2) / n) * 4 * m * m / (4 * m * m + 5)
    assert allan.edf_oadev(n, m, 0) == pytest.approx(expected)
    assert allan.edf_oadev(n, 1, -1) > 100  # flicker FM at m = 1 grows with N
    with pytest.raises(ConfigError):
        allan.edf_oadev(n, m, 3)


def test_noise_identification_of_power_laws() -> None:
    rng = np.random.default_rng(5)
    white = rng.standard_normal(4000)
    assert allan.lag1_noise_alpha(white) == 0
    assert allan.lag1_noise_alpha(np.cumsum(white)) == -2
    assert allan.lag1_noise_alpha(np.diff(white)) == 2
    assert allan.lag1_noise_alpha(white[:20]) is None


def test_bad_input_is_refused() -> None:
    with pytest.raises(EstimationError, match="NaN"):
        allan.oadev([1.0, math.nan, 2.0, 3.0], 1.0)
    with pytest.raises(EstimationError, match="NaN"):
        allan.allan_deviation([1.0, math.inf, 2.0, 3.0], 1.0, taus="decade")
    with pytest.raises(ConfigError):
        allan.oadev([1.0, 2.0, 3.0], 0.0)
    with pytest.raises(ConfigError, match="O\\(n²\\)"):
        allan.averaging_factors(allan.ALL_TAUS_MAX_SAMPLES + 1, "all")
    with pytest.raises(ConfigError):
        allan.averaging_factors(100, "weekly")
    with pytest.raises(EstimationError):
        allan.oadev([1.0], 1.0)


def test_sampling_report_finds_gaps_and_jitter() -> None:
    t = np.arange(1000) * 0.01
    assert allan.check_sampling(t).regular
    gapped = np.delete(t, [100, 101, 102, 500])
    gapped[700] += 0.004
    r = allan.check_sampling(gapped)
    assert (r.gaps, r.missing_samples, r.non_monotonic) == (2, 4, 0)
    assert r.irregular == 2 and r.rate_hz == pytest.approx(100.0)
    assert not r.regular
    backwards = t.copy()
    backwards[10] = backwards[9]
    assert allan.check_sampling(backwards).non_monotonic == 1
