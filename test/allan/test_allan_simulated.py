"""Noise terms recovered from the physics world's static gyro with known ARW, B and RRW.

Two records of 2²⁰ samples: one where the ARW and flicker regions are well apart (the −½ line
and the flat minimum are read there), one whose rate random walk dominates for two decades of
well-determined τ (the +½ line). The model fit is checked on both. Every term within 10 %.
"""

import math

import numpy as np
import pytest

from nfs_ros.core import allan
from nfs_ros.sim.physics import GyroSimConfig, simulate_static_gyro

N_SAMPLES = 1 << 20


Record = tuple[allan.AllanCurve, allan.NoiseTerms]


def _record(
    rate_hz: float,
    arw: float,
    bi: float,
    rrw: float,
    flicker_tau_min: float,
    flicker_tau_max: float,
    seed: float = 1,
) -> Record:
    cfg = GyroSimConfig(
        arw=arw,
        bias=1e-3,
        bias_instability=bi,
        rate_random_walk=rrw,
        scale_factor_error=0.0,
        quantization=0.0,
        rate_hz=rate_hz,
        flicker_tau_min=flicker_tau_min,
        flicker_tau_max=flicker_tau_max,
    )
    y = simulate_static_gyro(N_SAMPLES, cfg, int(seed))
    curve = allan.allan_deviation(y, rate_hz)
    return curve, allan.read_noise_terms(curve)


# 0.664·B = 1e-3 rad/s; ARW meets it at τ = 0.2 s, RRW at τ = 100 s (A) or 10 s (B)
A = {"rate_hz": 100.0, "arw": 4.5e-4, "bi": 1.5e-3, "rrw": 1.7e-4}
B = {"rate_hz": 10.0, "arw": 7e-4, "bi": 1.5e-3, "rrw": 5.5e-4}


@pytest.fixture(scope="module")
def record_a() -> Record:
    return _record(**A, flicker_tau_min=0.005, flicker_tau_max=2e3)


@pytest.fixture(scope="module")
def record_b() -> Record:
    return _record(**B, flicker_tau_min=0.05, flicker_tau_max=1e3)


def test_arw_and_bias_instability_readings(record_a: Record) -> None:
    _, terms = record_a
    assert terms.arw.value == pytest.approx(A["arw"], rel=0.10)
    assert terms.arw.observed and terms.arw.slope == pytest.approx(-0.5, abs=0.1)
    assert terms.arw.tau_range[0] <= terms.arw.tau <= terms.arw.tau_range[1]
    assert terms.bias_instability.value == pytest.approx(A["bi"], rel=0.10)
    assert terms.bias_instability.observed
    lo, hi = terms.bias_instability.tau_range
    assert lo < 2.0 and hi > 10.0  # the flat floor spans a decade and more


def test_fit_recovers_arw_and_bias_instability(record_a: Record) -> None:
    _, terms = record_a
    assert terms.fit.arw == pytest.approx(A["arw"], rel=0.10)
    assert terms.fit.bias_instability == pytest.approx(A["bi"], rel=0.10)


def test_rate_random_walk_reading_and_fit(record_b: Record) -> None:
    _, terms = record_b
    rrw = terms.rate_random_walk
    assert rrw.value == pytest.approx(B["rrw"], rel=0.10)
    assert rrw.observed and rrw.tau > 30.0
    assert terms.fit.rate_random_walk == pytest.approx(B["rrw"], rel=0.10)
    assert terms.fit.arw == pytest.approx(B["arw"], rel=0.10)
    assert terms.fit.bias_instability == pytest.approx(B["bi"], rel=0.10)


def test_confidence_interval_covers_the_model(record_b: Record) -> None:
    curve, terms = record_b
    model = terms.fit.adev(curve.tau)
    inside = (curve.adev_lo <= model) & (model <= curve.adev_hi)
    assert np.mean(inside) >= 0.5  # 1σ intervals: about two thirds should cover
    assert curve.alpha[curve.tau > 200].tolist() and set(curve.alpha[curve.tau > 200]) <= {-2, -1}


def test_heading_prediction_follows_theory(record_b: Record) -> None:
    curve, terms = record_b
    lat = math.radians(45.0)
    pred = allan.predict_heading_sigma(curve, terms.fit, lat, total_time=[20.0, 40.0, 300.0])
    omega_h = 7.2921150e-5 * math.cos(lat)
    # two positions: σ_γ = σ_A(T/2)/(√2·Ω_h) for any noise mix (THEORY.md), here on the model
    expected = terms.fit.adev(np.array([10.0, 20.0, 150.0])) / (math.sqrt(2.0) * omega_h)
    np.testing.assert_allclose(pred.sigma["two_position"], expected, rtol=1e-9)
    # the same figure read from the measured curve agrees within its scatter
    np.testing.assert_allclose(pred.two_position_from_curve, expected, rtol=0.15)
    # rate random walk: the symmetric 0-180-0 sequence beats plain two positions at long T
    assert pred.sigma["symmetric_two_position"][-1] < pred.sigma["two_position"][-1]
    full = allan.predict_heading_sigma(curve, terms.fit, lat)
    t_best = full.best_time["two_position"]
    assert full.total_time[0] < t_best < full.total_time[-1]


def test_white_noise_prediction_is_the_reference_bound() -> None:
    fit = allan.NoiseFit(0.0, 1e-6, 0.0, 0.0, 0.0, 0.0)
    curve = allan.allan_deviation(np.random.default_rng(2).standard_normal(4096) * 1e-5, 100.0)
    lat = math.radians(30.0)
    pred = allan.predict_heading_sigma(curve, fit, lat, total_time=[300.0])
    ref = 1e-6 / (7.2921150e-5 * math.cos(lat) * math.sqrt(300.0))
    assert pred.sigma["two_position"][0] == pytest.approx(ref, rel=1e-9)
    assert pred.sigma["symmetric_two_position"][0] == pytest.approx(ref, rel=1e-9)
    assert pred.sigma["four_position"][0] == pytest.approx(math.sqrt(2.0) * ref, rel=1e-9)
    assert pred.sigma["multi_position"][0] == pytest.approx(math.sqrt(2.0) * ref, rel=1e-9)
