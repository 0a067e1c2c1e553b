"""The noise-model fit and its intervals on simulated records of each type (issue 10 item 5).

Records of 2¹⁷ samples at 10 Hz (3.6 h; 100 Hz, 22 min for quantisation), fixed seeds. Bounds
are looser than the bench's targets on longer records (ARW 5 %, BI and RRW 20 %), but a fit
that takes a missing term from its neighbours, or a flat ARW/RRW crossing for a bias
instability, fails them.
"""

import math

import numpy as np
import pytest

from nfs_ros.bench.allan_records import BI, record, truth
from nfs_ros.core import allan

N_SAMPLES = 1 << 17
Fitted = tuple[allan.AllanCurve, allan.NoiseTerms, dict[str, float]]


def _fit(kind: str, rate_hz: float = 10.0, seed: int = 1) -> Fitted:
    curve = allan.allan_deviation(record(kind, N_SAMPLES, rate_hz, seed), rate_hz)
    return curve, allan.read_noise_terms(curve), truth(kind, rate_hz)


@pytest.fixture(scope="module")
def arw_rrw() -> Fitted:
    return _fit("arw+rrw")


def _check(terms: allan.NoiseTerms, true: dict[str, float], rel: dict[str, float]) -> None:
    for name, value in true.items():
        e = terms.fit.estimates[name]
        assert e.lo <= e.value <= e.hi, name
        if value > 0.0:
            assert e.detected, name
            assert e.value == pytest.approx(value, rel=rel[name]), name
        else:
            assert not e.detected and e.value == 0.0 == getattr(terms.fit, name), name


def test_arw_plus_rrw_has_no_bias_instability(arw_rrw: Fitted) -> None:
    _, terms, true = arw_rrw
    _check(terms, true, {"arw": 0.05, "rate_random_walk": 0.3})
    # the flat minimum where ARW and RRW cross is no bias instability: the IEEE reading there is
    # only a bound, and the fit's bound on B is far below it
    reading = terms.bias_instability
    assert math.isfinite(reading.value) and not reading.observed
    assert terms.fit.estimates["bias_instability"].hi < 0.5 * reading.value
    assert terms.rate_random_walk.observed  # the +½ line is confirmed by the fit


def test_arw_plus_bias_instability() -> None:
    _, terms, true = _fit("arw+bi")
    _check(terms, true, {"arw": 0.05, "bias_instability": 0.2})
    assert terms.bias_instability.observed


def test_arw_plus_bias_instability_plus_rrw() -> None:
    _, terms, true = _fit("arw+bi+rrw", seed=2)
    _check(terms, true, {"arw": 0.05, "bias_instability": 0.2, "rate_random_walk": 0.4})


def test_quantization_plus_arw() -> None:
    _, terms, true = _fit("quantization+arw", rate_hz=100.0)
    _check(terms, true, {"arw": 0.05, "quantization": 0.1})


def test_generated_bias_instability_reads_as_ieee_952() -> None:
    """The simulator's flicker (a Gauss–Markov bank over decades) has the flat floor 0.664·B."""
    rate_hz = 10.0
    curve = allan.allan_deviation(_bi_only(), rate_hz)
    floor = curve.adev[(curve.tau >= 5.0) & (curve.tau <= 500.0)]
    np.testing.assert_allclose(floor / allan.BIAS_INSTABILITY_FACTOR, BI, rtol=0.15)
    assert np.median(floor) / allan.BIAS_INSTABILITY_FACTOR == pytest.approx(BI, rel=0.07)


def _bi_only() -> np.ndarray:
    from nfs_ros.bench.allan_records import GyroSimConfig, simulate_static_gyro

    config = GyroSimConfig(
        arw=0.0, bias=0.0, bias_instability=BI, rate_random_walk=0.0, scale_factor_error=0.0,
        quantization=0.0, rate_hz=10.0, flicker_tau_min=0.2, flicker_tau_max=2.0e5,
    )  # fmt: skip
    return simulate_static_gyro(N_SAMPLES, config, 3)


def test_white_noise_is_arw_only() -> None:
    rng = np.random.default_rng(5)
    curve = allan.allan_deviation(rng.standard_normal(N_SAMPLES) * 1e-4, 100.0)
    fit = allan.fit_noise_model(curve)
    assert fit.arw == pytest.approx(1e-5, rel=0.02)
    assert [n for n, e in fit.estimates.items() if e.detected] == ["arw"]
    assert 0.3 < fit.reduced_chi2 < 3.0
