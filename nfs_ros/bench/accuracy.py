"""`./nfs bench accuracy`: the estimators against the physics world, cell by cell.

Every fix is simulated sample by sample in the physics world (nfs_ros.sim.physics: rotation
matrices of a tilted base, turntable and sensitive axis, coloured gyro noise, inclinometer on the
platform), cut into dwells by core.accumulator.DwellAccumulator with the segmenter's floors, and
solved by core.estimators (batch_input + solve_batch: the code under solve(), which the
orchestrator and replay call). Nothing here uses the estimator's measurement model.

Sections:
- ``white``: ARW only, level base, exact encoder, known latitude and scale. Efficiency = pooled
  Cramér–Rao bound / pooled RMS (CRB of γ and a constant bias with the Earth-rate magnitude known,
  every dwell, numeric Fisher information); rms/ref against the absolute bound N/(Ω_h√T); the
  time to reach a target σ against the Cramér–Rao minimum (N/(Ω_h σ))².
- ``all``: every source the error model has a parameter for, drawn per fix: bases tilted up to
  the tilt guard in any direction, bias instability, rate random walk, linear drift, scale factor,
  inclinometer noise, per-stop repeatability and bias, indexing, encoder zero, latitude error,
  axis elevation misalignment, stage ringing. NEES and 95 % coverage per cell (heading × latitude):
  pooled, the worst cell, and how many cells fall outside [0.8, 1.25] and [90, 98] %.
- ``long``: 300 s and 900 s dwells per position, KVH grade with bias instability (all sources).
- ``geometry``: noise-free fixes on bases tilted up to tilt.limit_deg: the largest heading error
  against 0.1 σ of a navigation-grade fix of the same schedule.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core import estimators
from nfs_ros.core.config import PARAM_SPECS, OrchestratorConfig
from nfs_ros.core.schemes import adaptive_coarse_positions, plan, plan_adaptive_fine, planned_stops
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.types import SCHEMES, Dwell, Fix
from nfs_ros.core.units import (
    EARTH_RATE,
    deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s,
    deg_per_h_to_rad_per_s,
    deg_per_sqrt_h_to_rad_per_sqrt_s,
    wrap_pi,
)
from nfs_ros.errors import EstimationError
from nfs_ros.sim.physics import BaseTilt, FixRun, GyroSimConfig, InclinometerSimConfig, Rig
from nfs_ros.sim.stage import TurntableSimConfig

Array = NDArray[np.float64]

HEADINGS_DEG = tuple(range(0, 360, 15))
LATITUDES_DEG = (0.0, 30.0, 60.0, 75.0)
GRADES = {  # name: (ARW °/√h, bias instability °/h, rate random walk °/h/√h)
    "nav": (0.002, 0.005, 0.0005),
    "kvh": (0.012, 0.05, 0.005),
}
TOTAL_TIME = 300.0  # s of dwelling per fix, every scheme
MULTI_POSITIONS = 6
SETTLE = 2.0  # s after arrival (the orchestrator's default settle_time)
NEES_BAND = (0.8, 1.25)
COVERAGE_BAND = (0.90, 0.98)
TARGET_SIGMA_DEG = 0.1  # for the time-to-target figure (commercial north finders: 0.05-0.1°)
Z95 = 1.959964
#: The error model's 1σ sources for "all" (contract parameter names). A name the orchestrator
#: does not know (yet) is neither simulated nor handed to the error model.
ALL_SOURCES: dict[str, float] = {
    "latitude_sigma_deg": 0.01,
    "gyro.scale_factor_error_ppm": 300.0,
    "tilt.sigma_deg": 0.003,
    "turntable.index_sigma_deg": 0.003,
    "tilt.bias_sigma_deg": 0.003,
    "tilt.scale_factor_error_ppm": 2000.0,
    "turntable.zero_sigma_deg": 0.003,
    "gyro.drift_rate_sigma_deg_per_h_per_h": 0.02,
    "tilt.misalignment_deg": 0.05,
}
INCLINOMETER_NOISE_DEG = 0.002  # per reading
INCLINOMETER_HZ = 1.0
AXIS_ELEVATION_SIGMA_DEG = 0.05  # a constant along the normal: the bias absorbs it
TURN_ON_BIAS_DEG_PER_H = 0.5
STAGE = TurntableSimConfig(
    max_rate=math.radians(30.0),
    acceleration=math.radians(60.0),
    settle_time=0.2,
    ringing_amplitude=5e-6,
    ringing_frequency=8.0,
    ringing_decay=0.2,
)


def dwell_time_for(scheme: str) -> float:
    """dwell_time that makes the scheme dwell TOTAL_TIME in all (quadrant dwell included)."""
    return TOTAL_TIME / planned_stops(scheme, 1.0, positions=MULTI_POSITIONS)[1]


def known(name: str) -> bool:
    """The orchestrator has this error-model parameter."""
    return name in PARAM_SPECS


@dataclass(frozen=True)
class Setting:
    """What one batch of fixes simulates."""

    grade: str
    sources: dict[str, float]  # contract parameter -> 1σ (only known names)
    tilt_max_deg: float  # base tilt magnitude drawn uniformly in [0, this]
    colored: bool  # bias instability, RRW (and drift when the error model has it)
    noise: bool = True  # False: noise-free (geometry section)

    def config(self) -> OrchestratorConfig:
        """The orchestrator's parameters of this setting (the error model the fix is solved
        with, the segmenter's floors)."""
        arw, bi, rrw = GRADES[self.grade]
        values: dict[str, Any] = {
            "gyro.arw_deg_per_sqrt_h": arw,
            "gyro.bias_instability_deg_per_h": bi if self.colored else 0.0,
            "gyro.rate_random_walk_deg_per_h_per_sqrt_h": rrw if self.colored else 0.0,
            "settle_time": SETTLE,
        }
        for name in ALL_SOURCES:
            if known(name):
                values[name] = self.sources.get(name, 0.0)
        return OrchestratorConfig.from_mapping(values)


def _sigma(setting: Setting, name: str) -> float:
    return setting.sources.get(name, 0.0) if known(name) else 0.0


def solve_many(
    scheme: str, fixes: Sequence[Sequence[Dwell]], latitudes: Array, config: OrchestratorConfig
) -> list[Fix | EstimationError]:
    """solve() of every fix (core.estimators.solve_many: one solve_batch per layout)."""
    return estimators.solve_many(
        scheme, fixes, latitude=[float(x) for x in latitudes], errors=config.error_model()
    )


def _floors(config: OrchestratorConfig) -> tuple[float, float]:
    # the dwell statistics exactly as the orchestrator's and replay's segmenter finish them
    return DwellSegmenter.for_config(config)._arw_floor, 0.0


def simulated_runs(
    setting: Setting,
    gamma: float,
    phi: float,
    runs: int,
    rng: np.random.Generator,
    *,
    rate_hz: float,
    tilts: tuple[Array, Array] | None = None,
    record: bool = False,
) -> tuple[FixRun, Array, Array]:
    """``runs`` rigs of one cell (heading γ0, latitude φ, rad) at rest, every source of the
    setting drawn per run: (the physics runs, the latitude each fix uses, the encoder zeros);
    ``record``: keep the raw streams (runs must be 1)."""
    arw_d, bi_d, rrw_d = GRADES[setting.grade]
    cfg = setting.config()
    d2r = math.radians
    r = runs
    if tilts is None:
        tilts = rng.uniform(0.0, d2r(setting.tilt_max_deg), r), rng.uniform(0, 2 * math.pi, r)
    base = BaseTilt.from_tilt(*tilts)
    elevation = rng.standard_normal(r) * d2r(AXIS_ELEVATION_SIGMA_DEG) * setting.noise
    rig = Rig(np.full(r, gamma), phi, base, (np.zeros(r), elevation))
    gyro = GyroSimConfig(
        arw=deg_per_sqrt_h_to_rad_per_sqrt_s(arw_d) * setting.noise,
        bias_instability=deg_per_h_to_rad_per_s(bi_d) * setting.colored * setting.noise,
        rate_random_walk=deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s(rrw_d)
        * setting.colored
        * setting.noise,
        rate_hz=rate_hz,
    )
    drift_sigma = deg_per_h_to_rad_per_s(_sigma(setting, "gyro.drift_rate_sigma_deg_per_h_per_h"))
    incl = InclinometerSimConfig(
        noise=d2r(INCLINOMETER_NOISE_DEG) * setting.noise, bias_roll=0.0, bias_pitch=0.0,
        rate_hz=INCLINOMETER_HZ,
    )
    stage = replace(
        STAGE,
        index_sigma=d2r(_sigma(setting, "turntable.index_sigma_deg")),
        zero_offset=0.0,
    )
    zero = rng.standard_normal(r) * d2r(_sigma(setting, "turntable.zero_sigma_deg"))
    tilt_bias = rng.standard_normal((2, r)) * d2r(_sigma(setting, "tilt.bias_sigma_deg"))
    run = FixRun(
        rig,
        gyro,
        rng,
        runs=r,
        inclinometer=incl,
        turntable=stage,
        gyro_bias=rng.standard_normal(r) * deg_per_h_to_rad_per_s(TURN_ON_BIAS_DEG_PER_H),
        gyro_drift=rng.standard_normal(r) * drift_sigma / 3600.0,
        scale_factor_error=rng.standard_normal(r)
        * 1e-6
        * _sigma(setting, "gyro.scale_factor_error_ppm"),
        floors=_floors(cfg),
        zero_offset=zero,
        tilt_bias=(tilt_bias[0], tilt_bias[1]),
        tilt_scale=rng.standard_normal(r) * 1e-6 * _sigma(setting, "tilt.scale_factor_error_ppm"),
        tilt_repeatability=d2r(_sigma(setting, "tilt.sigma_deg")),
        tilt_mount_yaw=rng.standard_normal(r) * d2r(_sigma(setting, "tilt.misalignment_deg")),
        record=record,
    )
    lat_used = phi + rng.standard_normal(r) * d2r(_sigma(setting, "latitude_sigma_deg"))
    return run, lat_used, zero


def simulate_cell(
    scheme: str,
    heading_deg: float,
    latitude_deg: float,
    runs: int,
    setting: Setting,
    rng: np.random.Generator,
    *,
    rate_hz: float,
    dwell: float | None = None,
    tilts: tuple[Array, Array] | None = None,
) -> dict[str, Array]:
    """``runs`` fixes of one cell through the physics and the estimator; base tilts drawn
    uniformly up to the setting's maximum in any direction, or ``tilts`` (magnitude, direction)."""
    gamma, phi = math.radians(heading_deg), math.radians(latitude_deg)
    cfg = setting.config()
    r = runs
    run, lat_used, zero = simulated_runs(setting, gamma, phi, r, rng, rate_hz=rate_hz, tilts=tilts)
    d = dwell if dwell is not None else dwell_time_for(scheme)
    # the adaptive coarse stops as the orchestrator chooses them at this latitude
    stops = adaptive_coarse_positions(phi, cfg.error_model().bias_sigma)
    schedule = plan(scheme, d, positions=MULTI_POSITIONS, coarse_positions=stops)
    fixes = run.visit_plan(schedule, settle=SETTLE)
    if scheme == "adaptive":
        coarse = estimators.coarse_azimuth_many(
            fixes, latitude=[float(x) for x in lat_used], errors=cfg.error_model()
        )
        # the nearer of the pair first from the last coarse stop, as the orchestrator does
        last = [f[-1].angle for f in fixes]
        fine = [plan_adaptive_fine(float(c), d, h) for c, h in zip(coarse, last, strict=True)]
        angles = np.array([[p.angle for p in f] for f in fine])
        more = run.visit(angles, [d, d], ["fine", "fine"], settle=SETTLE)
        fixes = [a + b for a, b in zip(fixes, more, strict=True)]
    res = solve_many(scheme, fixes, lat_used, cfg)
    valid = np.array([isinstance(f, Fix) for f in res])
    got = [f if isinstance(f, Fix) else None for f in res]
    azimuth = np.array([f.azimuth if f else math.nan for f in got])
    variance = np.array([f.variance if f else math.nan for f in got])
    reliable = np.array([bool(f and f.reliable) for f in got])
    theta = np.array([[x.angle for x in f] for f in fixes]) + zero[:, None]
    dur = np.array([[x.duration for x in f] for f in fixes])
    omh = EARTH_RATE * math.cos(phi)
    arw = deg_per_sqrt_h_to_rad_per_sqrt_s(GRADES[setting.grade][0])
    return {
        "err": np.asarray(wrap_pi(azimuth - gamma)),
        "var": variance,
        "valid": valid.astype(float),
        "reliable": reliable.astype(float),
        "bound": _crb(gamma, theta, dur, omh, arw),
        "ref": np.full(r, arw / (omh * math.sqrt(dur.sum(axis=1).mean()))),
        "time": np.full(r, run.samples / rate_hz),
    }


def _crb(gamma: float, theta: Array, dur: Array, omh: float, arw: float) -> Array:
    """CRB of γ with an unknown constant bias, white noise, every dwell: rows (R,)."""
    w = dur / arw**2
    dg = -omh * np.sin(gamma - theta)
    f_gg, f_gb, f_bb = (w * dg * dg).sum(axis=1), (w * dg).sum(axis=1), w.sum(axis=1)
    det = f_gg * f_bb - f_gb**2
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(det > 1e-12 * f_gg * f_bb, np.sqrt(f_bb / det), np.inf)


# ---- summaries -------------------------------------------------------------------------------


def _cells_summary(cells: dict[tuple[float, float], dict[str, Array]]) -> dict[str, Any]:
    """Pooled and per-cell NEES/coverage (valid fixes), worst cells, counts outside the bands."""
    per: list[dict[str, Any]] = []
    pooled: dict[str, list[NDArray[Any]]] = {k: [] for k in ("e2", "var", "cov", "rel", "valid")}
    for (h, lat), d in sorted(cells.items()):
        ok = d["valid"] > 0.5
        e2, var = d["err"][ok] ** 2, d["var"][ok]
        cover = np.abs(d["err"][ok]) <= Z95 * np.sqrt(var)
        rel = d["reliable"][ok] > 0.5
        per.append(
            {
                "heading_deg": h,
                "latitude_deg": lat,
                "runs": int(ok.size),
                "refused": float(1 - ok.mean()),
                "nees": float(np.mean(e2 / var)) if ok.any() else math.nan,
                "nees_reliable": float(np.mean((e2 / var)[rel])) if rel.any() else math.nan,
                "coverage": float(np.mean(cover)) if ok.any() else math.nan,
                "unreliable": float(1 - rel.mean()) if ok.any() else math.nan,
                "rms_deg": math.degrees(math.sqrt(float(np.mean(e2)))) if ok.any() else math.nan,
                "sigma_deg": math.degrees(math.sqrt(float(np.mean(var))))
                if ok.any()
                else math.nan,
            }
        )
        pooled["e2"].append(e2)
        pooled["var"].append(var)
        pooled["cov"].append(cover)
        pooled["rel"].append(rel)
        pooled["valid"].append(ok)
    e2, var = np.concatenate(pooled["e2"]), np.concatenate(pooled["var"])
    rel = np.concatenate(pooled["rel"])
    nees = np.array([c["nees"] for c in per])
    cov = np.array([c["coverage"] for c in per])
    worst_nees = per[int(np.nanargmax(np.abs(np.log(nees))))]
    worst_cov = per[int(np.nanargmax(np.abs(cov - 0.95)))]
    runs = per[0]["runs"]
    return {
        "cells": per,
        "nees": float(np.mean(e2 / var)),
        "nees_reliable": float(np.mean((e2 / var)[rel])) if rel.any() else math.nan,
        "coverage": float(np.mean(np.concatenate(pooled["cov"]))),
        "unreliable": float(1 - rel.mean()),
        "refused": float(1 - np.concatenate(pooled["valid"]).mean()),
        "rms_deg": math.degrees(math.sqrt(float(np.mean(e2)))),
        "worst_nees": worst_nees,
        "worst_coverage": worst_cov,
        "cells_nees_out": int(
            np.sum((nees < NEES_BAND[0]) | (nees > NEES_BAND[1]) | np.isnan(nees))
        ),
        "cells_coverage_out": int(
            np.sum((cov < COVERAGE_BAND[0]) | (cov > COVERAGE_BAND[1]) | np.isnan(cov))
        ),
        "cell_count": len(per),
        "chance_band": _chance_band(runs),
        "chance_outside": [len(per) * p for p in _chance_outside(runs)],
    }


def _chance_band(runs: int) -> tuple[float, float]:
    """2.5/97.5 % quantiles of a cell's mean NEES for a perfectly calibrated estimator
    (χ²_runs / runs), to read the per-cell figures against."""
    from scipy.stats import chi2

    return float(chi2.ppf(0.025, runs) / runs), float(chi2.ppf(0.975, runs) / runs)


def _chance_outside(runs: int) -> tuple[float, float]:
    """Probability that a perfectly calibrated cell of ``runs`` fixes falls outside the NEES band
    and outside the coverage band by chance alone (χ² and binomial)."""
    from scipy.stats import binom, chi2

    nees = chi2.cdf(NEES_BAND[0] * runs, runs) + chi2.sf(NEES_BAND[1] * runs, runs)
    lo, hi = math.ceil(COVERAGE_BAND[0] * runs), math.floor(COVERAGE_BAND[1] * runs)
    cover = binom.cdf(lo - 1, runs, 0.95) + binom.sf(hi, runs, 0.95)
    return float(nees), float(cover)


@dataclass
class SchemeReport:
    """Everything measured for one scheme."""

    scheme: str
    white: dict[str, Any]
    all_sources: dict[str, Any]
    long: dict[str, float]
    geometry: dict[str, float]


def _white(
    scheme: str, runs: int, rng: np.random.Generator, rate_hz: float,
    headings: Sequence[float] = HEADINGS_DEG,
) -> dict[str, Any]:
    setting = Setting("kvh", {}, 0.0, colored=False)
    parts = [
        simulate_cell(scheme, h, lat, runs, setting, rng, rate_hz=rate_hz)
        for lat in LATITUDES_DEG
        for h in headings
    ]
    d = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    ok = d["valid"] > 0.5
    e2, b = d["err"][ok] ** 2, d["bound"][ok]
    finite = np.isfinite(b)
    rms = math.sqrt(float(np.mean(e2)))
    bound = math.sqrt(float(np.mean(b[finite] ** 2))) if finite.any() else math.inf
    ref = math.sqrt(float(np.mean(d["ref"][ok] ** 2)))
    ratio = rms / ref
    # time to a target σ: T ∝ 1/σ² for white noise; CR minimum (N/(Ω_h σ))² at φ = 45°
    arw = deg_per_sqrt_h_to_rad_per_sqrt_s(GRADES["kvh"][0])
    omh45 = EARTH_RATE * math.cos(math.radians(45.0))
    t_min = (arw / (omh45 * math.radians(TARGET_SIGMA_DEG))) ** 2
    overhead = float(np.mean(d["time"])) - TOTAL_TIME
    return {
        "runs": int(ok.sum()),
        "rms_deg": math.degrees(rms),
        "bound_deg": math.degrees(bound),
        "efficiency": bound / rms,
        "rms_over_ref": ratio,
        "nees": float(np.mean(e2 / d["var"][ok])),
        "time_factor": ratio**2,
        "t_min_s": t_min,
        "t_needed_s": t_min * ratio**2,
        "t_total_s": t_min * ratio**2 + overhead,
    }


def _all(
    scheme: str, grade: str, runs: int, rng: np.random.Generator, rate_hz: float,
    headings: Sequence[float] = HEADINGS_DEG,
) -> dict[str, Any]:
    limit = float(OrchestratorConfig.from_mapping({}).tilt_limit_deg)
    setting = Setting(grade, dict(ALL_SOURCES), 0.95 * limit, colored=True)
    cells = {
        (float(h), float(lat)): simulate_cell(scheme, h, lat, runs, setting, rng, rate_hz=rate_hz)
        for lat in LATITUDES_DEG
        for h in headings
    }
    return _cells_summary(cells)


def _long(scheme: str, runs: int, rng: np.random.Generator, rate_hz: float) -> dict[str, float]:
    limit = float(OrchestratorConfig.from_mapping({}).tilt_limit_deg)
    setting = Setting("kvh", dict(ALL_SOURCES), 0.95 * limit, colored=True)
    out: dict[str, float] = {}
    for dwell in (300.0, 900.0):
        cells = {
            (float(h), 45.0): simulate_cell(
                scheme, h, 45.0, runs, setting, rng, rate_hz=rate_hz, dwell=dwell
            )
            for h in range(0, 360, 30)
        }
        s = _cells_summary(cells)
        out[f"nees_{dwell:g}s"] = s["nees"]
        out[f"coverage_{dwell:g}s"] = s["coverage"]
    return out


def _geometry(scheme: str, rng: np.random.Generator, rate_hz: float) -> dict[str, float]:
    """Noise-free fixes, bases tilted up to the guard: max |error| / (0.1 σ of a nav fix)."""
    limit = float(OrchestratorConfig.from_mapping({}).tilt_limit_deg)
    worst, worst_deg = 0.0, 0.0
    for tilt in (limit / 3, 2 * limit / 3, limit):
        setting = Setting("nav", {}, tilt, colored=False, noise=False)
        for lat in LATITUDES_DEG:
            for h in range(0, 360, 30):
                directions = np.linspace(0.0, 2 * math.pi, 8, endpoint=False)
                d = simulate_cell(
                    scheme, float(h), lat, 8, setting, rng, rate_hz=rate_hz,
                    tilts=(np.full(8, math.radians(tilt)), directions),
                )
                ok = d["valid"] > 0.5
                if not ok.any():
                    continue
                ratio = np.abs(d["err"][ok]) / (0.1 * np.sqrt(d["var"][ok]))
                worst = max(worst, float(ratio.max()))
                worst_deg = max(worst_deg, math.degrees(float(np.abs(d["err"][ok]).max())))
    return {"max_error_over_tenth_sigma": worst, "max_error_deg": worst_deg}


def run_bench(
    schemes: Sequence[str],
    runs: int,
    seed: int,
    rate_hz: float,
    long_runs: int,
    grade: str,
    progress: Callable[[str], None] = lambda _s: None,
    headings: Sequence[float] = HEADINGS_DEG,
) -> list[SchemeReport]:
    """Every section for every scheme (white and all sources over ``headings`` x LATITUDES_DEG)."""
    rng = np.random.default_rng(seed)
    out = []
    for scheme in schemes:
        progress(f"{scheme}: white")
        white = _white(scheme, max(2, runs // 4), rng, rate_hz, headings)
        progress(f"{scheme}: all sources")
        allsrc = _all(scheme, grade, runs, rng, rate_hz, headings)
        progress(f"{scheme}: long dwells")
        long = _long(scheme, long_runs, rng, rate_hz)
        progress(f"{scheme}: geometry")
        geometry = _geometry(scheme, rng, rate_hz)
        out.append(SchemeReport(scheme, white, allsrc, long, geometry))
    return out


def _table(
    reports: list[SchemeReport], runs: int, grade: str, headings: Sequence[float] = HEADINGS_DEG
) -> str:
    lines = [
        "white noise (kvh ARW, level base): efficiency = pooled CRB / pooled RMS; time to "
        f"{TARGET_SIGMA_DEG:g}° at 45° vs the CR minimum (N/(Ω_h σ))²",
        f"{'scheme':24s} {'rms°':>8s} {'CRB°':>8s} {'eff':>6s} {'rms/ref':>7s} {'NEES':>6s}"
        f" {'T/Tmin':>7s} {'T s':>7s} {'+moves s':>8s}",
    ]
    for r in reports:
        w = r.white
        lines.append(
            f"{r.scheme:24s} {w['rms_deg']:8.4f} {w['bound_deg']:8.4f} {w['efficiency']:6.3f}"
            f" {w['rms_over_ref']:7.3f} {w['nees']:6.3f} {w['time_factor']:7.2f}"
            f" {w['t_needed_s']:7.0f} {w['t_total_s']:8.0f}"
        )
    band = reports[0].all_sources["chance_band"] if reports else (math.nan, math.nan)
    chance = reports[0].all_sources["chance_outside"] if reports else (math.nan, math.nan)
    lines += [
        "",
        f"all sources ({grade}), {len(headings)} headings x {len(LATITUDES_DEG)} latitudes, "
        f"{runs} runs a cell. A calibrated cell's NEES lies in [{band[0]:.2f}, {band[1]:.2f}] 95 %"
        f" of the time; by chance alone {chance[0]:.1f} cells fall outside [{NEES_BAND[0]},"
        f" {NEES_BAND[1]}] and {chance[1]:.1f} outside [90, 98] %",
        f"{'scheme':24s} {'NEES':>6s} {'NEESrel':>7s} {'cov95':>6s} {'worst NEES (h,lat)':>22s}"
        f" {'worst cov (h,lat)':>21s} {'#NEES out':>9s} {'#cov out':>8s} {'unrel':>6s}"
        f" {'refused':>7s}",
    ]
    for r in reports:
        a = r.all_sources
        wn, wc = a["worst_nees"], a["worst_coverage"]
        lines.append(
            f"{r.scheme:24s} {a['nees']:6.3f} {a['nees_reliable']:7.3f}"
            f" {100 * a['coverage']:5.1f}%"
            f" {wn['nees']:8.3f} ({wn['heading_deg']:3.0f},{wn['latitude_deg']:2.0f})"
            f"{'':6s} {100 * wc['coverage']:6.1f}% ({wc['heading_deg']:3.0f},"
            f"{wc['latitude_deg']:2.0f}){'':4s}"
            f" {a['cells_nees_out']:5d}/{a['cell_count']} {a['cells_coverage_out']:4d}/"
            f"{a['cell_count']} {100 * a['unreliable']:5.1f}% {100 * a['refused']:6.1f}%"
        )
    lines += [
        "",
        "long dwells (kvh, all sources, 45°) and geometry (noise-free, tilt up to tilt.limit_deg)",
        f"{'scheme':24s} {'NEES 300s':>9s} {'cov':>6s} {'NEES 900s':>9s} {'cov':>6s}"
        f" {'geom max|err|°':>14s} {'/ 0.1σ_nav':>10s}",
    ]
    for r in reports:
        lg, g = r.long, r.geometry
        lines.append(
            f"{r.scheme:24s} {lg['nees_300s']:9.3f} {100 * lg['coverage_300s']:5.1f}%"
            f" {lg['nees_900s']:9.3f} {100 * lg['coverage_900s']:5.1f}%"
            f" {g['max_error_deg']:14.6f} {g['max_error_over_tenth_sigma']:10.3f}"
        )
    return "\n".join(lines)


def physics_speed() -> tuple[float, float]:
    """Seconds to simulate a 10-minute 1 kHz KVH-grade gyro record (every noise term), and the
    same as a multiple of one numpy draw of as many normals (the machine's own yardstick)."""
    from nfs_ros.sim.physics import simulate_static_gyro

    cfg = GyroSimConfig(
        arw=deg_per_sqrt_h_to_rad_per_sqrt_s(0.012),
        bias_instability=deg_per_h_to_rad_per_s(0.05),
        rate_random_walk=deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s(0.005),
        drift=1e-10,
        quantization=1e-7,
        rate_hz=1000.0,
    )
    t0 = time.perf_counter()
    simulate_static_gyro(600_000, cfg, 1)
    t1 = time.perf_counter()
    np.random.default_rng(0).standard_normal(600_000)
    t2 = time.perf_counter()
    return t1 - t0, (t1 - t0) / max(t2 - t1, 1e-9)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `./nfs bench accuracy`."""
    parser.add_argument("--json", action="store_true", help="one JSON object per scheme")
    parser.add_argument(
        "--runs", type=int, default=100, help="fixes per cell of the all-sources grid (100)"
    )
    parser.add_argument("--long-runs", type=int, default=20, help="fixes per heading, long dwells")
    parser.add_argument("--rate", type=float, default=5.0, help="gyro sample rate, Hz (5)")
    parser.add_argument("--grade", choices=sorted(GRADES), default="kvh")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--schemes", default=",".join(SCHEMES), help="comma-separated subset")
    parser.add_argument(
        "--quick", action="store_true", help="20 runs a cell, 5 per long-dwell heading"
    )
    parser.add_argument("--cells", metavar="FILE.json", help="also write every cell's figures")
    parser.add_argument(
        "--heading-step",
        type=float,
        default=15.0,
        help="heading grid step, deg (15; e.g. 45 for more runs a cell in the same time)",
    )


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print the tables (or JSON)."""
    schemes = tuple(s for s in args.schemes.split(",") if s)
    bad = [s for s in schemes if s not in SCHEMES]
    runs, long_runs = (20, 5) if args.quick else (args.runs, args.long_runs)
    step = args.heading_step
    if bad or runs < 2 or long_runs < 1 or not args.rate > 0 or not 0 < step <= 360:
        print(
            f"bench accuracy: bad --schemes {bad}, --runs {runs}, --rate or --heading-step",
            file=sys.stderr,
        )
        return 2
    headings = tuple(float(h) for h in np.arange(0.0, 360.0 - 1e-9, step))
    start = time.perf_counter()

    def progress(msg: str) -> None:
        print(f"  [{time.perf_counter() - start:6.1f} s] {msg}", file=sys.stderr, flush=True)

    speed = physics_speed()
    reports = run_bench(
        schemes, runs, args.seed, args.rate, long_runs, args.grade, progress, headings
    )
    elapsed = time.perf_counter() - start
    if args.json:
        for r in reports:
            print(json.dumps(r.__dict__))
        return 0
    if args.cells:
        with open(args.cells, "w") as f:
            json.dump([r.__dict__ for r in reports], f, indent=1)
    print(_table(reports, runs, args.grade, headings))
    print(
        f"\nphysics: a 10-minute 1 kHz gyro record (ARW, BI, RRW, drift, quantisation) in"
        f" {speed[0]:.3f} s = {speed[1]:.0f} x one numpy draw of 600 000 normals"
    )
    print(
        f"\nT = {TOTAL_TIME:g} s dwelling per fix, gyro at {args.rate:g} Hz, {elapsed:.0f} s"
        f" (cpu {time.process_time():.0f} s)."
        " NEES/cov over fixes the estimator accepted (refused = EstimationError share);"
        " NEESrel = fixes flagged reliable; unrel = flagged unreliable."
    )
    return 0
