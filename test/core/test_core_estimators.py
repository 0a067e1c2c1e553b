"""Estimator: exact recovery on tilted bases, the error model by finite differences, the
reliability flags and refusals. Data from rigid-body rotations (rigid_body.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from rigid_body import OMEGA, rigid_dwells

from nfs_ros.core.estimators import coarse_azimuth, solve, solve_many, solve_positions
from nfs_ros.core.model import bias_mean_covariance
from nfs_ros.core.schemes import adaptive_coarse_positions, plan, plan_adaptive_fine
from nfs_ros.core.types import BUDGET_KEYS, SCHEMES, Dwell, ErrorModel, Fix
from nfs_ros.core.units import wrap_pi
from nfs_ros.errors import EstimationError

EM = ErrorModel.from_params(0.01, 0.01, 0.02, 100.0, 0.003, 0.003, tilt_bias_sigma_deg=0.05)
RAD = math.radians


def _scheme_dwells(scheme: str, gamma: float, lat: float, **kw: float) -> list[Dwell]:
    positions = plan(scheme, 60.0)
    angles = [p.angle for p in positions]
    if scheme == "adaptive":  # the fine stage as planned from the coarse heading (bias as zero:
        # rigid_dwells' 4 deg/h bias misplaces the pair by tens of degrees; the fix solves it)
        coarse = coarse_azimuth(rigid_dwells(gamma, lat, angles, **kw), latitude=lat, errors=EM)
        angles += [p.angle for p in plan_adaptive_fine(coarse, 60.0, angles[-1])]
    return rigid_dwells(gamma, lat, angles, **kw)


@pytest.mark.parametrize("scheme", SCHEMES)
@pytest.mark.parametrize("azimuth_deg", [0.0, 40.0, 90.0, 130.0, 180.0, 220.0, 310.0])
@pytest.mark.parametrize(("lat_deg", "roll_deg", "pitch_deg"),
                         [(48.0, 2.1, -1.7), (-33.0, -0.4, 2.9), (70.0, 2.9, 0.6)])
def test_exact_recovery_on_a_tilted_base(scheme: str, azimuth_deg: float, lat_deg: float,
                                         roll_deg: float, pitch_deg: float) -> None:
    az, lat = RAD(azimuth_deg), RAD(lat_deg)
    dwells = _scheme_dwells(scheme, az, lat, base_roll=RAD(roll_deg), base_pitch=RAD(pitch_deg))
    fix = solve(scheme, dwells, latitude=lat, errors=EM)
    assert abs(math.degrees(wrap_pi(fix.azimuth - az))) < 1e-6
    assert fix.gyro_bias == pytest.approx(2e-5, abs=1e-11)
    assert math.degrees(fix.base_roll) == pytest.approx(roll_deg, abs=1e-6)
    assert math.degrees(fix.base_pitch) == pytest.approx(pitch_deg, abs=1e-6)
    assert math.degrees(fix.base_tilt) == pytest.approx(
        math.degrees(math.acos(math.cos(RAD(roll_deg)) * math.cos(RAD(pitch_deg)))), abs=1e-6)
    assert not fix.ambiguous and fix.reliable, fix.warning
    assert set(fix.budget) == set(BUDGET_KEYS)
    assert math.isclose(sum(fix.budget.values()), fix.variance, rel_tol=1e-9)
    assert fix.variance > 0


def test_inclinometer_bias_is_estimated_with_the_base_normal() -> None:
    lat, az = RAD(60.0), RAD(75.0)
    bias = (RAD(0.04), RAD(-0.03))
    angles = [0.0, math.pi / 2, math.pi, 1.5 * math.pi]
    kw = {"base_roll": RAD(1.5), "base_pitch": RAD(-2.0)}
    clean = solve("four_position", rigid_dwells(az, lat, angles, **kw), latitude=lat, errors=EM)
    biased = solve("four_position", rigid_dwells(az, lat, angles, inclinometer_bias=bias, **kw),
                   latitude=lat, errors=EM)
    assert biased.azimuth == pytest.approx(clean.azimuth, abs=1e-7)  # bias ≈ up-vector offset
    assert biased.inclinometer_bias_roll == pytest.approx(bias[0], rel=1e-2)
    assert biased.inclinometer_bias_pitch == pytest.approx(bias[1], rel=1e-2)
    # ignoring the tilt costs about tan φ times the tilt (THEORY.md)
    level = [replace(d, roll=0.0, pitch=0.0, mean_rate_variance=1e-11)
             for d in rigid_dwells(az, lat, angles, **kw)]
    err = abs(wrap_pi(solve("four_position", level, latitude=lat, errors=EM).azimuth - az))
    assert err > 0.3 * math.tan(lat) * RAD(1.5)


def test_a_single_axis_falls_back_on_the_bias_prior() -> None:
    lat, az = RAD(45.0), RAD(60.0)
    dwells = rigid_dwells(az, lat, [0.0, math.pi], base_roll=RAD(1.0), base_pitch=RAD(0.5),
                          inclinometer_bias=(RAD(0.02), 0.0))
    fix = solve("two_position", dwells, latitude=lat, errors=EM)
    # opposite positions separate bias and base normal exactly
    assert fix.inclinometer_bias_roll == pytest.approx(RAD(0.02), rel=1e-2)
    assert math.degrees(fix.base_roll) == pytest.approx(1.0, abs=1e-5)


def _level_two(gamma: float, lat: float, **kw: float) -> list[Dwell]:
    return rigid_dwells(gamma, lat, [0.0, math.pi], **kw)


def _fd(gamma: float, lat: float, **kw: float) -> float:
    base = solve("two_position", _level_two(gamma, lat), latitude=lat, errors=EM)
    pert = solve("two_position", _level_two(gamma, lat, **kw), latitude=lat, errors=EM)
    return wrap_pi(pert.azimuth - base.azimuth)


@pytest.mark.parametrize("gamma_deg", [35.0, 110.0, 150.0])
def test_paper_first_order_terms_by_finite_differences(gamma_deg: float) -> None:
    g, lat = RAD(gamma_deg), RAD(45.0)
    omh = OMEGA * math.cos(lat)
    # eq. (6): bias change ε = b1 − b2 between the positions, on the second dwell
    eps = 1e-9
    dw = _level_two(g, lat)
    moved = [dw[0], replace(dw[1], mean_rate=dw[1].mean_rate - eps)]
    d6 = wrap_pi(solve("two_position", moved, latitude=lat, errors=EM).azimuth
                 - solve("two_position", dw, latitude=lat, errors=EM).azimuth)
    assert d6 == pytest.approx(-eps / (2 * omh * math.sin(g)), rel=1e-3)
    # eq. (10): dK = K_used − K_true = −s
    s = 1e-5
    assert _fd(g, lat, scale_error=s) == pytest.approx(-s / math.tan(g), rel=1e-3)
    # eq. (17): the 180° step really 180° + dθ; in CONTRACT's CCW frame dγ = −dθ/2 (paper: +)
    dth = 1e-5
    assert _fd(g, lat, true_offsets=[0.0, dth]) == pytest.approx(-dth / 2, rel=1e-3)  # type: ignore[arg-type]


@pytest.mark.parametrize("lat_deg", [45.0, -30.0, 65.0])
def test_latitude_sign_is_corrected(lat_deg: float) -> None:
    g, lat = RAD(60.0), RAD(lat_deg)
    d = 1e-6
    dwells = _level_two(g, lat)
    moved = solve("two_position", dwells, latitude=lat + d, errors=EM).azimuth
    still = solve("two_position", dwells, latitude=lat, errors=EM).azimuth
    expected = -math.tan(lat) * d / math.tan(g)  # THEORY.md; the paper prints +tan φ·dφ/tan γ
    assert wrap_pi(moved - still) == pytest.approx(expected, rel=1e-3)


def test_budget_matches_closed_forms() -> None:
    g, lat = RAD(70.0), RAD(40.0)
    omh = OMEGA * math.cos(lat)
    em = ErrorModel(latitude_sigma=1e-3, arw=0.0, bias_instability=2e-7, scale_factor_sigma=3e-4,
                    tilt_sigma=0.0, index_sigma=1e-4, zero_sigma=2e-4)
    fix = solve("two_position", _level_two(g, lat), latitude=lat, errors=em)
    s2 = math.sin(g) ** 2
    assert fix.budget["scale_factor"] == pytest.approx((3e-4 / math.tan(g)) ** 2, rel=1e-2)
    assert fix.budget["latitude"] == pytest.approx((math.tan(lat) * 1e-3 / math.tan(g)) ** 2,
                                                   rel=1e-2)
    assert fix.budget["indexing"] == pytest.approx(2 * (1e-4 / 2) ** 2 + 2e-4**2, rel=1e-2)
    c = bias_mean_covariance([0.0, 70.0], [60.0, 130.0], 2e-7)
    var_eps = c[0, 0] + c[1, 1] - 2 * c[0, 1]
    # the drifting bias counted once: its covariance, not a floor on each dwell as well
    assert fix.budget["drift"] == pytest.approx(var_eps / (4 * omh**2 * s2), rel=1e-2)
    assert fix.budget["noise"] == pytest.approx(2e-16 / (4 * omh**2 * s2), rel=1e-2)


@pytest.mark.parametrize("scheme", ["two_position", "four_position", "adaptive"])
def test_budget_of_each_source_by_finite_differences(scheme: str) -> None:
    """Each budget entry equals (Δγ/Δp)²·σ_p² with Δγ from re-solving perturbed data."""
    g, lat = RAD(130.0), RAD(55.0)
    kw = {"base_roll": RAD(2.0), "base_pitch": RAD(1.0)}
    quiet = ErrorModel(latitude_sigma=0.0, arw=1e-9, bias_instability=0.0, scale_factor_sigma=0.0,
                       tilt_sigma=1e-6, index_sigma=0.0, tilt_bias_sigma=0.0)
    dwells = _scheme_dwells(scheme, g, lat, **kw)
    angles = [d.angle for d in dwells]
    h = 1e-5
    scaled_tilt = [replace(d, roll=d.roll * (1 + 100 * h), pitch=d.pitch * (1 + 100 * h))
                   for d in dwells]
    cases = {  # source: (its error model, the data with the source at +1σ, latitude used)
        "scale_factor": (replace(quiet, scale_factor_sigma=h),
                         rigid_dwells(g, lat, angles, scale_error=h, **kw), lat),
        "latitude": (replace(quiet, latitude_sigma=h), dwells, lat + h),
        "indexing": (replace(quiet, zero_sigma=h),
                     rigid_dwells(g, lat, angles, true_offsets=[h] * len(angles), **kw), lat),
        "tilt": (replace(quiet, tilt_scale_sigma=100 * h), scaled_tilt, lat),
    }
    for key, (em, moved, latitude) in cases.items():
        fix = solve(scheme, dwells, latitude=lat, errors=em)
        shift = wrap_pi(solve(scheme, moved, latitude=latitude, errors=em).azimuth - fix.azimuth)
        assert fix.budget[key] == pytest.approx(shift**2, rel=0.05), key


def test_ambiguity_flag_and_alternative() -> None:
    lat = RAD(30.0)
    for gamma in (RAD(60.0), RAD(300.0)):
        fix = solve("two_position", _level_two(gamma, lat), latitude=lat, errors=EM)
        assert fix.ambiguous
        assert min(abs(wrap_pi(fix.azimuth - gamma)),
                   abs(wrap_pi(fix.azimuth_alternative - gamma))) < 1e-9
        assert abs(wrap_pi(fix.azimuth + fix.azimuth_alternative)) < 1e-9  # mirror about θ=0
        resolved = solve("two_position", rigid_dwells(gamma, lat, [0.0, math.pi, math.pi / 2]),
                         latitude=lat, errors=EM)
        assert not resolved.ambiguous and math.isnan(resolved.azimuth_alternative)
        assert abs(wrap_pi(resolved.azimuth - gamma)) < 1e-9


@pytest.mark.parametrize("scheme", ["two_position", "two_position_axis_only", "adaptive"])
def test_the_order_of_the_dwells_does_not_matter(scheme: str) -> None:
    """The same dwells (same times) listed in another order give the same fix: the quadrant
    dwell first, the mirror branch of an axis-only fix, the adaptive fine pair west first."""
    lat, gamma = RAD(40.0), RAD(35.0)
    kw = {"base_roll": RAD(1.0), "base_pitch": RAD(-0.5)}
    if scheme == "adaptive":
        dwells = _noisy(_scheme_dwells("adaptive", gamma, lat, **kw), 1e-14, 3)
        orders = [[0, 1, 3, 2], [3, 2, 1, 0]]
    else:
        angles = [0.0, math.pi] + ([math.pi / 2] if scheme == "two_position" else [])
        roles = ["main", "main", "quadrant"][: len(angles)]
        dwells = _noisy(rigid_dwells(gamma, lat, angles, roles=roles, **kw), 1e-14, 4)
        orders = [[2, 0, 1], [1, 2, 0]] if len(angles) == 3 else [[1, 0]]
    name = "two_position" if scheme.startswith("two") else scheme
    ref = solve(name, dwells, latitude=lat, errors=EM)
    for order in orders:
        fix = solve(name, [dwells[i] for i in order], latitude=lat, errors=EM)
        assert fix.azimuth == pytest.approx(ref.azimuth, abs=1e-9)
        assert fix.variance == pytest.approx(ref.variance, rel=1e-6)
        assert fix.ambiguous == ref.ambiguous
        if ref.ambiguous:
            assert fix.azimuth_alternative == pytest.approx(ref.azimuth_alternative, abs=1e-9)


def test_adaptive_coarse_stage_two_stops_place_the_pair_the_fix_solves_the_bias() -> None:
    """The coarse stage is 0-90 at dwell_time/4 (dwell_time/2 in all). Its heading, with the bias
    taken as zero, is exact without bias and off by at most asin(sqrt(2) b / Omega_h) with a bias
    b; the pair (axis east and west of it) starts at most 90 deg from the last stop; the fix over
    all four dwells solves the bias and gets the heading exactly wherever the pair went."""
    coarse = plan("adaptive", 30.0)
    assert [round(math.degrees(p.angle)) for p in coarse] == [0, 90]
    assert [p.dwell for p in coarse] == pytest.approx([7.5] * 2)
    lat = RAD(45.0)
    omega_h = 7.2921150e-5 * math.cos(lat)
    tilt = {"base_roll": RAD(1.5), "base_pitch": RAD(-0.8)}
    for k, gamma in enumerate(RAD(a) for a in range(0, 360, 30)):
        for bias in (0.0, 5e-6, -1.2e-5):  # 0, 1.0 and 2.5 deg/h
            kw = dict(tilt, bias=bias, dwell=7.5)
            stage = rigid_dwells(gamma, lat, [p.angle for p in coarse], **kw)
            azimuth = coarse_azimuth(stage, latitude=lat, errors=EM)
            bound = math.asin(math.sqrt(2.0) * abs(bias) / omega_h) + 1e-9
            assert abs(wrap_pi(azimuth - gamma)) <= bound
            first, second = plan_adaptive_fine(azimuth, 30.0, coarse[-1].angle)
            assert abs(wrap_pi(first.angle - math.pi / 2)) <= math.pi / 2 + 1e-9
            assert abs(wrap_pi(second.angle - first.angle)) == pytest.approx(math.pi)
            axes = sorted(math.degrees(wrap_pi(azimuth - p.angle)) for p in (first, second))
            assert axes == pytest.approx([-90.0, 90.0])
            angles = [p.angle for p in coarse] + [first.angle, second.angle]
            dwells = _timed(_noisy(rigid_dwells(gamma, lat, angles, **kw), 1e-16, k),
                            [7.5, 7.5, 30.0, 30.0])
            fix = solve("adaptive", dwells, latitude=lat, errors=EM)
            assert not fix.ambiguous and fix.reliable, fix.warning
            assert abs(wrap_pi(fix.azimuth - gamma)) < 5.0 * math.sqrt(fix.variance)
            assert fix.gyro_bias == pytest.approx(bias, abs=1e-7)


def test_three_coarse_stops_solve_the_bias_two_take_it_as_zero() -> None:
    """Where the configured bias could move the pair by more than 15 deg (2 sigma), the coarse
    stage makes a third stop (0-90-180 at dwell_time/6) and its heading solves the bias: exact
    with a bias of half the horizontal Earth rate, which moves the two-stop heading by degrees."""
    lat = RAD(75.0)
    em = replace(EM, bias_sigma=RAD(0.5) / 3600.0)
    assert adaptive_coarse_positions(RAD(45.0), em.bias_sigma) == 2
    assert adaptive_coarse_positions(RAD(68.0), em.bias_sigma) == 2
    assert adaptive_coarse_positions(RAD(-69.5), em.bias_sigma) == 3
    assert adaptive_coarse_positions(lat, em.bias_sigma) == 3
    assert adaptive_coarse_positions(math.nan, 0.0) == 3
    three = plan("adaptive", 30.0, coarse_positions=3)
    assert [round(math.degrees(p.angle)) for p in three] == [0, 90, 180]
    assert [p.dwell for p in three] == pytest.approx([5.0] * 3)
    bias = 0.5 * 7.2921150e-5 * math.cos(lat)
    for gamma in (RAD(a) for a in range(0, 360, 45)):
        kw = {"base_roll": RAD(1.0), "base_pitch": RAD(0.7), "bias": bias, "dwell": 5.0}
        solved = coarse_azimuth(rigid_dwells(gamma, lat, [p.angle for p in three], **kw),
                                latitude=lat, errors=em)
        assert abs(wrap_pi(solved - gamma)) < 1e-6
        zero = coarse_azimuth(rigid_dwells(gamma, lat, [0.0, math.pi / 2], **kw),
                              latitude=lat, errors=em)
        # a bias adds b to both rates: it moves the heading unless along (1, 1), at 45 and 225
        assert abs(wrap_pi(zero - gamma)) > RAD(1.0) or round(math.degrees(gamma)) in (45, 225)


def test_a_coarse_heading_needs_two_angles() -> None:
    lat = RAD(45.0)
    with pytest.raises(EstimationError, match="one angle"):
        coarse_azimuth(rigid_dwells(0.3, lat, [0.0, 0.0]), latitude=lat, errors=EM)


def _timed(dwells: list[Dwell], durations: list[float], gap: float = 3.0) -> list[Dwell]:
    """The dwells with these durations, one after the other with ``gap`` s between."""
    starts = np.cumsum([0.0] + [d + gap for d in durations[:-1]])
    return [replace(d, t_start=float(t), duration=t_len)
            for d, t, t_len in zip(dwells, starts, durations, strict=True)]


def _noisy(dwells: list[Dwell], var: float, seed: int) -> list[Dwell]:
    rng = np.random.default_rng(seed)
    return [replace(d, mean_rate=d.mean_rate + math.sqrt(var) * float(rng.standard_normal()),
                    mean_rate_variance=var) for d in dwells]


def test_quadrant_dwell_removes_the_singularity_at_the_axis() -> None:
    lat = RAD(45.0)
    em = replace(EM, arw=0.0, bias_instability=0.0)
    var = 1e-14  # (rad/s)² per dwell mean
    three = _noisy(rigid_dwells(0.0, lat, [0.0, math.pi, math.pi / 2]), var, 1)
    fix = solve("two_position", three, latitude=lat, errors=em)
    assert fix.reliable and not fix.ambiguous, fix.warning
    sigma_quadrant = math.sqrt(1.5 * var) / (OMEGA * math.cos(lat))  # 90° dwell vs the bias
    assert math.sqrt(fix.variance) == pytest.approx(sigma_quadrant, rel=0.1)
    # without it the arccos edge: flagged, variance from the exact posterior, not a tiny number
    edge = solve("two_position", three[:2], latitude=lat, errors=em)
    sigma_c = math.sqrt(2 * var) / (2 * OMEGA * math.cos(lat))
    assert not edge.reliable and "nonlinear" in edge.warning
    assert edge.variance > 0.1 * sigma_c  # ψ² ~ 2·|δc| at the edge, not σ_c²


def test_least_squares_near_the_pole_says_unreliable() -> None:
    lat = RAD(88.9)
    dwells = _noisy(rigid_dwells(1.0, lat, [0.0, math.pi / 2, math.pi, 1.5 * math.pi],
                                 dwell=75.0), (3.5e-6) ** 2 / 75.0, 2)
    fix = solve("four_position", dwells, latitude=lat,
                errors=replace(EM, arw=3.5e-6, bias_instability=0.0))
    assert not fix.reliable and "latitude" in fix.warning


def test_positions_that_cannot_tell_the_mirror_apart_are_flagged() -> None:
    lat = RAD(45.0)
    var = (3.5e-6) ** 2 / 60.0
    for scheme in ("multi_position", "two_position"):
        dwells = _noisy(rigid_dwells(RAD(60.0), lat, [0.0, RAD(1.5), math.pi]), var, 3)
        try:
            fix = solve(scheme, dwells, latitude=lat, errors=replace(EM, arw=3.5e-6))
        except EstimationError:
            continue  # refused is as good
        assert not fix.reliable and "second solution" in fix.warning
        assert math.sqrt(fix.variance) > RAD(1.0)  # the second solution is in the variance


def test_refuses_unsupported_data() -> None:
    lat = RAD(45.0)
    good = rigid_dwells(1.0, lat, [0.0, math.pi, math.pi / 2])
    with pytest.raises(EstimationError, match="non-finite"):
        solve("two_position", [replace(good[0], mean_rate=math.nan), *good[1:]], latitude=lat,
              errors=EM)
    with pytest.raises(EstimationError, match="one angle"):
        solve("two_position", good[:1], latitude=lat, errors=EM)
    with pytest.raises(EstimationError, match="needs"):
        solve("four_position", good, latitude=lat, errors=EM)
    with pytest.raises(EstimationError, match="do not fit"):
        solve("two_position", [replace(good[0], mean_rate=3 * OMEGA), *good[1:]],
              latitude=lat, errors=EM)
    with pytest.raises(EstimationError, match="latitude"):
        solve("two_position", good, latitude=RAD(90.0), errors=EM)
    with pytest.raises(EstimationError, match="unknown scheme"):
        solve("three_position", good, latitude=lat, errors=EM)


def test_solve_positions_names_the_scheme() -> None:
    lat = RAD(45.0)
    gamma = 2.5
    circle = rigid_dwells(gamma, lat, list(np.radians([10.0, 100.0, 190.0, 280.0, 330.0])))
    fix = solve_positions(circle, latitude=lat, errors=EM)
    assert fix.scheme == "multi_position" and abs(wrap_pi(fix.azimuth - gamma)) < 1e-9
    fix2 = solve_positions(_level_two(gamma, lat), latitude=lat, errors=EM)
    assert fix2.scheme == "two_position" and fix2.ambiguous


def test_solve_many_is_solve_for_each_fix() -> None:
    lat = RAD(40.0)
    fixes = [rigid_dwells(RAD(az), lat, [0.0, math.pi / 2, math.pi, 1.5 * math.pi],
                          base_roll=RAD(1.0), rate_variance=1e-14) for az in (10.0, 200.0)]
    fixes.append(rigid_dwells(1.0, lat, [0.0, math.pi, math.pi / 2]))
    fixes.append(fixes[0][:1])  # refused: one angle
    many = solve_many("multi_position", fixes, latitude=lat, errors=EM)
    assert isinstance(many[3], EstimationError) and "one angle" in str(many[3])
    for dwells, got in zip(fixes[:3], many[:3], strict=True):
        one = solve("multi_position", dwells, latitude=lat, errors=EM)
        assert isinstance(got, Fix)
        assert got.azimuth == pytest.approx(one.azimuth, abs=1e-12)
        assert got.variance == pytest.approx(one.variance, rel=1e-9)


def _white_dwells(samples: int, rows: int, rng: np.random.Generator) -> list[Dwell]:
    """``rows`` dwells of ``samples`` white-noise samples (unit variance) at 100 Hz."""
    from nfs_ros.core.accumulator import DwellAccumulator

    t = np.broadcast_to(np.arange(samples) / 100.0, (rows, samples))
    rate = rng.standard_normal((rows, samples))
    return [a.finish() for a in DwellAccumulator.from_arrays(np.zeros(rows), t, rate)]


@pytest.mark.parametrize("samples", [100, 1100, 2200, 6000])
def test_a_dwells_noise_estimate_has_the_degrees_of_freedom_it_says(samples: int) -> None:
    """Dwell.batch_variance of white noise is σ²/n·χ²_ν/ν with ν = Dwell.batch_dof (15-31 batches
    less one, as the accumulator merges them): its mean 1 and its variance 2/ν, in units of
    σ²/n. The noise test's pool takes its degrees of freedom from these."""
    dwells = _white_dwells(samples, 3000, np.random.default_rng(samples))
    dof = {d.batch_dof for d in dwells}
    assert len(dof) == 1 and 15 <= next(iter(dof)) <= 31
    ratio = np.array([d.batch_variance * samples for d in dwells])
    assert ratio.mean() == pytest.approx(1.0, abs=0.03)
    assert ratio.var() == pytest.approx(2.0 / next(iter(dof)), rel=0.15)


def test_the_noise_test_passes_white_noise_at_its_design_rate() -> None:
    """White noise at the configured ARW on the dwells of a fix on demand at 100 Hz (three 1 s
    coarse stops, fine legs of 2-22 s): each dwell's estimate of its mean's variance is
    N²/T·χ²_ν/ν, ν its own degrees of freedom (the accumulator's, as above). The pooled test
    must call it noisier at its false-alarm rate (0.135 %, one-sided 3σ; 0.16 % here: the
    pool's three-cumulant approximation). The test of bags recorded before `gyro.noise_test`
    pooled the estimates floored at N²/T (white noise then pools at 1.13 N² on average) against
    1 + 3·√(2/ν), ν from 15 per dwell: it called white noise noisier 0.55 % of the time here, and
    a fix on demand measured up to 1.6x as long as it needed."""
    from nfs_ros.core.estimators import NOISE_FALSE_ALARM, BatchInput, noise_level

    rng = np.random.default_rng(0)
    rows, dur = 40_000, np.array([1.0, 1.0, 1.0, 15.0, 22.0, 11.0, 6.0, 4.0, 2.0])
    nu = np.array([_white_dwells(round(d * 100), 1, rng)[0].batch_dof for d in dur], float)
    arw = 1e-6
    own = arw**2 / dur * rng.chisquare(nu, (rows, dur.size)) / nu
    zero = np.zeros((rows, dur.size))
    batch = BatchInput(
        theta=zero, rate=zero, t_start=zero, t_end=np.broadcast_to(dur, zero.shape),
        rate_var=np.maximum(own, arw**2 / dur), noise_var=own,
        noise_dof=np.broadcast_to(nu, zero.shape), roll=zero, pitch=zero, roll_var=zero,
        pitch_var=zero, latitude=np.zeros(rows),
    )  # fmt: skip
    errors = ErrorModel(0.0, arw, 0.0, 0.0, 0.0, 0.0)
    rates = {
        test: float(np.mean(noise_level(batch, replace(errors, noise_test=test)) > arw**2))
        for test in ("chi2", "normal")
    }
    assert 0.7 * NOISE_FALSE_ALARM < rates["chi2"] < 1.4 * NOISE_FALSE_ALARM, rates
    assert rates["normal"] > 3.0 * NOISE_FALSE_ALARM, rates  # what bags before it did
