"""`./nfs bench accuracy`: Monte Carlo accuracy of every scheme against the bounds.

Dwell means are drawn directly from the noise statistics (white noise N²/T per dwell, the
bias-instability and rate-random-walk covariance of the dwell means from
core.model.bias_mean_covariance, the batch-means variance estimate as a scaled χ² with 15
degrees of freedom); test/core/test_core_accuracy_mc.py shows that this agrees with the
sample-level simulator. Every row then goes through core.estimators.solve_batch, the code that
serves solve().

Two configurations per gyro grade:
- ``white``: ARW only, level base, exact encoder, known latitude and scale: efficiency against
  the Cramér–Rao bound of the schedule (numeric Fisher information for γ and a constant bias;
  for the two-position schemes the main dwells only, since the quadrant dwell only picks the
  sign).
- ``all``: every source of the error model active at once (bias instability, rate random walk,
  scale factor, base tilt with a per-position inclinometer error, indexing, latitude error):
  mean NEES, 95 % coverage, wrong-quadrant share.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core.estimators import BatchInput, solve_batch
from nfs_ros.core.model import bias_mean_covariance
from nfs_ros.core.schemes import plan
from nfs_ros.core.types import SCHEMES, ErrorModel
from nfs_ros.core.units import (
    EARTH_RATE,
    deg_per_h_to_rad_per_s,
    deg_per_sqrt_h_to_rad_per_sqrt_s,
    wrap_2pi,
    wrap_pi,
)

Array = NDArray[np.float64]

HEADINGS_DEG = tuple(range(0, 360, 15))
LATITUDES_DEG = (-45.0, 0.0, 30.0, 45.0, 60.0, 70.0)
GRADES = {  # name: (ARW °/√h, bias instability °/h, rate random walk °/h/√h)
    "nav": (0.002, 0.005, 0.0005),
    "kvh": (0.012, 0.05, 0.005),
}
TOTAL_TIME = 300.0  # s of dwelling per fix, every scheme
GAP = 10.0  # s between dwells (move + settle)
BATCH_DOF = 15
MULTI_POSITIONS = 6
ALL_SOURCES = {
    "latitude_sigma_deg": 0.01,
    "scale_factor_error_ppm": 300.0,
    "tilt_sigma_deg": 0.003,
    "index_sigma_deg": 0.003,
    "base_tilt_deg": 0.5,
}
GROSS_DEG = 1.0


def dwell_time_for(scheme: str) -> float:
    """dwell_time that makes the scheme dwell TOTAL_TIME in all (quadrant dwell included)."""
    plans = plan(scheme, 1.0, positions=MULTI_POSITIONS)
    per_unit = sum(p.dwell for p in plans) + (2.0 if scheme == "adaptive" else 0.0)
    return TOTAL_TIME / per_unit


@dataclass
class Row:
    """One table row."""

    scheme: str
    grade: str
    config: str
    runs: int
    rms_deg: float
    bound_deg: float
    efficiency: float
    ref_ratio: float
    nees: float
    nees_reliable: float
    coverage: float
    wrong_quadrant: float
    unreliable: float
    mean_sigma_deg: float


def _timing(scheme: str, dwell: float) -> tuple[Array, Array, list[str], Array]:
    ps = plan(scheme, dwell, positions=MULTI_POSITIONS)
    roles = [p.role for p in ps]
    durs = [p.dwell for p in ps]
    if scheme == "adaptive":
        roles += ["fine", "fine"]
        durs += [dwell, dwell]
    t0, t1, t = [], [], 0.0
    for d in durs:
        t += GAP
        t0.append(t)
        t += d
        t1.append(t)
    return np.array(t0), np.array(t1), roles, np.array([p.angle for p in ps])


def _fisher_bound(gamma: Array, theta: Array, dur: Array, omh: Array, arw: float) -> Array:
    """CRB of γ with an unknown constant bias, white noise: rows (R,), (R,n)."""
    w = dur / arw**2
    dg = -omh[:, None] * np.sin(gamma[:, None] - theta)
    f_gg = (w * dg * dg).sum(axis=1)
    f_gb = (w * dg).sum(axis=1)
    f_bb = w.sum(axis=1)
    det = f_gg * f_bb - f_gb**2
    with np.errstate(divide="ignore"):
        ok = (f_gg > 1e-6 * f_bb * omh**2) & (det > 1e-9 * f_gg * f_bb)
        return np.where(ok, np.sqrt(f_bb / np.maximum(det, 1e-300)), np.inf)


def _simulate(
    scheme: str, grade: str, config: str, lat_deg: float, runs: int, rng: np.random.Generator
) -> dict[str, Array]:
    arw_d, bi_d, rrw_d = GRADES[grade]
    allsrc = config == "all"
    arw = deg_per_sqrt_h_to_rad_per_sqrt_s(arw_d)
    bi = deg_per_h_to_rad_per_s(bi_d) if allsrc else 0.0
    rrw = deg_per_h_to_rad_per_s(rrw_d) / 60.0 if allsrc else 0.0
    src = ALL_SOURCES if allsrc else dict.fromkeys(ALL_SOURCES, 0.0)
    errors = ErrorModel.from_params(
        src["latitude_sigma_deg"],
        arw_d,
        bi_d if allsrc else 0.0,
        src["scale_factor_error_ppm"],
        src["tilt_sigma_deg"],
        src["index_sigma_deg"],
        rrw_d if allsrc else 0.0,
    )
    dwell = dwell_time_for(scheme)
    t0, t1, roles, planned = _timing(scheme, dwell)
    n = t0.size
    dur = t1 - t0
    gam = np.repeat(np.radians(np.array(HEADINGS_DEG, dtype=float)), runs)
    r = gam.size
    phi = math.radians(lat_deg)
    phi_used = phi + rng.standard_normal(r) * errors.latitude_sigma
    s = rng.standard_normal(r) * errors.scale_factor_sigma
    tilt = math.radians(src["base_tilt_deg"])
    b_roll, b_pitch = rng.standard_normal(r) * tilt, rng.standard_normal(r) * tilt
    cb = bias_mean_covariance(t0, t1, bi, rrw)
    chol = np.linalg.cholesky(cb + 1e-40 * np.eye(n)) if (bi or rrw) else np.zeros((n, n))
    bias = 1e-5 * rng.standard_normal(r)[:, None] + rng.standard_normal((r, n)) @ chol.T
    white = rng.standard_normal((r, n)) * arw / np.sqrt(dur)
    rate_var = arw**2 / dur * rng.chisquare(BATCH_DOF, (r, n)) / BATCH_DOF
    idx_err = rng.standard_normal((r, n)) * errors.index_sigma
    tilt_err = rng.standard_normal((r, n)) * errors.tilt_sigma
    main = np.array([ro == "main" for ro in roles])
    quad = np.array([ro == "quadrant" for ro in roles])
    if scheme not in ("two_position", "symmetric_two_position"):
        main, quad = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)

    def rates(theta: Array) -> tuple[Array, Array]:
        th_true = theta + idx_err
        a_true = np.arcsin(
            -np.cos(th_true) * np.sin(b_pitch)[:, None]
            + np.sin(th_true) * (np.sin(b_roll) * np.cos(b_pitch))[:, None]
        )
        e = (
            (1 + s[:, None])
            * EARTH_RATE
            * (
                math.cos(phi) * np.cos(a_true) * np.cos(gam[:, None] - th_true)
                + math.sin(phi) * np.sin(a_true)
            )
        )
        return e + bias + white, a_true + tilt_err

    def batch(theta: Array, u: Array, alpha: Array, k: int) -> BatchInput:
        return BatchInput(
            theta=theta[:, :k],
            rate=u[:, :k],
            alpha=alpha[:, :k],
            t_start=np.tile(t0[:k], (r, 1)),
            t_end=np.tile(t1[:k], (r, 1)),
            rate_var=rate_var[:, :k],
            tilt_var=np.zeros((r, k)),
            latitude=phi_used,
            main=main[:k],
            quadrant=quad[:k],
        )

    theta = np.tile(np.concatenate([planned, np.zeros(n - planned.size)]), (r, 1))
    if scheme == "adaptive":
        u, alpha = rates(theta)
        coarse = solve_batch("four_position", batch(theta, u, alpha, 4), errors)
        east = wrap_2pi(coarse.azimuth - math.pi / 2)
        theta[:, 4], theta[:, 5] = east, wrap_2pi(east + math.pi)
    u, alpha = rates(theta)
    res = solve_batch(scheme, batch(theta, u, alpha, n), errors)
    err = wrap_pi(res.azimuth - gam)
    omh = np.full(r, EARTH_RATE * math.cos(phi))
    use = main if scheme in ("two_position", "symmetric_two_position") else np.ones(n, bool)
    bound = _fisher_bound(gam, theta[:, use], np.tile(dur[use], (r, 1)), omh, arw)
    ref = arw / (EARTH_RATE * math.cos(phi) * math.sqrt(dur.sum()))
    return {
        "err": err,
        "var": res.variance,
        "bound": bound,
        "ref": np.full(r, ref),
        "reliable": res.reliable.astype(float),
        "gamma": gam,
    }


def run_bench(runs: int, seed: int, schemes: tuple[str, ...]) -> tuple[list[Row], dict]:
    """Every scheme × grade × configuration over all headings and latitudes."""
    rng = np.random.default_rng(seed)
    rows: list[Row] = []
    curves: dict = {}
    for scheme in schemes:
        for grade in GRADES:
            for config in ("white", "all"):
                parts = [_simulate(scheme, grade, config, lat, runs, rng) for lat in LATITUDES_DEG]
                d = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
                curves[(scheme, grade, config)] = d
                rows.append(_summarise(scheme, grade, config, runs, d))
    return rows, curves


def _summarise(scheme: str, grade: str, config: str, runs: int, d: dict[str, Array]) -> Row:
    err, var, bound = d["err"], d["var"], d["bound"]
    cells = err.size // runs
    e2 = (err**2).reshape(cells, runs)
    b = bound.reshape(cells, runs)
    rms_cell = np.sqrt(e2.mean(axis=1))
    bound_cell = np.sqrt((b**2).mean(axis=1))
    finite = np.isfinite(bound_cell)
    eff = float(np.mean(bound_cell[finite] / rms_cell[finite])) if finite.any() else math.nan
    sigma = np.sqrt(var)
    gross = np.abs(err) > np.maximum(5 * sigma, math.radians(GROSS_DEG))
    return Row(
        scheme=scheme,
        grade=grade,
        config=config,
        runs=err.size,
        rms_deg=math.degrees(float(np.sqrt(np.mean(err**2)))),
        bound_deg=math.degrees(float(np.sqrt(np.mean(b[finite] ** 2))))
        if finite.any()
        else math.inf,
        efficiency=eff,
        ref_ratio=float(np.sqrt(np.mean(err**2) / np.mean(d["ref"] ** 2))),
        nees=float(np.mean(err**2 / var)),
        nees_reliable=float(np.mean((err**2 / var)[d["reliable"] > 0.5])),
        coverage=float(np.mean(np.abs(err) <= 1.959964 * sigma)),
        wrong_quadrant=float(np.mean(gross)),
        unreliable=float(1 - np.mean(d["reliable"])),
        mean_sigma_deg=math.degrees(float(np.sqrt(np.mean(var)))),
    )


def _table(rows: list[Row]) -> str:
    head = (
        f"{'scheme':24s} {'grade':5s} {'config':6s} {'runs':>6s} {'rms°':>8s} {'bound°':>8s}"
        f" {'eff':>6s} {'rms/ref':>7s} {'NEES':>6s} {'NEESrel':>7s} {'cov95':>6s} {'wrongQ':>7s}"
        f" {'unrel':>6s}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r.scheme:24s} {r.grade:5s} {r.config:6s} {r.runs:6d} {r.rms_deg:8.4f} "
            f"{r.bound_deg:8.4f} {r.efficiency:6.3f} {r.ref_ratio:7.3f} {r.nees:6.3f} "
            f"{r.nees_reliable:7.3f} "
            f"{100 * r.coverage:5.1f}% {100 * r.wrong_quadrant:6.2f}% "
            f"{100 * r.unreliable:5.1f}%"
        )
    return "\n".join(lines)


def _plot(curves: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    schemes = sorted({k[0] for k in curves}, key=SCHEMES.index)
    fig, axes = plt.subplots(len(schemes), 1, figsize=(8, 2.6 * len(schemes)), squeeze=False)
    for ax, scheme in zip(axes[:, 0], schemes, strict=True):
        d = curves[(scheme, "kvh", "all")]
        h = np.degrees(d["gamma"])
        hs = np.array(HEADINGS_DEG, dtype=float)
        rms = [math.degrees(math.sqrt(np.mean(d["err"][h == x] ** 2))) for x in hs]
        sig = [math.degrees(math.sqrt(np.mean(d["var"][h == x]))) for x in hs]
        ax.plot(hs, rms, "o-", label="RMS error")
        ax.plot(hs, sig, "s--", label="reported σ (RMS)")
        ax.set_yscale("log")
        ax.set_title(f"{scheme} (kvh grade, all sources, all latitudes)")
        ax.set_xlabel("heading γ0 (deg)")
        ax.set_ylabel("deg")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `./nfs bench accuracy`."""
    parser.add_argument("--json", action="store_true", help="one JSON object per row")
    parser.add_argument("--plot", metavar="FILE.png", help="error and σ against heading")
    parser.add_argument(
        "--runs",
        type=int,
        default=60,
        help="Monte Carlo runs per heading, latitude, grade and configuration (default 60)",
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--schemes", default=",".join(SCHEMES), help="comma-separated subset")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print the table (or JSON rows)."""
    schemes = tuple(s for s in args.schemes.split(",") if s)
    bad = [s for s in schemes if s not in SCHEMES]
    if bad or args.runs < 2:
        import sys

        print(f"bench accuracy: bad --schemes {bad} or --runs {args.runs}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    rows, curves = run_bench(args.runs, args.seed, schemes)
    elapsed = time.perf_counter() - start
    if args.json:
        for r in rows:
            print(json.dumps(r.__dict__))
    else:
        print(_table(rows))
        print(
            f"\n{len(rows)} rows, T = {TOTAL_TIME:g} s per fix, {elapsed:.1f} s. eff = mean over"
            " cells of CRB/RMS (white); rms/ref = RMS / (N/(Ω_h√T)); wrongQ = |err| > 5σ and"
            f" > {GROSS_DEG:g}°; unrel = fixes flagged unreliable (counted in every figure)"
        )
    if args.plot:
        _plot(curves, args.plot)
    return 0
