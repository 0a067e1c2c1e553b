"""Heading estimator (every scheme) and its error model.

One estimator serves every scheme; the scheme only decides where the turntable stops.

1. The base normal (tilt and its direction) and the inclinometer bias from the mean readings of
   every dwell (geometry.estimate_base_normal).
2. The exact 3-D model of every dwell mean (model.rate_coefficients, the known Earth-rate
   magnitude): U_i = a_i·cos γ + b_i·sin γ + c_i + bias + drift·(t_i − t̄) + e,
   e ~ N(0, Σ), Σ = white noise (diagonal) + the bias-instability and rate-random-walk
   covariance of the dwell means (model.bias_mean_covariance): the drifting bias is counted
   once, here, and nowhere else.
3. Generalised least squares over every dwell (the quadrant dwell included). Bias and drift
   enter linearly, so the residual sum RSS(γ) = v(γ)ᵀ·Q·v(γ), v = (1, cos γ, sin γ), is a
   degree-2 trigonometric polynomial of γ alone: it is minimised globally (grid, then Newton);
   there is no arccos and no singularity at γ − θ = 0 or π. RSS(γ)/2 is also the exact negative
   log-posterior of γ (flat prior, bias and drift integrated out), so the gyro-noise variance is
   the posterior's second moment about the estimate, computed on the grid: honest where the
   likelihood is not Gaussian (near the axis of a two-position fix, poor geometry, near a pole).
4. The other sources through the estimator's first-order sensitivities (analytic derivatives
   of the model, model.rate_sensitivities): scale factor, encoder angles, latitude, the base normal
   (per-position inclinometer error and bias prior, through the covariance of step 1),
   inclinometer scale factor and misalignment; the encoder zero 1:1.

A linear drift column is estimated (per fix) when it inflates the heading variance by at most
DRIFT_INFLATION_LIMIT, e.g. 0-180-0 with T/2, T, T/2, where a linear drift cancels.

Reliability (Fix.reliable, each failed condition adds its sentence to Fix.warning):
- ``nonlinear``: the posterior variance differs from the linearised one by more than
  NONLINEAR_RATIO either way (the first-order model does not describe the error);
- ``second solution``: another local minimum of RSS has a relative likelihood above
  SECOND_SOLUTION_LIKELIHOOD (and the fix is not flagged ``ambiguous`` by design);
- ``geometry``: the positions' Fisher information for γ is below 1/GEOMETRY_RATIO² of the best
  schedule of the same dwells (axis east-west half the time);
- ``latitude``: |φ| > RELIABLE_LATITUDE (Ω·cos φ small; tilt and latitude errors grow as tan φ).
Refused (EstimationError): non-finite data, |φ| ≥ 89°, all dwells at one angle, and rates that
do not fit the Earth-rate model (RSS beyond the χ² quantile of MISFIT_P).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core.allan import chi2_ppf
from nfs_ros.core.geometry import BaseNormal, estimate_base_normal, tilt_of
from nfs_ros.core.model import bias_mean_covariance, rate_coefficients, rate_sensitivities
from nfs_ros.core.types import BUDGET_KEYS, NOISE_TEST_NORMAL, SCHEMES, Dwell, ErrorModel, Fix
from nfs_ros.core.units import EARTH_RATE, wrap_2pi, wrap_pi
from nfs_ros.errors import EstimationError

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Dwells whose angles agree within this are one position (rad).
ANGLE_TOLERANCE = math.radians(1.0)
#: A drift column is estimated when it inflates the heading variance by at most this factor.
DRIFT_INFLATION_LIMIT = 1.05
#: Reliability thresholds (module docstring).
NONLINEAR_RATIO = 1.25
SECOND_SOLUTION_LIKELIHOOD = 1e-3
GEOMETRY_RATIO = 10.0
RELIABLE_LATITUDE = math.radians(85.0)
#: Refuse rates whose misfit has a χ² tail probability below this (≈ 5σ).
MISFIT_P = 5.7e-7
#: Pooled noise replaces the ARW floor only when white noise at the ARW would exceed it less
#: often than a normal variable this many σ above its mean (0.135 %, _pool_limit;
#: ErrorModel.noise_test "normal", bags before it: this factor of its relative standard error
#: √(2/ν)); a single dwell only when 3× above the pooled level.
NOISE_SIGNIFICANCE = 3.0
NOISE_FALSE_ALARM = 0.5 * math.erfc(NOISE_SIGNIFICANCE / math.sqrt(2.0))
BATCH_DOF = 15.0
#: Grids of the posterior: the whole circle, and a fine one around each local minimum.
_GLOBAL_GRID = 720
_LOCAL_GRID = 201
_LOCAL_HALF_WIDTH_SIGMAS = 10.0
_NEWTON_STEPS = 8
_MIN_VARIANCE = 1e-24


@dataclass(frozen=True)
class BatchInput:
    """R fixes of n dwells each: arrays (R, n) unless noted (SI units).

    Attributes:
        theta: encoder angle of each dwell (rad, CCW).
        rate: mean gyro rate (rad/s).
        t_start, t_end: dwell start and end (s).
        rate_var: data variance of each mean rate ((rad/s)²), at least N²/T.
        noise_var: the data's own estimate of it, not floored (Dwell.batch_variance).
        noise_dof: that estimate's degrees of freedom (Dwell.batch_dof; BATCH_DOF if unknown).
        roll, pitch: mean inclinometer roll and pitch (rad, ZYX).
        roll_var, pitch_var: data variance of those means (rad²).
        latitude: latitude used, (R,) rad.
    """

    theta: Array
    rate: Array
    t_start: Array
    t_end: Array
    rate_var: Array
    noise_var: Array
    noise_dof: Array
    roll: Array
    pitch: Array
    roll_var: Array
    pitch_var: Array
    latitude: Array


@dataclass(frozen=True)
class BatchResult:
    """Results of solve_batch, arrays (R,) unless noted; ``warnings`` lists the failed
    reliability conditions of each row, ``reason`` why an invalid row was refused."""

    azimuth: Array
    variance: Array
    budget: dict[str, Array]
    gyro_bias: Array
    gyro_drift: Array
    ambiguous: BoolArray
    alternative: Array
    reliable: BoolArray
    linear_variance: Array
    valid: BoolArray
    reason: list[str]
    warnings: list[list[str]]
    drift_estimated: BoolArray
    base: BaseNormal


# -- the model ------------------------------------------------------------------------------


@lru_cache(maxsize=256)
def _misfit_limit(dof: int) -> float:
    """The χ² value a fit of ``dof`` degrees of freedom exceeds with probability MISFIT_P.

    allan.chi2_ppf (within 5e-12 of scipy's isf here), not scipy.stats: importing that took
    6 s of every node's and client's start-up under load.
    """
    return chi2_ppf(1.0 - MISFIT_P, float(dof))


def _coefficients(
    theta: Array, up_xy: Array, lat: Array, scale: Array | float = 0.0
) -> tuple[Array, Array, Array]:
    roll, pitch = tilt_of(up_xy)
    k = 1.0 + np.asarray(scale, dtype=float)
    a, b, c = rate_coefficients(theta, lat[:, None], roll[:, None], pitch[:, None])
    if np.ndim(k):
        k = k[:, None]
    return k * a, k * b, k * c


def _projector(sigma_inv: Array, x: Array) -> Array:
    """P = Σ⁻¹ − Σ⁻¹X(XᵀΣ⁻¹X)⁻¹XᵀΣ⁻¹: the GLS residual form after the nuisance columns X."""
    sx = sigma_inv @ x
    return np.asarray(
        sigma_inv - sx @ np.linalg.solve(np.swapaxes(x, 1, 2) @ sx, np.swapaxes(sx, 1, 2))
    )


def _gls(sigma_inv: Array, x: Array, y: Array) -> Array:
    """GLS coefficients (R, p) of y (R, n) on the columns x (R, n, p)."""
    sx = sigma_inv @ x
    rhs = np.einsum("rnp,rn->rp", sx, y)[:, :, None]
    return np.asarray(np.linalg.solve(np.swapaxes(x, 1, 2) @ sx, rhs)[:, :, 0])


def _nuisance(tmid: Array, drift: BoolArray) -> Array:
    """Columns of bias and (where ``drift``) drift: (R, n, 2); a zero column is no column."""
    centred = tmid - tmid.mean(axis=1, keepdims=True)
    scale = np.maximum(np.abs(centred).max(axis=1, keepdims=True), 1.0)
    d = np.where(drift[:, None], centred / scale, 0.0)
    return np.stack([np.ones_like(tmid), d], axis=2)


def _quadratic_form(u: Array, a: Array, b: Array, c: Array, p: Array) -> Array:
    """Q (R, 3, 3) with RSS(γ) = vᵀQv, v = (1, cos γ, sin γ)."""
    z = np.stack([u - c, -a, -b], axis=2)
    return np.asarray(np.swapaxes(z, 1, 2) @ p @ z)


def _rss(q: Array, g: Array) -> Array:
    """RSS at angles g (R, m) for forms q (R, 3, 3)."""
    c, s = np.cos(g), np.sin(g)
    return (
        q[:, 0, 0, None]
        + 2 * q[:, 0, 1, None] * c
        + 2 * q[:, 0, 2, None] * s
        + q[:, 1, 1, None] * c * c
        + 2 * q[:, 1, 2, None] * c * s
        + q[:, 2, 2, None] * s * s
    )


def _rss_d1(q: Array, g: Array) -> Array:
    c, s = np.cos(g), np.sin(g)
    return (
        -2 * q[:, 0, 1] * s
        + 2 * q[:, 0, 2] * c
        + (q[:, 2, 2] - q[:, 1, 1]) * np.sin(2 * g)
        + 2 * q[:, 1, 2] * np.cos(2 * g)
    )


def _rss_d2(q: Array, g: Array) -> Array:
    c, s = np.cos(g), np.sin(g)
    return (
        -2 * q[:, 0, 1] * c
        - 2 * q[:, 0, 2] * s
        + 2 * (q[:, 2, 2] - q[:, 1, 1]) * np.cos(2 * g)
        - 4 * q[:, 1, 2] * np.sin(2 * g)
    )


def _fisher(a: Array, b: Array, p: Array, g: Array) -> Array:
    """Fisher information of γ at g (R,): y_γᵀ P y_γ, y_γ = −∂(model)/∂γ."""
    yg = a * np.sin(g)[:, None] - b * np.cos(g)[:, None]
    return np.asarray(np.einsum("ri,rij,rj->r", yg, p, yg))


def _newton(q: Array, g: Array) -> Array:
    for _ in range(_NEWTON_STEPS):
        d2 = _rss_d2(q, g)
        step = np.where(d2 > 0, -_rss_d1(q, g) / np.where(d2 > 0, d2, 1.0), 0.0)
        g = g + np.clip(step, -0.05, 0.05)
    return g


def _minima(q: Array) -> tuple[Array, Array, Array]:
    """The two lowest local minima of RSS on the circle: (γ1, γ2, RSS2 − RSS1), γ2 = NaN and
    the difference inf where there is one."""
    grid = np.linspace(0.0, 2 * math.pi, _GLOBAL_GRID, endpoint=False)
    r = q.shape[0]
    vals = _rss(q, np.broadcast_to(grid, (r, grid.size)))
    local = (vals <= np.roll(vals, 1, axis=1)) & (vals < np.roll(vals, -1, axis=1))
    masked = np.where(local, vals, np.inf)
    order = np.argsort(masked, axis=1)[:, :2]
    rows = np.arange(r)
    g1 = _newton(q, grid[order[:, 0]])
    has2 = np.isfinite(masked[rows, order[:, 1]])
    g2 = _newton(q, grid[order[:, 1]])
    # two grid minima may converge to one
    has2 &= np.abs(wrap_pi(g2 - g1)) > 2 * (2 * math.pi / _GLOBAL_GRID)
    r1 = _rss(q, g1[:, None])[:, 0]
    r2 = _rss(q, g2[:, None])[:, 0]
    swap = has2 & (r2 < r1)
    g1, g2 = np.where(swap, g2, g1), np.where(swap, g1, g2)
    gap = np.where(has2, np.abs(r2 - r1), np.inf)
    return g1, np.where(has2, g2, np.nan), gap


def _posterior_variance(
    q: Array, gamma: Array, centres: Array, widths: Array, half: Array
) -> Array:
    """E[wrap(γ − γ̂)²] under p(γ) ∝ exp(−RSS/2) on the circle (trapezoid over the global grid
    plus fine grids around ``centres`` (R, k) of half-widths ``widths``); where ``half`` holds
    an alternative angle (ambiguous fixes) only the half-circle nearer γ̂ counts."""
    r = q.shape[0]
    parts = [
        np.broadcast_to(np.linspace(-math.pi, math.pi, _GLOBAL_GRID + 1), (r, _GLOBAL_GRID + 1))
    ]
    u = np.linspace(-1.0, 1.0, _LOCAL_GRID)
    for k in range(centres.shape[1]):
        ok = np.isfinite(centres[:, k])
        c = np.where(ok, wrap_pi(centres[:, k] - gamma), 0.0)
        parts.append(wrap_pi(c[:, None] + widths[:, k, None] * u[None, :]))
    d = np.sort(np.concatenate(parts, axis=1), axis=1)
    rss = _rss(q, gamma[:, None] + d)
    dens = np.exp(-(rss - rss.min(axis=1, keepdims=True)) / 2)
    alt = np.isfinite(half)
    other = np.abs(wrap_pi(gamma[:, None] + d - np.where(alt, half, 0.0)[:, None]))
    dens = np.where(alt[:, None] & (other < np.abs(d)), 0.0, dens)
    mass = np.trapezoid(dens, d, axis=1)
    second = np.trapezoid(dens * d * d, d, axis=1)
    return np.asarray(second / np.maximum(mass, 1e-300))


# -- the data -------------------------------------------------------------------------------


def noise_level(b: BatchInput, errors: ErrorModel) -> Array:
    """Per fix, the white-noise density N² ((rad/s)²·s) its dwells are weighted with: the data's
    pooled density where it is significantly above the configured ARW², else the ARW².

    The pool weights each dwell's estimate by its duration, so it scatters as few dwells do, not
    as many (a fix on demand, the adaptive scheme: a few long dwells and many short ones): the
    limit comes from the weights and each dwell's own degrees of freedom (Dwell.batch_dof, 15-31
    batches less one). White noise at the ARW exceeds it NOISE_FALSE_ALARM of the time
    (_pool_limit), pooled from the dwells' own estimates (Dwell.batch_variance). Bags recorded
    before `gyro.noise_test` pooled the estimates floored at N²/T (white noise then pools at
    1.13 N² on average) against 1 + 3·√(2/ν), ν = 15·(Σd)²/Σd²: on a fix on demand's dwells
    white noise passed for noisier 0.55 % of the time, and such a fix measured up to 1.6x as
    long as it needed."""
    dur = b.t_end - b.t_start
    old = errors.noise_test == NOISE_TEST_NORMAL
    dens = (b.rate_var if old else b.noise_var) * dur  # N² estimate per dwell
    pooled = (dens * dur).sum(axis=1) / dur.sum(axis=1)
    floor = errors.arw**2
    if old:
        nu = BATCH_DOF * dur.sum(axis=1) ** 2 / (dur**2).sum(axis=1)
        limit = 1.0 + NOISE_SIGNIFICANCE * np.sqrt(2.0 / nu)
    else:
        limit = _pool_limit(dur, b.noise_dof)
    significant = pooled > floor * limit
    return np.asarray(np.where(significant | (floor <= 0.0), np.maximum(pooled, floor), floor))


def _pool_limit(dur: Array, dof: Array) -> Array:
    """Per fix, the ratio to its mean that the pool of white noise exceeds with probability
    NOISE_FALSE_ALARM. The pool Σ w_i·χ²_{ν_i}/ν_i (w_i = d_i/Σd) is taken as a·χ²_k + c with
    its first three cumulants (1, Σ w²·2/ν, Σ w³·8/ν²): on a fix on demand's dwells the rate
    comes out 0.142 % for 0.135 % (a χ²_ν of the variance alone, Satterthwaite's: 0.19 %)."""
    w = dur / dur.sum(axis=1, keepdims=True)
    k2 = (w**2 * 2.0 / dof).sum(axis=1)
    k3 = (w**3 * 8.0 / dof**2).sum(axis=1)
    scale = k3 / (4.0 * k2)
    k = k2 / (2.0 * scale**2)
    quantile = np.array([_chi2_tail(float(v)) for v in k])
    return np.asarray(scale * quantile + 1.0 - scale * k)


@lru_cache(maxsize=4096)
def _chi2_tail(k: float) -> float:
    """The value a χ²_k variable exceeds with probability NOISE_FALSE_ALARM."""
    return chi2_ppf(1.0 - NOISE_FALSE_ALARM, k)


def _noise_variance(b: BatchInput, errors: ErrorModel) -> Array:
    """Variance of each dwell mean from white noise: pooled data vs the ARW floor."""
    dur = b.t_end - b.t_start
    level = noise_level(b, errors)
    per = level[:, None] / dur
    outlier = b.rate_var > 3.0 * per
    return np.asarray(np.maximum(np.where(outlier, b.rate_var, per), _MIN_VARIANCE))


def _bias_cov(b: BatchInput, errors: ErrorModel) -> Array:
    """Covariance of the dwell means from the drifting bias: bias instability, rate random walk
    and a linear drift of random rate (its mean over a dwell is the rate times the mid-time)."""
    tmid = 0.5 * (b.t_start + b.t_end) - b.t_start[:, :1]
    out = errors.drift_rate_sigma**2 * np.einsum("ri,rj->rij", tmid, tmid)
    if errors.bias_instability <= 0.0 and errors.rate_random_walk <= 0.0:
        return np.asarray(out)
    cache: dict[bytes, Array] = {}
    t0 = b.t_start - b.t_start[:, :1]
    t1 = b.t_end - b.t_start[:, :1]
    for r in range(out.shape[0]):
        key = np.round(np.concatenate([t0[r], t1[r]]), 6).tobytes()
        if key not in cache:
            cache[key] = bias_mean_covariance(
                t0[r], t1[r], errors.bias_instability, errors.rate_random_walk
            )
        out[r] += cache[key]
    return np.asarray(out)


def _axis_only(theta: Array) -> BoolArray:
    """Rows whose dwells all lie on one axis (θ_ref or θ_ref + π): the mirror is not seen."""
    d = wrap_pi(theta - theta[:, :1])
    on = (np.abs(d) <= ANGLE_TOLERANCE) | (np.abs(np.abs(d) - math.pi) <= ANGLE_TOLERANCE)
    return np.asarray(on.all(axis=1))


# -- the solver -----------------------------------------------------------------------------


def _model(theta: Array, up_xy: Array, lat: Array, g: Array, scale: Array | float = 0.0) -> Array:
    """Earth rate of every dwell (R, n) at headings g (R,)."""
    a, b, c = _coefficients(theta, up_xy, lat, scale)
    return np.asarray(a * np.cos(g)[:, None] + b * np.sin(g)[:, None] + c)


def _source_columns(
    b: BatchInput, base: BaseNormal, g: Array, errors: ErrorModel
) -> dict[str, list[Array]]:
    """Each error source other than the gyro's own noise as columns in the space of the dwell
    means (R, n): the change of the model per 1σ of the source, at heading g. Their outer
    products join the covariance of the dwell means, so the heading's posterior carries them.
    The sensitivities are analytic (model.rate_sensitivities): a source whose effect nearly
    cancels over a balanced schedule keeps its digits."""
    th, up, lat = b.theta, base.up_xy, b.latitude
    n = th.shape[1]
    d = rate_sensitivities(th, up, lat, g)
    dtheta = d["theta"]  # each dwell's rate moves with its own θ_i only

    def along(v: Array) -> Array:  # the rate's change per unit step of the up vector along v
        return np.asarray(np.einsum("rnk,rk->rn", d["up"], v))

    vals, vecs = np.linalg.eigh(base.covariance)
    cols: dict[str, list[Array]] = {
        "scale_factor": [errors.scale_factor_sigma * _model(th, up, lat, g)],
        "latitude": [errors.latitude_sigma * d["latitude"]],
        # the encoder zero turns the whole fixed body (inclinometer included): 1:1 in γ
        "indexing": [errors.zero_sigma * d["gamma0"]]
        + [errors.index_sigma * dtheta * (np.arange(n) == i) for i in range(n)],
        "tilt": [
            errors.tilt_scale_sigma * along(up),
            errors.tilt_misalignment_sigma * along(np.stack([-up[:, 1], up[:, 0]], axis=1)),
        ],
    }
    for k in range(2):  # principal axes of the base normal's covariance
        cols["tilt"].append(along(vecs[:, :, k] * np.sqrt(np.maximum(vals[:, k], 0.0))[:, None]))
    return cols


@dataclass(frozen=True)
class _GyroModel:
    """What a solve needs first: the white-noise variance of each dwell mean and the drifting
    bias's covariance, their inverse sum, the base normal and the model coefficients."""

    noise_var: Array
    bias_cov: Array
    gyro_inv: Array
    base: BaseNormal
    a: Array
    b: Array
    c: Array


def _gyro_model(b: BatchInput, errors: ErrorModel) -> _GyroModel:
    noise_var = _noise_variance(b, errors)
    cb = _bias_cov(b, errors)
    sigma_gyro: Array = cb + noise_var[:, :, None] * np.eye(b.theta.shape[1])
    tilt_var = errors.tilt_sigma**2
    base = estimate_base_normal(
        b.theta,
        b.roll,
        b.pitch,
        b.roll_var + tilt_var,
        b.pitch_var + tilt_var,
        errors.tilt_bias_sigma,
    )
    a, bb, c = _coefficients(b.theta, base.up_xy, b.latitude)
    gyro_inv = np.asarray(np.linalg.inv(sigma_gyro), dtype=float)
    return _GyroModel(noise_var, cb, gyro_inv, base, a, bb, c)


def solve_batch(scheme: str, b: BatchInput, errors: ErrorModel) -> BatchResult:
    """Vectorised solve of R fixes of n dwells (used by solve and the benchmarks).

    ``scheme`` only names the fix: every scheme uses the same estimator. Rows that cannot be
    solved have valid = False and a reason; solve() raises for them.
    """
    del scheme
    r, n = b.theta.shape
    lat = b.latitude
    tmid = 0.5 * (b.t_start + b.t_end)
    g = _gyro_model(b, errors)
    noise_var, cb, base, a, bb, c = g.noise_var, g.bias_cov, g.base, g.a, g.b, g.c
    x_bias = _nuisance(tmid, np.zeros(r, dtype=bool))[:, :, :1]
    x_drift = _nuisance(tmid, np.ones(r, dtype=bool))

    # pass 1: gyro noise only; pass 2: every source in the covariance, at the pass-1 heading
    gamma = _minima(_quadratic_form(b.rate, a, bb, c, _projector(g.gyro_inv, x_bias)))[0]
    cols = _source_columns(b, base, gamma, errors)
    parts: dict[str, Array] = {"noise": noise_var[:, :, None] * np.eye(n), "drift": cb}
    for key, vs in cols.items():
        parts[key] = np.einsum("kri,krj->rij", np.array(vs), np.array(vs))
    sigma: Array = np.sum(list(parts.values()), axis=0)
    sigma_inv = np.asarray(np.linalg.inv(sigma), dtype=float)
    p0 = _projector(sigma_inv, x_bias)
    drift = np.zeros(r, dtype=bool)
    p = p0
    if n >= 4:  # γ, bias and drift leave at least one degree of freedom
        p1 = _projector(sigma_inv, x_drift)
        drift = _fisher(a, bb, p0, gamma) <= DRIFT_INFLATION_LIMIT * _fisher(a, bb, p1, gamma)
        p = np.where(drift[:, None, None], p1, p0)
    q = _quadratic_form(b.rate, a, bb, c, p)
    gamma, second, gap = _minima(q)

    ambiguous = _axis_only(b.theta)
    # ambiguous by design: the branch with γ − θ_ref in [0, π] (as arccos would give), θ_ref the
    # axis taken in [0, π), so that the order of the dwells does not pick the branch
    ref = np.mod(b.theta[:, 0], math.pi)
    flip = (
        ambiguous & np.isfinite(second) & (wrap_pi(gamma - ref) < 0) & (wrap_pi(second - ref) >= 0)
    )
    gamma, second = np.where(flip, second, gamma), np.where(flip, gamma, second)
    alternative = np.where(
        ambiguous, np.where(np.isfinite(second), second, 2 * ref - gamma), np.nan
    )

    # variance: linearised (Fisher) and exact (posterior on the grid)
    fisher = _fisher(a, bb, p, gamma)
    lin = 1.0 / np.maximum(fisher, 1e-300)
    widths = np.minimum(math.pi, _LOCAL_HALF_WIDTH_SIGMAS * np.sqrt(lin))
    d2_second = _rss_d2(q, np.where(np.isfinite(second), second, 0.0))
    w2 = np.minimum(
        math.pi, _LOCAL_HALF_WIDTH_SIGMAS * np.sqrt(2.0 / np.maximum(d2_second, 1e-300))
    )
    exact = _posterior_variance(
        q, gamma, np.stack([gamma, second], axis=1), np.stack([widths, w2], axis=1), alternative
    )
    variance = np.maximum(exact, _MIN_VARIANCE)

    # the budget: each source's share of the heading variance, along the directions in which
    # the data see the heading (one-sided ±σ model differences, defined where ∂/∂γ vanishes)
    step = np.sqrt(variance)
    centre = _model(b.theta, base.up_xy, lat, gamma)
    shares = dict.fromkeys(BUDGET_KEYS, np.zeros(r))
    for sign in (1.0, -1.0):
        pdy = np.einsum(
            "rij,rj->ri", p, _model(b.theta, base.up_xy, lat, gamma + sign * step) - centre
        )
        side = {k: np.einsum("ri,rij,rj->r", pdy, parts[k], pdy) for k in BUDGET_KEYS}
        norm = np.maximum(sum(side.values()), 1e-300)
        shares = {k: shares[k] + side[k] / norm for k in BUDGET_KEYS}
    total = np.maximum(sum(shares.values()), 1e-300)
    budget = {k: variance * shares[k] / total for k in BUDGET_KEYS}

    # bias and drift at the estimate
    resid = b.rate - _model(b.theta, base.up_xy, lat, gamma)
    coef = _gls(sigma_inv, x_drift, resid)
    gyro_bias = np.where(drift, coef[:, 0], _gls(sigma_inv, x_bias, resid)[:, 0])
    tscale = np.maximum(np.abs(tmid - tmid.mean(axis=1, keepdims=True)).max(axis=1), 1.0)
    gyro_drift = np.where(drift, coef[:, 1] / tscale, 0.0)

    # reliability
    warnings: list[list[str]] = [[] for _ in range(r)]
    ratio = variance / lin
    nonlinear = (ratio > NONLINEAR_RATIO) | (ratio < 1.0 / NONLINEAR_RATIO)
    two_solutions = ~ambiguous & (gap < -2.0 * math.log(SECOND_SOLUTION_LIKELIHOOD))
    white_info = (EARTH_RATE * np.cos(lat)) ** 2 * (1.0 / noise_var).sum(axis=1)
    poor = fisher * GEOMETRY_RATIO**2 < white_info
    polar = np.abs(lat) > RELIABLE_LATITUDE
    for i in np.flatnonzero(nonlinear):
        warnings[i].append(
            f"nonlinear: the exact posterior variance is {ratio[i]:.3g}x the linearised one "
            "(the error is not Gaussian in the heading; variance from the posterior)"
        )
    for i in np.flatnonzero(two_solutions):
        warnings[i].append(
            f"second solution: {math.degrees(wrap_2pi(second[i])):.2f} deg fits only "
            f"{gap[i]:.1f} worse in chi^2 (the positions barely tell the two apart)"
        )
    for i in np.flatnonzero(poor):
        warnings[i].append(
            "geometry: the positions see the heading with "
            f"{100 * fisher[i] / white_info[i]:.2g} % of the best schedule's information"
        )
    for i in np.flatnonzero(polar):
        warnings[i].append(
            f"latitude: |{math.degrees(lat[i]):.2f}| deg > {math.degrees(RELIABLE_LATITUDE):g}"
            " deg, near the pole the horizontal Earth rate vanishes"
        )
    reliable = ~(nonlinear | two_solutions | poor | polar)

    # refusals
    reasons = [""] * r
    rss_min = _rss(q, gamma[:, None])[:, 0]
    dof = np.maximum(n - 2 - drift.astype(int), 1)
    limit = np.array([_misfit_limit(int(d)) for d in dof], dtype=float)
    for i in np.flatnonzero(rss_min > limit):
        reasons[i] = (
            f"the rates do not fit the Earth-rate model (chi^2 {rss_min[i]:.1f} > "
            f"{limit[i]:.1f}: wrong latitude, scale factor, a disturbance?)"
        )
    valid = np.array([not s for s in reasons]) & np.isfinite(gamma) & np.isfinite(variance)
    for i in np.flatnonzero(~valid):
        reasons[i] = reasons[i] or "non-finite result"
    return BatchResult(
        azimuth=wrap_2pi(gamma),
        variance=variance,
        budget=budget,
        gyro_bias=gyro_bias,
        gyro_drift=gyro_drift,
        ambiguous=ambiguous,
        alternative=np.where(ambiguous, wrap_2pi(alternative), np.nan),
        reliable=reliable,
        linear_variance=lin,
        valid=valid,
        reason=reasons,
        warnings=warnings,
        drift_estimated=drift,
        base=base,
    )


def coarse_azimuth_batch(b: BatchInput, errors: ErrorModel, *, bias_free: bool = False) -> Array:
    """Per fix, the heading (rad) that places the adaptive scheme's east-west pair: with the gyro
    bias taken as zero (two coarse stops, 0° and 90°), or solved (``bias_free``: three, 0°, 90°
    and 180°, where schemes.adaptive_coarse_positions finds the bias too large to ignore).

    Two positions cannot separate the heading from the bias with the Earth rate's magnitude
    known: RSS(γ) with the bias free vanishes at two headings. With the bias at zero the global
    minimum is the Earth-rate circle's point nearest the two rates; a constant bias b moves it
    by about asin(√2·b/Ω_h) for equal dwells (3.8° for 0.5 °/h at 45°; no bound once √2·b ≥
    Ω_h). Only the placement uses it: the fix solves the bias and the heading from every dwell,
    so its σ stays honest. A misplaced pair costs information: σ up to 1/cos of the misplacement
    while that is small; far off (b comparable with Ω_h), only the short coarse dwells tell the
    pair's mirror apart and the fix can be many times worse (flagged nonlinear): the reason for
    the third stop.
    """
    g = _gyro_model(b, errors)
    weights = g.gyro_inv
    if bias_free:
        x_bias = _nuisance(b.t_start, np.zeros(b.theta.shape[0], dtype=bool))[:, :, :1]
        weights = _projector(g.gyro_inv, x_bias)
    return wrap_2pi(_minima(_quadratic_form(b.rate, g.a, g.b, g.c, weights))[0])


def coarse_azimuth(dwells: Sequence[Dwell], *, latitude: float, errors: ErrorModel) -> float:
    """The heading of the adaptive coarse dwells (:func:`coarse_azimuth_batch`): the bias
    solved when they stand at three or more angles, else taken as zero.

    Raises:
        EstimationError: no dwells, non-finite data, unusable latitude, all dwells at one angle.
    """
    if not dwells:
        raise EstimationError("coarse heading: no dwells")
    b = batch_input(dwells, latitude)
    angles = len(_clusters([d.angle for d in dwells]))
    if angles < 2:
        raise EstimationError("coarse heading: all dwells at one angle")
    azimuth = float(coarse_azimuth_batch(b, errors, bias_free=angles >= 3)[0])
    if not math.isfinite(azimuth):
        raise EstimationError("coarse heading: non-finite result")
    return azimuth


# -- one fix from dwells --------------------------------------------------------------------


def _check_dwells(dwells: Sequence[Dwell], latitude: float) -> None:
    if not math.isfinite(latitude) or abs(latitude) >= math.radians(89.0):
        raise EstimationError(
            f"latitude {latitude!r} rad unusable (need finite, |φ| < 89°: "
            "the horizontal Earth rate vanishes at the poles)"
        )
    for i, d in enumerate(dwells):
        vals = (
            d.angle,
            d.mean_rate,
            d.mean_rate_variance,
            d.duration,
            d.t_start,
            d.t_end,
            d.roll,
            d.pitch,
            d.tilt_variance,
            d.roll_variance,
        )
        if not all(math.isfinite(v) for v in vals):
            raise EstimationError(f"dwell {i} holds a non-finite value: {d}")
        if d.mean_rate_variance < 0 or d.tilt_variance < 0 or d.roll_variance < 0:
            raise EstimationError(f"dwell {i} has a negative variance")
        if not d.t_end > d.t_start or d.duration <= 0:
            raise EstimationError(
                f"dwell {i} has no duration (t_start={d.t_start}, t_end={d.t_end})"
            )
        if abs(d.mean_rate) > 100 * EARTH_RATE:
            raise EstimationError(
                f"dwell {i} mean rate {d.mean_rate:.3e} rad/s is far above the "
                "Earth rate: the platform was not at rest"
            )


def _clusters(angles: Sequence[float]) -> list[float]:
    out: list[float] = []
    for a in angles:
        if all(abs(wrap_pi(a - c)) > ANGLE_TOLERANCE for c in out):
            out.append(a)
    return out


def batch_input(dwells: Sequence[Dwell], latitude: float) -> BatchInput:
    """Arrays of one fix for solve_batch (checks the data)."""
    _check_dwells(dwells, latitude)

    def col(name: str) -> Array:
        return np.array([[float(getattr(d, name)) for d in dwells]])

    spans = np.array([[d.span[0] for d in dwells]]), np.array([[d.span[1] for d in dwells]])
    return BatchInput(
        theta=col("angle"),
        rate=col("mean_rate"),
        t_start=spans[0],  # a dwell in parts: the span its error model stands for (Dwell.span)
        t_end=spans[1],
        rate_var=col("mean_rate_variance"),
        noise_var=np.array([[_own_variance(d) for d in dwells]]),
        noise_dof=np.array([[float(d.batch_dof or BATCH_DOF) for d in dwells]]),
        roll=col("roll"),
        pitch=col("pitch"),
        roll_var=col("roll_variance"),
        pitch_var=col("tilt_variance"),
        latitude=np.array([float(latitude)]),
    )


def _own_variance(dwell: Dwell) -> float:
    """The dwell's own estimate of its mean's variance (not floored), where known."""
    own = dwell.batch_variance
    return own if math.isfinite(own) else dwell.mean_rate_variance


def _main_axis(dwells: Sequence[Dwell]) -> float:
    """Angle of the first dwell that is not the quadrant one (whatever order they come in)."""
    return next((d.angle for d in dwells if d.role != "quadrant"), dwells[0].angle)


def _on_axis(a: float, ref: float) -> bool:
    return min(abs(wrap_pi(a - ref)), abs(wrap_pi(a - ref - math.pi))) <= ANGLE_TOLERANCE


def _check_geometry(scheme: str, dwells: Sequence[Dwell]) -> None:
    angles = [d.angle for d in dwells]
    cl = _clusters(angles)
    if len(cl) < 2:
        raise EstimationError(
            f"{scheme}: all dwells at one angle "
            f"({[round(math.degrees(a), 3) for a in angles]} deg): the heading is not observable"
        )
    if scheme in ("two_position", "symmetric_two_position"):
        need = 2 if scheme == "two_position" else 3
        ref = _main_axis(dwells)
        main = [
            a
            for a, d in zip(angles, dwells, strict=True)
            if d.role != "quadrant" and _on_axis(a, ref)
        ]
        if len(main) < need or len(_clusters(main)) != 2:
            raise EstimationError(
                f"{scheme} needs >= {need} dwells on one axis at two opposite "
                f"angles, got angles (deg) "
                f"{[round(math.degrees(a), 3) for a in angles]}"
            )
        return
    minimum = {"four_position": 4, "multi_position": 3, "adaptive": 3}[scheme]
    if len(dwells) < minimum or len(cl) < 3:
        raise EstimationError(
            f"{scheme} needs >= {minimum} dwells at >= 3 distinct angles, got "
            f"{len(dwells)} dwells at {len(cl)} distinct angles"
        )


def solve(scheme: str, dwells: Sequence[Dwell], *, latitude: float, errors: ErrorModel) -> Fix:
    """Heading from the dwells of a scheme (every dwell is used, whatever its role).

    Args:
        scheme: one of SCHEMES; it names the fix and sets the minimum geometry.
        dwells: the dwells in the order visited.
        latitude: latitude used (rad).
        errors: the error model (1σ sources).

    Returns:
        The Fix, with the variance budget of every source and its reliability.

    Raises:
        EstimationError: unknown scheme, too few or badly placed positions, NaN/inf, rates that
            do not fit the Earth-rate model, unusable latitude.
    """
    if scheme not in SCHEMES:
        raise EstimationError(f"unknown scheme {scheme!r}; known: {', '.join(SCHEMES)}")
    if not dwells:
        raise EstimationError(f"{scheme}: no dwells")
    b = batch_input(dwells, latitude)
    _check_geometry(scheme, dwells)
    res = solve_batch(scheme, b, errors)
    if not res.valid[0]:
        raise EstimationError(f"{scheme}: {res.reason[0]}")
    return fix_from_batch(res, 0, scheme, latitude, dwells)


def solve_many(
    scheme: str,
    fixes: Sequence[Sequence[Dwell]],
    *,
    latitude: float | Sequence[float],
    errors: ErrorModel,
) -> list[Fix | EstimationError]:
    """Many fixes as solve() would give them, through one solve_batch per dwell count.

    Args:
        scheme: one of SCHEMES, for every fix.
        fixes: the dwells of each fix.
        latitude: the latitude used (rad), one for all or one per fix.
        errors: the error model.

    Returns:
        Per fix, its Fix or the EstimationError that solve() would raise.
    """
    if scheme not in SCHEMES:
        raise EstimationError(f"unknown scheme {scheme!r}; known: {', '.join(SCHEMES)}")
    lats = [float(latitude)] * len(fixes) if isinstance(latitude, float | int) else list(latitude)
    if len(lats) != len(fixes):
        raise ValueError("one latitude per fix, or one for all")
    out: list[Fix | EstimationError | None] = [None] * len(fixes)
    groups: dict[int, list[tuple[int, BatchInput]]] = {}
    for i, (dwells, lat) in enumerate(zip(fixes, lats, strict=True)):
        try:
            if not dwells:
                raise EstimationError(f"{scheme}: no dwells")
            row = batch_input(dwells, lat)
            _check_geometry(scheme, dwells)
        except EstimationError as exc:
            out[i] = exc
            continue
        groups.setdefault(len(dwells), []).append((i, row))
    for rows in groups.values():
        res = solve_batch(scheme, _stack([row for _, row in rows]), errors)
        for k, (i, _) in enumerate(rows):
            out[i] = (
                fix_from_batch(res, k, scheme, lats[i], fixes[i])
                if res.valid[k]
                else EstimationError(f"{scheme}: {res.reason[k]}")
            )
    return [x for x in out if x is not None]


def _stack(rows: Sequence[BatchInput]) -> BatchInput:
    """One BatchInput of the fixes of ``rows`` (all of as many dwells)."""
    return BatchInput(
        **{
            name: np.concatenate([getattr(row, name) for row in rows], axis=0)
            for name in BatchInput.__dataclass_fields__
        }
    )


def coarse_azimuth_many(
    fixes: Sequence[Sequence[Dwell]], *, latitude: Sequence[float], errors: ErrorModel
) -> Array:
    """:func:`coarse_azimuth` of many fixes of one layout (as many dwells, at as many angles as
    the first), in one batch (rad).

    Raises:
        EstimationError: as :func:`coarse_azimuth`, for any of the fixes (the batch is one).
    """
    rows = [batch_input(d, lat) for d, lat in zip(fixes, latitude, strict=True)]
    angles = len(_clusters([d.angle for d in fixes[0]])) if fixes else 0
    if angles < 2:
        raise EstimationError("coarse heading: all dwells at one angle")
    return coarse_azimuth_batch(_stack(rows), errors, bias_free=angles >= 3)


def fix_from_batch(
    res: BatchResult, i: int, scheme: str, latitude: float, dwells: Sequence[Dwell]
) -> Fix:
    """Row i of a BatchResult as a Fix."""
    budget = {k: float(res.budget[k][i]) for k in BUDGET_KEYS}
    cov = res.base.covariance[i]
    # the bias as an offset of the up vector: y = sin r·cos p follows roll, x = −sin p pitch
    bias = res.base.bias_xy[i]
    roll0, pitch0 = float(res.base.roll[i]), float(res.base.pitch[i])
    return Fix(
        azimuth=float(res.azimuth[i]),
        variance=float(sum(budget.values())),
        budget=budget,
        gyro_bias=float(res.gyro_bias[i]),
        scheme=scheme,
        latitude=float(latitude),
        ambiguous=bool(res.ambiguous[i]),
        azimuth_alternative=float(res.alternative[i]),
        positions=tuple(float(d.angle) for d in dwells),
        measuring_time=float(sum(d.duration for d in dwells)),
        reliable=bool(res.reliable[i]),
        warning="; ".join([*res.warnings[i], *_cut_caution(dwells)]),
        gyro_drift=float(res.gyro_drift[i]),
        linear_variance=float(res.linear_variance[i]),
        base_roll=float(res.base.roll[i]),
        base_pitch=float(res.base.pitch[i]),
        base_roll_variance=float(cov[1, 1]),
        base_pitch_variance=float(cov[0, 0]),
        inclinometer_bias_roll=float(bias[1]) / (math.cos(roll0) * math.cos(pitch0)),
        inclinometer_bias_pitch=-float(bias[0]) / math.cos(pitch0),
    )


def _cut_caution(dwells: Sequence[Dwell]) -> list[str]:
    """A caution (not unreliable) when disturbed spans were cut out of dwells: what was cut is
    out of the fix, but a knock that turned the vehicle about the vertical leaves no trace in a
    horizontal gyro, and the fix would then mix two headings."""
    cut = [d for d in dwells if d.cut_time > 0.0]
    if not cut:
        return []
    seconds = sum(d.cut_time for d in cut)
    return [
        f"disturbed: {seconds:.1f} s cut out of {len(cut)} dwell(s); a knock that turned the "
        "vehicle would not show in the gyro: check it did not move"
    ]


def infer_scheme(dwells: Sequence[Dwell]) -> str:
    """The scheme name for an arbitrary set of dwells (e.g. found in a bag)."""
    roles = {d.role for d in dwells}
    if "coarse" in roles or "fine" in roles:
        return "adaptive"
    ref = _main_axis(dwells)
    main_angles = [d.angle for d in dwells if _on_axis(d.angle, ref) and d.role != "quadrant"]
    on_axis_only = len(main_angles) == len(dwells) or "quadrant" in roles
    if on_axis_only or len(_clusters([d.angle for d in dwells])) < 3:
        return "symmetric_two_position" if len(main_angles) >= 3 else "two_position"
    n = len(_clusters([d.angle for d in dwells]))
    return "four_position" if n == 4 and len(dwells) == 4 else "multi_position"


def solve_positions(
    dwells: Sequence[Dwell], *, latitude: float, errors: ErrorModel, scheme: str | None = None
) -> Fix:
    """Heading from any set of dwells: names the scheme (infer_scheme) unless ``scheme`` is
    given. Dwells on one axis only give an ambiguous fix (the mirror is not seen)."""
    if not dwells:
        raise EstimationError("no dwells")
    return solve(scheme or infer_scheme(dwells), dwells, latitude=latitude, errors=errors)
