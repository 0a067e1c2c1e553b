"""Estimators: exact recovery, the paper's error terms by finite differences, ambiguity, errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from nfs_ros.core.estimators import solve, solve_positions
from nfs_ros.core.model import bias_mean_covariance, sensed_earth_rate
from nfs_ros.core.schemes import PlannedPosition, plan_adaptive_fine
from nfs_ros.core.types import BUDGET_KEYS, SCHEMES, Dwell, ErrorModel
from nfs_ros.core.units import EARTH_RATE, wrap_pi
from nfs_ros.errors import EstimationError
from nfs_ros.sim.physics import BaseTilt, GyroSimConfig, InclinometerSimConfig, simulate_fix

NOISELESS = GyroSimConfig(arw=0.0, bias=2e-5, bias_instability=0.0, rate_random_walk=0.0,
                          scale_factor_error=0.0, quantization=0.0, rate_hz=20.0)
EM = ErrorModel.from_params(0.01, 0.01, 0.02, 100.0, 0.003, 0.003)
T = 60.0


def _dwell(theta: float, rate: float, t0: float, alpha: float = 0.0, role: str = "main",
           var: float = 1e-16) -> Dwell:
    return Dwell(angle=theta, mean_rate=rate, mean_rate_variance=var, duration=T, t_start=t0,
                 t_end=t0 + T, sample_count=1200, pitch=-alpha, role=role)


def _two(gamma: float, lat: float, *, bias2: float = 0.0, scale: float = 0.0,
         dtheta2: float = 0.0, alphas: tuple[float, float] = (0.0, 0.0),
         quadrant: bool = False) -> list[Dwell]:
    """Two-position dwells from the exact model; the second at true angle π + dtheta2."""
    u1 = sensed_earth_rate(gamma, 0.0, lat, alphas[0], scale)
    u2 = sensed_earth_rate(gamma, math.pi + dtheta2, lat, alphas[1], scale) + bias2
    out = [_dwell(0.0, float(u1), 0.0, alphas[0]), _dwell(math.pi, float(u2), 70.0, alphas[1])]
    if quadrant:
        u3 = sensed_earth_rate(gamma, math.pi / 2, lat, 0.0, scale)
        out.append(_dwell(math.pi / 2, float(u3), 140.0, role="quadrant"))
    return out


# The physics world (nfs_ros.sim) rotates the axis about the tilted base normal exactly; the
# full-circle estimators still use the small-tilt model of the axis (issue 10 item 1, est).
_TILT_PENDING = pytest.mark.xfail(reason="issue 10: exact 3-D tilt model pending", strict=False)


@pytest.mark.parametrize(
    "scheme,tilt_deg",
    [(s, (0.0, 0.0)) for s in SCHEMES]
    + [
        pytest.param(s, (0.4, -0.7), marks=() if "two_position" in s else (_TILT_PENDING,))
        for s in SCHEMES
    ],
)
@pytest.mark.parametrize("azimuth_deg", [40.0, 130.0, 220.0, 310.0])
@pytest.mark.parametrize("lat_deg", [48.0, -33.0])
def test_exact_recovery_without_noise(
    scheme: str, tilt_deg: tuple[float, float], azimuth_deg: float, lat_deg: float
) -> None:
    az, lat = math.radians(azimuth_deg), math.radians(lat_deg)

    def fine(coarse: list[Dwell]) -> list[PlannedPosition]:
        return plan_adaptive_fine(solve("four_position", coarse, latitude=lat, errors=EM), 4.0)

    dwells = simulate_fix(scheme, truth_azimuth=az, latitude=lat, gyro=NOISELESS, dwell_time=4.0,
                          seed=3, base=BaseTilt(*(math.radians(t) for t in tilt_deg)),
                          inclinometer=InclinometerSimConfig(0.0, 0.0, 0.0, 10.0), fine_plan=fine)
    fix = solve(scheme, dwells, latitude=lat, errors=EM)
    assert abs(wrap_pi(fix.azimuth - az)) < 1e-7
    assert abs(fix.gyro_bias - NOISELESS.bias) < 1e-9
    assert not fix.ambiguous and fix.reliable
    assert set(fix.budget) == set(BUDGET_KEYS)
    assert math.isclose(sum(fix.budget.values()), fix.variance, rel_tol=1e-9)
    assert fix.variance > 0


def _fd(gamma: float, lat: float, **kw: float) -> float:
    base = solve("two_position", _two(gamma, lat, quadrant=True), latitude=lat, errors=EM)
    pert = solve("two_position", _two(gamma, lat, quadrant=True, **kw), latitude=lat,  # type: ignore[arg-type]
                 errors=EM)
    return wrap_pi(pert.azimuth - base.azimuth)


@pytest.mark.parametrize("gamma_deg", [35.0, 110.0, 250.0])
def test_paper_first_order_terms_by_finite_differences(gamma_deg: float) -> None:
    g, lat = math.radians(gamma_deg), math.radians(45.0)
    omh = EARTH_RATE * math.cos(lat)
    eps = 1e-9
    # eq. (6): bias change ε = b1 − b2 between the positions
    assert _fd(g, lat, bias2=-eps) == pytest.approx(-eps / (2 * omh * math.sin(g)), rel=1e-3)
    # eq. (10): dK = K_used − K_true = −s
    s = 1e-5
    assert _fd(g, lat, scale=s) == pytest.approx(-s / math.tan(g), rel=1e-3)
    # eq. (17): the 180° step short by dθ; in CONTRACT's CCW frame dγ = −dθ/2 (paper: +dθ/2)
    dth = 1e-5
    assert _fd(g, lat, dtheta2=dth) == pytest.approx(-dth / 2, rel=1e-3)


@pytest.mark.parametrize("lat_deg", [45.0, -30.0, 65.0])
def test_latitude_sign_is_corrected(lat_deg: float) -> None:
    g, lat = math.radians(60.0), math.radians(lat_deg)
    d = 1e-6
    dwells = _two(g, lat, quadrant=True)
    moved = solve("two_position", dwells, latitude=lat + d, errors=EM).azimuth
    still = solve("two_position", dwells, latitude=lat, errors=EM).azimuth
    expected = -math.tan(lat) * d / math.tan(g)  # THEORY.md; the paper prints +tan φ·dφ/tan γ
    assert wrap_pi(moved - still) == pytest.approx(expected, rel=1e-3)


def test_budget_matches_closed_forms() -> None:
    g, lat = math.radians(70.0), math.radians(40.0)
    omh = EARTH_RATE * math.cos(lat)
    em = ErrorModel(latitude_sigma=1e-3, arw=0.0, bias_instability=2e-7, scale_factor_sigma=3e-4,
                    tilt_sigma=0.0, index_sigma=1e-4)
    fix = solve("two_position", _two(g, lat, quadrant=True), latitude=lat, errors=em)
    s2 = math.sin(g) ** 2
    assert fix.budget["scale_factor"] == pytest.approx((3e-4 / math.tan(g)) ** 2, rel=1e-3)
    assert fix.budget["latitude"] == pytest.approx((math.tan(lat) * 1e-3 / math.tan(g)) ** 2,
                                                   rel=1e-3)
    assert fix.budget["indexing"] == pytest.approx(2 * (1e-4 / 2) ** 2, rel=1e-3)
    c = bias_mean_covariance([0.0, 70.0], [T, 70.0 + T], 2e-7)
    var_eps = c[0, 0] + c[1, 1] - 2 * c[0, 1]
    assert fix.budget["drift"] == pytest.approx(var_eps / (4 * omh**2 * s2), rel=1e-3)
    assert fix.budget["noise"] == pytest.approx(2e-16 / (4 * omh**2 * s2), rel=1e-3)


def test_eq14_tilt_compensation_against_exact_model() -> None:
    g, lat = math.radians(50.0), math.radians(45.0)
    a1, a2 = math.radians(0.8), math.radians(-0.5)
    dwells = _two(g, lat, alphas=(a1, a2), quadrant=True)
    u1, u2 = dwells[0].mean_rate, dwells[1].mean_rate
    cos_g = ((u1 - u2) / EARTH_RATE - math.sin(lat) * (math.sin(a1) - math.sin(a2))) / (
        math.cos(lat) * (math.cos(a1) + math.cos(a2)))
    assert math.acos(cos_g) == pytest.approx(g, abs=1e-12)  # eq. (14) is exact in this model
    fix = solve("two_position", dwells, latitude=lat, errors=EM)
    assert fix.azimuth == pytest.approx(g, abs=1e-9)
    level = [replace(d, pitch=0.0) for d in dwells]  # ignoring the tilt costs ≈ tan φ·Δα-ish
    assert abs(solve("two_position", level, latitude=lat, errors=EM).azimuth - g) > 1e-3


def test_ambiguity_flag_and_alternative() -> None:
    lat = math.radians(30.0)
    for gamma in (math.radians(60.0), math.radians(300.0)):
        fix = solve("two_position", _two(gamma, lat), latitude=lat, errors=EM)
        assert fix.ambiguous
        assert min(abs(wrap_pi(fix.azimuth - gamma)),
                   abs(wrap_pi(fix.azimuth_alternative - gamma))) < 1e-9
        assert abs(wrap_pi(fix.azimuth + fix.azimuth_alternative)) < 1e-9  # mirror about θ=0
        resolved = solve("two_position", _two(gamma, lat, quadrant=True), latitude=lat, errors=EM)
        assert not resolved.ambiguous and math.isnan(resolved.azimuth_alternative)
        assert abs(wrap_pi(resolved.azimuth - gamma)) < 1e-9


def test_near_north_variance_is_honest() -> None:
    lat = math.radians(45.0)
    var = 1e-14  # (rad/s)² per dwell mean
    dwells = [replace(d, mean_rate_variance=var) for d in _two(1e-4, lat, quadrant=True)]
    fix = solve("two_position", dwells, latitude=lat, errors=replace(EM, arw=0.0))
    sigma_c = math.sqrt(2 * var) / (2 * EARTH_RATE * math.cos(lat))
    assert not fix.reliable and fix.warning
    assert fix.variance >= sigma_c  # ψ² ~ 2·σ_c at the edge, far above a linearised number


def test_refuses_unsupported_data() -> None:
    lat = math.radians(45.0)
    good = _two(1.0, lat, quadrant=True)
    with pytest.raises(EstimationError, match="non-finite"):
        solve("two_position", [replace(good[0], mean_rate=math.nan), *good[1:]], latitude=lat,
              errors=EM)
    with pytest.raises(EstimationError, match="needs"):
        solve("two_position", good[:1], latitude=lat, errors=EM)
    with pytest.raises(EstimationError, match="needs"):
        solve("four_position", good, latitude=lat, errors=EM)
    with pytest.raises(EstimationError, match="exceeds 1"):
        solve("two_position", [replace(good[0], mean_rate=3 * EARTH_RATE), *good[1:]],
              latitude=lat, errors=EM)
    with pytest.raises(EstimationError, match="latitude"):
        solve("two_position", good, latitude=math.radians(90.0), errors=EM)
    with pytest.raises(EstimationError, match="unknown scheme"):
        solve("three_position", good, latitude=lat, errors=EM)


def test_solve_positions_picks_a_method() -> None:
    lat = math.radians(45.0)
    gamma = 2.5
    circle = [_dwell(th, float(sensed_earth_rate(gamma, th, lat, 0.0)), 70.0 * k, role="")
              for k, th in enumerate(np.radians([10.0, 100.0, 190.0, 280.0, 330.0]))]
    fix = solve_positions(circle, latitude=lat, errors=EM)
    assert fix.scheme == "multi_position" and abs(wrap_pi(fix.azimuth - gamma)) < 1e-9
    axis = [replace(d, role="") for d in _two(gamma, lat)]
    fix2 = solve_positions(axis, latitude=lat, errors=EM)
    assert fix2.scheme == "two_position" and fix2.ambiguous
