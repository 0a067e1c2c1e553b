"""Heading estimators and their error model.

Two estimator kinds serve every scheme:

- ``cos`` (two_position, symmetric_two_position): main dwells on one axis (θ_ref and θ_ref + π).
  Weighted least squares of the tilt-compensated rates
  y_i = U_i − Ω·sin φ·sin α_i  on  [Ω·cos φ·cos α_i·cos δ_i, 1, (t_i − t̄)]
  gives c = cos(γ − θ_ref); for two equal dwells this is exactly eq. (4) with eq. (14); a drift
  column is used when the dwell order makes it free (0-180-0 with T/2, T, T/2 cancels a linear
  drift). γ − θ_ref = ±arccos c, the sign from the short quadrant dwell (or ``ambiguous``).
- ``ls`` (four_position, multi_position, adaptive, bags): weighted least squares of y_i on
  [cos α_i·cos θ_i, cos α_i·sin θ_i, 1, (t_i − t̄)] gives A ∝ cos γ, B ∝ sin γ;
  γ = atan2(B, A) needs neither the scale factor nor the latitude (except in the small tilt
  term).

Error model: every source is propagated through the scheme's own estimator with central finite
differences of the estimator itself (Jacobians w.r.t. the dwell means, elevations, encoder
angles, and the latitude used); the scale factor through J_U·(Earth-rate part of U). Noise is
diagonal (data, with the configured ARW as floor); drift is J·C_b·Jᵀ with C_b the covariance
of the dwell means under bias instability and rate random walk (model.bias_mean_covariance).
For the ``cos`` kind the propagation is done for c, and the arccos is then propagated exactly
(posterior of γ on a grid, with the sign evidence of the quadrant dwell), so near γ = 0 or π the
variance stays honest and the fix says it is not reliable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core.model import bias_mean_covariance
from nfs_ros.core.types import BUDGET_KEYS, SCHEMES, Dwell, ErrorModel, Fix
from nfs_ros.core.units import EARTH_RATE, wrap_2pi, wrap_pi
from nfs_ros.errors import EstimationError

Array = NDArray[np.float64]

#: Dwells whose angles agree within this are one position (rad).
ANGLE_TOLERANCE = math.radians(1.0)
#: A drift column is estimated when it inflates the heading variance by at most this factor.
DRIFT_INFLATION_LIMIT = 1.05
#: |cos γ| may exceed 1 by this many σ before the data are refused.
COS_EXCESS_SIGMAS = 5.0
#: Reliability: exact / first-order variance above this, or |sin γ| below this many σ_c.
NONLINEAR_RATIO = 1.25
SIN_SIGMAS = 4.0
#: Pooled noise replaces the ARW floor only when it exceeds it by this factor of its own
#: relative standard error (√(2/ν)), and a single dwell only when 3× above the pooled level.
NOISE_SIGNIFICANCE = 3.0
BATCH_DOF = 15.0
_GRID = 801
_MIN_VARIANCE = 1e-24

_H_U = 1e-9
_H_ANGLE = 1e-6


@dataclass(frozen=True)
class BatchInput:
    """R fixes of one layout (n dwells each): arrays (R, n) unless noted."""

    theta: Array
    rate: Array
    alpha: Array
    t_start: Array
    t_end: Array
    rate_var: Array  # data variance of each mean
    tilt_var: Array
    latitude: Array  # (R,)
    main: NDArray[np.bool_]  # (n,)
    quadrant: NDArray[np.bool_]  # (n,)


@dataclass(frozen=True)
class BatchResult:
    """Results of solve_batch, arrays (R,) unless noted."""

    azimuth: Array
    variance: Array
    budget: dict[str, Array]
    gyro_bias: Array
    gyro_drift: Array
    ambiguous: NDArray[np.bool_]
    alternative: Array
    reliable: NDArray[np.bool_]
    linear_variance: Array
    valid: NDArray[np.bool_]
    reason: list[str]
    drift_estimated: bool


def _wls(x: Array, y: Array, w: Array) -> tuple[Array, Array]:
    """Batched weighted least squares: x (R,n,p), y (R,n), w (R,n) → (coef (R,p), inv (R,p,p))."""
    xw = x * w[:, :, None]
    m = np.einsum("rnp,rnq->rpq", xw, x)
    inv = np.linalg.inv(m)
    coef = np.einsum("rpq,rq->rp", inv, np.einsum("rnp,rn->rp", xw, y))
    return coef, inv


def _ls_core(
    u: Array, alpha: Array, theta: Array, tmid: Array, w: Array, lat: Array, drift: bool
) -> tuple[Array, Array, Array]:
    y = u - EARTH_RATE * np.sin(lat)[:, None] * np.sin(alpha)
    ca = np.cos(alpha)
    cols = [ca * np.cos(theta), ca * np.sin(theta), np.ones_like(u)]
    if drift:
        cols.append(tmid - tmid.mean(axis=1, keepdims=True))
    coef, _ = _wls(np.stack(cols, axis=2), y, w)
    gamma = np.arctan2(coef[:, 1], coef[:, 0])
    return gamma, coef[:, 2], coef[:, 3] if drift else np.zeros_like(gamma)


def _cos_core(
    u: Array,
    alpha: Array,
    theta: Array,
    tmid: Array,
    w: Array,
    lat: Array,
    drift: bool,
    ref: Array,
    sign: Array,
) -> tuple[Array, Array, Array]:
    """c = cos(γ − θ_ref) from main dwells only (w = 0 elsewhere)."""
    delta = theta - ref[:, None]
    omh = EARTH_RATE * np.cos(lat)[:, None] * np.cos(alpha)
    y0 = u - EARTH_RATE * np.sin(lat)[:, None] * np.sin(alpha)
    cols = [omh * np.cos(delta), np.ones_like(u)]
    if drift:
        tw = (tmid * w).sum(axis=1, keepdims=True) / w.sum(axis=1, keepdims=True)
        cols.append(tmid - tw)
    x = np.stack(cols, axis=2)
    s = np.zeros(u.shape[0])
    for _ in range(3):  # the sin(δ) offset of imperfect 180° steps, from the current estimate
        coef, _ = _wls(x, y0 - omh * np.sin(delta) * s[:, None], w)
        s = sign * np.sqrt(np.clip(1.0 - coef[:, 0] ** 2, 0.0, None))
    return coef[:, 0], coef[:, 1], coef[:, 2] if drift else np.zeros_like(s)


def _drift_allowed(kind: str, b: BatchInput, w: Array, tmid: Array) -> bool:
    """Estimate a drift when it costs at most DRIFT_INFLATION_LIMIT in heading variance
    (judged on the first row, at its no-drift heading for the ``ls`` kind)."""
    used = b.main if kind == "cos" else np.ones_like(b.main)
    if used.sum() < (3 if kind == "cos" else 4):  # parameters including the drift
        return False
    th, al = b.theta[:1], b.alpha[:1]
    wt = w[:1] * used
    if kind == "cos":
        ref = th[:, int(np.argmax(b.main))]
        base = [np.cos(th - ref[:, None]), np.ones_like(th)]
        direction = np.array([1.0, 0.0, 0.0])
    else:
        base = [np.cos(al) * np.cos(th), np.cos(al) * np.sin(th), np.ones_like(th)]
        g = _ls_core(b.rate[:1], al, th, tmid[:1], wt, b.latitude[:1], False)[0][0]
        direction = np.array([-math.sin(g), math.cos(g), 0.0, 0.0])
    tm = tmid[:1] - (tmid[:1] * wt).sum() / wt.sum()
    try:
        _, inv0 = _wls(np.stack(base, axis=2), np.zeros_like(th), wt)
        _, inv1 = _wls(np.stack([*base, tm], axis=2), np.zeros_like(th), wt)
    except np.linalg.LinAlgError:
        return False
    d0 = direction[: inv0.shape[1]]
    d1 = np.concatenate([direction, [0.0]])[: inv1.shape[1]]
    var0 = d0 @ inv0[0] @ d0
    var1 = d1 @ inv1[0] @ d1
    return bool(np.isfinite(var1) and var1 <= DRIFT_INFLATION_LIMIT * var0)


def _noise_variance(b: BatchInput, errors: ErrorModel) -> Array:
    """Variance of each dwell mean from white noise: pooled data vs the ARW floor."""
    dur = b.t_end - b.t_start
    dens = b.rate_var * dur  # N² estimate per dwell
    pooled = (dens * dur).sum(axis=1) / dur.sum(axis=1)
    floor = errors.arw**2
    nu = BATCH_DOF * b.theta.shape[1]
    significant = pooled > floor * (1.0 + NOISE_SIGNIFICANCE * math.sqrt(2.0 / nu))
    level = np.where(significant | (floor <= 0.0), np.maximum(pooled, floor), floor)
    per = level[:, None] / dur
    outlier = b.rate_var > 3.0 * per
    return np.where(outlier, b.rate_var, per)


def _jac(
    fun: object, args: dict[str, Array], names: Sequence[tuple[str, float]], angular: bool
) -> dict[str, Array]:
    """Central differences of fun(**args) → (R,) w.r.t. each column of each named (R,n)/(R,)
    argument (output differences wrapped to (−π, π] when ``angular``); returns
    {name: (R,n) or (R,)}."""
    r = next(iter(args.values())).shape[0]
    pert: list[dict[str, Array]] = []
    index: list[tuple[str, int, float]] = []
    for name, h in names:
        a = args[name]
        cols = a.shape[1] if a.ndim == 2 else 1
        for j in range(cols):
            for sgn in (1.0, -1.0):
                d = {k: v for k, v in args.items()}
                ap = a.copy()
                if a.ndim == 2:
                    ap[:, j] += sgn * h
                else:
                    ap += sgn * h
                d[name] = ap
                pert.append(d)
            index.append((name, j, h))
    stacked = {k: np.concatenate([p[k] for p in pert], axis=0) for k in args}
    out = np.asarray(fun(**stacked)).reshape(len(pert), r)  # type: ignore[operator]
    res: dict[str, Array] = {}
    for i, (name, j, h) in enumerate(index):
        diff = out[2 * i] - out[2 * i + 1]
        if angular:
            diff = wrap_pi(diff)
        val = diff / (2 * h)
        a = args[name]
        if a.ndim == 2:
            res.setdefault(name, np.zeros_like(a))[:, j] = val
        else:
            res[name] = val
    return res


def _budget(
    jac: dict[str, Array],
    earth: Array,
    noise_var: Array,
    cb: Array,
    b: BatchInput,
    errors: ErrorModel,
) -> dict[str, Array]:
    ju = jac["u"]
    return {
        "noise": (ju**2 * noise_var).sum(axis=1),
        "drift": np.einsum("ri,rij,rj->r", ju, cb, ju),
        "scale_factor": (ju * earth).sum(axis=1) ** 2 * errors.scale_factor_sigma**2,
        "tilt": (jac["alpha"] ** 2 * (errors.tilt_sigma**2 + b.tilt_var)).sum(axis=1),
        "indexing": (jac["theta"] ** 2).sum(axis=1) * errors.index_sigma**2,
        "latitude": jac["lat"] ** 2 * errors.latitude_sigma**2,
    }


def _bias_cov(b: BatchInput, errors: ErrorModel) -> Array:
    cache: dict[bytes, Array] = {}
    out = np.zeros((b.theta.shape[0], b.theta.shape[1], b.theta.shape[1]))
    t0 = b.t_start - b.t_start[:, :1]
    t1 = b.t_end - b.t_start[:, :1]
    for r in range(out.shape[0]):
        key = np.round(np.concatenate([t0[r], t1[r]]), 6).tobytes()
        if key not in cache:
            cache[key] = bias_mean_covariance(
                t0[r], t1[r], errors.bias_instability, errors.rate_random_walk
            )
        out[r] = cache[key]
    return out


def _phi(z: Array) -> Array:
    """Standard normal CDF (Abramowitz–Stegun 7.1.26 erf, |error| < 1.5e-7)."""
    x = np.abs(z) / math.sqrt(2.0)
    t = 1.0 / (1.0 + 0.3275911 * x)
    poly = t * (
        0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))
    )
    erf = 1.0 - poly * np.exp(-x * x)
    return np.asarray(0.5 * (1.0 + np.sign(z) * erf))


def _exact_arccos(
    c: Array, var_c: Array, s_hat: Array, var_s: Array, sign: Array, has_quadrant: bool
) -> Array:
    """E[(ψ − ψ̂)²] under the posterior of ψ = γ − θ_ref given ĉ ~ N(cos ψ, var_c), the
    quadrant evidence (the sign of ŝ, ŝ ~ N(sin ψ, var_s), when present) and a uniform prior
    on ψ; ψ̂ = sign·arccos ĉ. Without quadrant data the chosen branch only (ambiguous fix)."""
    sc = np.sqrt(var_c)
    lo = np.arccos(np.clip(c + 8 * sc, -1, 1))
    hi = np.arccos(np.clip(c - 8 * sc, -1, 1))
    u = np.linspace(0.0, 1.0, _GRID)[None, :]
    psi = lo[:, None] + (hi - lo)[:, None] * u  # branch ψ ≥ 0
    logl = -((np.cos(psi) - c[:, None]) ** 2) / (2 * var_c[:, None])
    psi_hat = (sign * np.arccos(np.clip(c, -1, 1)))[:, None]
    if has_quadrant:
        # only the sign of ŝ is used by the estimator, so only its evidence enters here
        z = np.sign(s_hat)[:, None] * np.sin(psi) / np.sqrt(var_s)[:, None]
        lp = logl + np.log(np.maximum(_phi(z), 1e-300))
        lm = logl + np.log(np.maximum(_phi(-z), 1e-300))
        m = np.maximum(lp.max(axis=1), lm.max(axis=1))[:, None]
        wp, wm = np.exp(lp - m), np.exp(lm - m)
        num = (wp * wrap_pi(psi - psi_hat) ** 2).sum(axis=1) + (
            wm * wrap_pi(-psi - psi_hat) ** 2
        ).sum(axis=1)
        return np.asarray(num / (wp.sum(axis=1) + wm.sum(axis=1)))
    wts = np.exp(logl - logl.max(axis=1, keepdims=True))
    return np.asarray((wts * (psi - np.abs(psi_hat)) ** 2).sum(axis=1) / wts.sum(axis=1))


def solve_batch(scheme: str, b: BatchInput, errors: ErrorModel) -> BatchResult:
    """Vectorised solve of R fixes sharing one layout (used by solve and the benchmark).

    Rows that cannot be solved have valid = False and a reason; solve() raises for them.
    """
    kind = "cos" if scheme in ("two_position", "symmetric_two_position") else "ls"
    r = b.theta.shape[0]
    tmid = 0.5 * (b.t_start + b.t_end)
    noise_var = _noise_variance(b, errors)
    w = 1.0 / np.maximum(noise_var, 1e-40)
    reasons = [""] * r
    if kind == "cos":
        w_main = w * b.main
        drift = _drift_allowed("cos", b, w, tmid)
        ref = b.theta[:, int(np.argmax(b.main))]
        sign = np.ones(r)
        c, bias, dr = _cos_core(
            b.rate, b.alpha, b.theta, tmid, w_main, b.latitude, drift, ref, sign
        )
        # sign from the quadrant dwells: residual against the prediction without the sin part
        omh = EARTH_RATE * np.cos(b.latitude)[:, None] * np.cos(b.alpha)
        delta = b.theta - ref[:, None]
        tw = (tmid * w_main).sum(axis=1, keepdims=True) / w_main.sum(axis=1, keepdims=True)
        pred = (
            bias[:, None]
            + dr[:, None] * (tmid - tw)
            + omh * np.cos(delta) * c[:, None]
            + EARTH_RATE * np.sin(b.latitude)[:, None] * np.sin(b.alpha)
        )
        has_q = bool(b.quadrant.any())
        cb = _bias_cov(b, errors)
        if has_q:
            g = omh * np.sin(delta) * b.quadrant
            wq = w * b.quadrant
            s_hat = ((b.rate - pred) * g * wq).sum(axis=1) / np.maximum(
                (g * g * wq).sum(axis=1), 1e-300
            )
            # variance of ŝ: quadrant noise, bias estimate, bias change (C_b)
            hq = g * wq / np.maximum((g * g * wq).sum(axis=1, keepdims=True), 1e-300)
            hb = w_main / w_main.sum(axis=1, keepdims=True)
            v = hq - hb * hq.sum(axis=1, keepdims=True)
            var_s = (v**2 * noise_var).sum(axis=1) + np.einsum("ri,rij,rj->r", v, cb, v)
            sign = np.where(s_hat >= 0, 1.0, -1.0)
            c, bias, dr = _cos_core(
                b.rate, b.alpha, b.theta, tmid, w_main, b.latitude, drift, ref, sign
            )
        else:
            s_hat = np.zeros(r)
            var_s = np.ones(r)

        def fun(u: Array, alpha: Array, theta: Array, lat: Array) -> Array:
            rep = u.shape[0] // r
            rr = np.tile(ref, rep)  # θ_ref fixed: a moved first dwell acts through sin δ
            return _cos_core(
                u,
                alpha,
                theta,
                np.tile(tmid, (rep, 1)),
                np.tile(w_main, (rep, 1)),
                lat,
                drift,
                rr,
                np.tile(sign, rep),
            )[0]

        jac = _jac(
            fun,
            {"u": b.rate, "alpha": b.alpha, "theta": b.theta, "lat": b.latitude},
            [("u", _H_U), ("alpha", _H_ANGLE), ("theta", _H_ANGLE), ("lat", _H_ANGLE)],
            angular=False,
        )
        psi = sign * np.arccos(np.clip(c, -1, 1))
        gamma = ref + psi
        earth = EARTH_RATE * (
            np.cos(b.latitude)[:, None] * np.cos(b.alpha) * np.cos(gamma[:, None] - b.theta)
            + np.sin(b.latitude)[:, None] * np.sin(b.alpha)
        )
        budget_c = _budget(jac, earth, noise_var, cb, b, errors)
        var_c = np.maximum(sum(budget_c.values()), _MIN_VARIANCE)
        sin2 = 1.0 - np.clip(c, -1, 1) ** 2
        lin = var_c / np.maximum(sin2, 1e-300)
        exact = np.maximum(_exact_arccos(c, var_c, s_hat, var_s, sign, has_q), _MIN_VARIANCE)
        for i in np.flatnonzero(np.abs(c) > 1.0 + COS_EXCESS_SIGMAS * np.sqrt(var_c)):
            reasons[i] = (
                f"|cos γ| = {abs(c[i]):.4f} exceeds 1 by more than "
                f"{COS_EXCESS_SIGMAS:g}σ: the rates do not fit the Earth-rate model "
                "(wrong latitude, scale factor, disturbance?)"
            )
        reliable = (exact <= NONLINEAR_RATIO * lin) & (
            np.sqrt(sin2) >= SIN_SIGMAS * np.sqrt(var_c)
        )
        # at the singular edge ψ² ≈ 2(1 − c): an error of ~σ_c in c costs ~2σ_c in ψ²
        variance = np.where(reliable, lin, np.maximum(exact, 2.0 * np.sqrt(var_c)))
        scale = variance / var_c
        budget = {k: budget_c[k] * scale for k in BUDGET_KEYS}
        ambiguous = np.full(r, not has_q)
        alternative = np.where(ambiguous, wrap_2pi(ref - psi), np.nan)
        lin_var = lin
    else:
        drift = _drift_allowed("ls", b, w, tmid)

        def fun(u: Array, alpha: Array, theta: Array, lat: Array) -> Array:
            rep = u.shape[0] // r
            return _ls_core(
                u, alpha, theta, np.tile(tmid, (rep, 1)), np.tile(w, (rep, 1)), lat, drift
            )[0]

        try:
            gamma, bias, dr = _ls_core(b.rate, b.alpha, b.theta, tmid, w, b.latitude, drift)
            jac = _jac(
                fun,
                {"u": b.rate, "alpha": b.alpha, "theta": b.theta, "lat": b.latitude},
                [("u", _H_U), ("alpha", _H_ANGLE), ("theta", _H_ANGLE), ("lat", _H_ANGLE)],
                angular=True,
            )
        except np.linalg.LinAlgError as exc:
            raise EstimationError(
                f"{scheme}: the positions do not determine the heading "
                "(need 3 distinct angles not all on one axis)"
            ) from exc
        earth = EARTH_RATE * (
            np.cos(b.latitude)[:, None] * np.cos(b.alpha) * np.cos(gamma[:, None] - b.theta)
            + np.sin(b.latitude)[:, None] * np.sin(b.alpha)
        )
        cb = _bias_cov(b, errors)
        budget = _budget(jac, earth, noise_var, cb, b, errors)
        variance = np.maximum(sum(budget.values()), _MIN_VARIANCE)
        budget["noise"] = budget["noise"] + (variance - sum(budget.values()))  # the floor
        reliable = np.ones(r, dtype=bool)
        ambiguous = np.zeros(r, dtype=bool)
        alternative = np.full(r, np.nan)
        lin_var = variance
    valid = np.array([not x for x in reasons]) & np.isfinite(gamma) & np.isfinite(variance)
    for i in np.flatnonzero(~valid):
        reasons[i] = reasons[i] or "non-finite result"
    return BatchResult(
        azimuth=wrap_2pi(gamma),
        variance=variance,
        budget=budget,
        gyro_bias=bias,
        gyro_drift=dr,
        ambiguous=ambiguous,
        alternative=alternative,
        reliable=reliable,
        linear_variance=lin_var,
        valid=valid,
        reason=reasons,
        drift_estimated=drift,
    )


_ROLES_MAIN = ("main", "coarse", "fine", "")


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
        )
        if not all(math.isfinite(v) for v in vals):
            raise EstimationError(f"dwell {i} holds a non-finite value: {d}")
        if d.mean_rate_variance < 0 or d.tilt_variance < 0:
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


def _axis_masks(dwells: Sequence[Dwell]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Main = dwells on the first dwell's axis (θ_ref or θ_ref + π), quadrant = the others;
    explicit roles win."""
    ref = dwells[0].angle
    main, quad = [], []
    for d in dwells:
        on_axis = (
            min(abs(wrap_pi(d.angle - ref)), abs(wrap_pi(d.angle - ref - math.pi)))
            <= ANGLE_TOLERANCE
        )
        is_q = d.role == "quadrant" or (d.role in ("", "main") and not on_axis)
        main.append(not is_q and on_axis)
        quad.append(is_q)
    return np.array(main), np.array(quad)


def batch_input(dwells: Sequence[Dwell], latitude: float, scheme: str) -> BatchInput:
    """Arrays of one fix for solve_batch (checks the data)."""
    _check_dwells(dwells, latitude)
    if scheme in ("two_position", "symmetric_two_position"):
        main, quad = _axis_masks(dwells)
    else:
        main, quad = np.ones(len(dwells), dtype=bool), np.zeros(len(dwells), dtype=bool)

    def col(name: str) -> Array:
        return np.array([[float(getattr(d, name)) for d in dwells]])

    return BatchInput(
        theta=col("angle"),
        rate=col("mean_rate"),
        alpha=-col("pitch"),
        t_start=col("t_start"),
        t_end=col("t_start") + col("duration"),
        rate_var=col("mean_rate_variance"),
        tilt_var=col("tilt_variance"),
        latitude=np.array([float(latitude)]),
        main=main,
        quadrant=quad,
    )


def _check_geometry(scheme: str, dwells: Sequence[Dwell], b: BatchInput) -> None:
    n_main = int(b.main.sum())
    angles = [d.angle for d in dwells]
    if scheme == "two_position":
        need = 2
    elif scheme == "symmetric_two_position":
        need = 3
    else:
        need = 0
    if need:
        main_angles = [a for a, m in zip(angles, b.main, strict=True) if m]
        if n_main < need or len(_clusters(main_angles)) != 2:
            raise EstimationError(
                f"{scheme} needs >= {need} dwells on one axis at two opposite "
                f"angles, got angles (deg) "
                f"{[round(math.degrees(a), 3) for a in angles]}"
            )
        return
    minimum = {"four_position": 4, "multi_position": 3, "adaptive": 3}[scheme]
    cl = _clusters(angles)
    if len(dwells) < minimum or len(cl) < 3:
        raise EstimationError(
            f"{scheme} needs >= {minimum} dwells at >= 3 distinct angles, got "
            f"{len(dwells)} dwells at {len(cl)} distinct angles"
        )


def solve(scheme: str, dwells: Sequence[Dwell], *, latitude: float, errors: ErrorModel) -> Fix:
    """Heading from the dwells of a scheme.

    Args:
        scheme: one of SCHEMES.
        dwells: the dwells in the order visited (roles optional: "quadrant" marks the sign
            position of the two-position schemes; without roles, dwells off the first dwell's
            axis are taken as quadrant dwells).
        latitude: latitude used (rad).
        errors: the error model (1σ sources).

    Returns:
        The Fix, with the variance budget of every source.

    Raises:
        EstimationError: unknown scheme, too few or badly placed positions, NaN/inf, a rate far
            from the Earth-rate model (|cos γ| > 1 beyond noise), unusable latitude.
    """
    if scheme not in SCHEMES:
        raise EstimationError(f"unknown scheme {scheme!r}; known: {', '.join(SCHEMES)}")
    if not dwells:
        raise EstimationError(f"{scheme}: no dwells")
    b = batch_input(dwells, latitude, scheme)
    _check_geometry(scheme, dwells, b)
    res = solve_batch(scheme, b, errors)
    if not res.valid[0]:
        raise EstimationError(f"{scheme}: {res.reason[0]}")
    return fix_from_batch(res, 0, scheme, latitude, dwells)


def fix_from_batch(
    res: BatchResult, i: int, scheme: str, latitude: float, dwells: Sequence[Dwell]
) -> Fix:
    """Row i of a BatchResult as a Fix."""
    budget = {k: float(res.budget[k][i]) for k in BUDGET_KEYS}
    variance = float(sum(budget.values()))
    reliable = bool(res.reliable[i])
    warning = (
        ""
        if reliable
        else (
            "heading near the turntable axis of the two-position scheme (γ ≈ 0 or π): the arccos "
            "is singular there; variance from its exact propagation, prefer a full-circle scheme"
        )
    )
    return Fix(
        azimuth=float(res.azimuth[i]),
        variance=variance,
        budget=budget,
        gyro_bias=float(res.gyro_bias[i]),
        scheme=scheme,
        latitude=float(latitude),
        ambiguous=bool(res.ambiguous[i]),
        azimuth_alternative=float(res.alternative[i]),
        positions=tuple(float(d.angle) for d in dwells),
        measuring_time=float(sum(d.duration for d in dwells)),
        reliable=reliable,
        warning=warning,
        gyro_drift=float(res.gyro_drift[i]),
        linear_variance=float(res.linear_variance[i]),
    )


def infer_scheme(dwells: Sequence[Dwell]) -> str:
    """The estimator for an arbitrary set of dwells (e.g. found in a bag)."""
    roles = {d.role for d in dwells}
    if "coarse" in roles or "fine" in roles:
        return "adaptive"
    ref = dwells[0].angle
    main_angles = [
        d.angle
        for d in dwells
        if min(abs(wrap_pi(d.angle - ref)), abs(wrap_pi(d.angle - ref - math.pi)))
        <= ANGLE_TOLERANCE
        and d.role != "quadrant"
    ]
    on_axis_only = len(main_angles) == len(dwells) or "quadrant" in roles
    if on_axis_only or len(_clusters([d.angle for d in dwells])) < 3:
        return "symmetric_two_position" if len(main_angles) >= 3 else "two_position"
    n = len(_clusters([d.angle for d in dwells]))
    return "four_position" if n == 4 and len(dwells) == 4 else "multi_position"


def solve_positions(
    dwells: Sequence[Dwell], *, latitude: float, errors: ErrorModel, scheme: str | None = None
) -> Fix:
    """Heading from any set of dwells: picks the estimator (infer_scheme) unless ``scheme`` is
    given. Dwells on one axis only give an (ambiguous) two-position fix; three or more distinct
    angles give the least-squares full-circle fix."""
    if not dwells:
        raise EstimationError("no dwells")
    return solve(scheme or infer_scheme(dwells), dwells, latitude=latitude, errors=errors)
