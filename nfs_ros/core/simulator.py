"""Sample-level simulators of the gyro, inclinometer, turntable and base (deterministic from a
seed), and simulate_fix, which runs a scheme's plan through them.

Gyro noise model (all SI), per sample at rate f = rate_hz, dt = 1/f:
- ARW N (rad/√s): white rate noise of std N·√f per sample (Allan: N/√τ).
- Bias instability B (rad/s): a bank of first-order Gauss–Markov processes (model.flicker_bank,
  3 per decade, correlation times τ_min..τ_max, default 0.1 s..5e4 s) whose spectrum
  approximates flicker noise B²/(2πf): the Allan deviation is flat at ≈ 0.664·B for
  τ_min ≲ τ ≲ τ_max/5 (read B as flat minimum / 0.664, IEEE Std 952).
- Rate random walk K (rad/s/√s): the bias integrates white noise of density K
  (Allan: K·√(τ/3)).
- Quantisation q (rad/s): the integrated angle is quantised in steps of q·dt with the remainder
  carried, as in an integrating (angle-output) gyro: Allan √3·q·dt/τ. 0 disables it.
- Constant bias and scale-factor error as in CONTRACT.md §1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.core.accumulator import DwellAccumulator
from nfs_ros.core.model import FLICKER_TAU_MAX, FLICKER_TAU_MIN, flicker_bank, sensed_earth_rate
from nfs_ros.core.schemes import PlannedPosition, plan, plan_adaptive_fine
from nfs_ros.core.types import Dwell, ErrorModel
from nfs_ros.errors import ConfigError, DeviceError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GyroSimConfig:
    """Gyro grade and errors (SI): arw rad/√s, bias rad/s, bias_instability rad/s,
    rate_random_walk rad/s/√s, scale_factor_error fraction, quantization rad/s (0 = off),
    rate_hz Hz; flicker band (s) of the bias-instability model."""

    arw: float
    bias: float
    bias_instability: float
    rate_random_walk: float
    scale_factor_error: float
    quantization: float
    rate_hz: float
    flicker_tau_min: float = FLICKER_TAU_MIN
    flicker_tau_max: float = FLICKER_TAU_MAX

    def __post_init__(self) -> None:
        for name in ("arw", "bias_instability", "rate_random_walk", "quantization"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"GyroSimConfig.{name} must be finite and >= 0, got {v!r}")
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ConfigError(f"GyroSimConfig.rate_hz must be > 0, got {self.rate_hz!r}")
        if not (math.isfinite(self.bias) and math.isfinite(self.scale_factor_error)):
            raise ConfigError("GyroSimConfig.bias and scale_factor_error must be finite")
        if not 0.0 < self.flicker_tau_min < self.flicker_tau_max:
            raise ConfigError("need 0 < flicker_tau_min < flicker_tau_max")


@dataclass(frozen=True)
class Disturbance:
    """A bump: extra rate (rad/s) on the gyro during [t_start, t_start + duration)."""

    t_start: float
    duration: float
    rate: float


class _GaussMarkovBank:
    """State of several AR(1) processes, advanced sample by sample or vectorised in blocks."""

    def __init__(self, taus: Array, sigmas: Array, dt: float, x0: Array) -> None:
        self.a = np.exp(-dt / taus)
        self.c = sigmas * np.sqrt(1.0 - self.a**2)
        self.x = x0.copy()
        self.block = np.maximum(1, np.floor(30.0 * taus / dt)).astype(np.int64)

    def run(self, w: Array) -> Array:
        """w: (n, k) standard normals → (n,) sum of the processes after each innovation."""
        n = w.shape[0]
        total = np.zeros(n)
        for k in range(self.a.size):
            a, c, x = self.a[k], self.c[k], self.x[k]
            out = np.empty(n)
            for s in range(0, n, int(self.block[k])):
                e = min(n, s + int(self.block[k]))
                i = np.arange(1, e - s + 1, dtype=float)
                la = math.log(a)
                seg = np.exp(la * i) * (x + np.cumsum(np.exp(-la * i) * c * w[s:e, k]))
                out[s:e] = seg
                x = seg[-1]
            self.x[k] = x
            total += out
        return total


class GyroSimulator:
    """Single-axis FOG on the turntable; samples at 1/rate_hz, the first at t = 0."""

    def __init__(
        self,
        config: GyroSimConfig,
        truth_azimuth: float,
        latitude: float,
        seed: int,
        *,
        disturbances: Sequence[Disturbance] = (),
    ) -> None:
        """Create the gyro.

        Args:
            config: grade and errors.
            truth_azimuth: true γ0 (rad).
            latitude: true latitude (rad).
            seed: RNG seed (the stream is deterministic from it).
            disturbances: bumps added to the rate (added keyword).
        """
        self.config = config
        self.truth_azimuth = float(truth_azimuth)
        self.latitude = float(latitude)
        self.disturbances = tuple(disturbances)
        self._rng = np.random.default_rng(seed)
        self.dt = 1.0 / config.rate_hz
        taus, sigmas = flicker_bank(
            config.bias_instability, config.flicker_tau_min, config.flicker_tau_max
        )
        self._bank = _GaussMarkovBank(
            taus, sigmas, self.dt, self._rng.standard_normal(taus.size) * sigmas
        )
        self._n_gm = taus.size
        self._rrw = 0.0
        self._residual = 0.0
        self._k = 0

    @property
    def time(self) -> float:
        """Time of the next sample (s)."""
        return self._k * self.dt

    def step(self, theta: float, alpha: float) -> float:
        """One sample (rad/s) at the current turntable angle θ and axis elevation α."""
        return float(self.run(np.array([theta]), np.array([alpha]))[0])

    def run(self, thetas: ArrayLike, alphas: ArrayLike) -> Array:
        """Consecutive samples for the given angle and elevation of each (same stream as
        repeated step(); equal to rounding)."""
        th = np.atleast_1d(np.asarray(thetas, dtype=float))
        al = np.broadcast_to(np.asarray(alphas, dtype=float), th.shape)
        n = th.size
        cfg = self.config
        w = self._rng.standard_normal((n, 2 + self._n_gm))
        t = (self._k + np.arange(n)) * self.dt
        rate = (
            np.asarray(
                sensed_earth_rate(
                    self.truth_azimuth, th, self.latitude, al, cfg.scale_factor_error
                )
            )
            + cfg.bias
        )
        rate = rate + cfg.arw * math.sqrt(cfg.rate_hz) * w[:, 0]
        if self._n_gm:
            rate = rate + self._bank.run(w[:, 2:])
        if cfg.rate_random_walk > 0.0:
            walk = self._rrw + np.cumsum(cfg.rate_random_walk * math.sqrt(self.dt) * w[:, 1])
            rate = rate + walk
            self._rrw = float(walk[-1])
        for d in self.disturbances:
            rate = rate + np.where((t >= d.t_start) & (t < d.t_start + d.duration), d.rate, 0.0)
        if cfg.quantization > 0.0:
            step = cfg.quantization * self.dt
            angle = self._residual + np.cumsum(rate * self.dt)
            counts = np.round(angle / step)
            rate = np.diff(np.concatenate(([0.0], counts))) * cfg.quantization
            self._residual = float(angle[-1] - counts[-1] * step)
        self._k += n
        return np.asarray(rate, dtype=float)


def simulate_static_gyro(n: int, config: GyroSimConfig, seed: int, *, rate: float = 0.0) -> Array:
    """A static noise-only record: ``rate`` + constant bias + every noise term of ``config``
    (no Earth rate), n samples at config.rate_hz. For Allan tests: ARW N, bias instability B
    (flat Allan floor 0.664·B), rate random walk K, quantisation as in the module docstring."""
    if n < 1:
        raise ConfigError("n must be >= 1")
    gyro = GyroSimulator(config, 0.0, 0.0, seed)
    # latitude 0, axis horizontal pointing north would sense Ω; point it east instead
    samples = gyro.run(np.full(n, -math.pi / 2), np.zeros(n))
    return samples + rate if config.quantization == 0.0 else _requantize(samples + rate, config)


def _requantize(samples: Array, config: GyroSimConfig) -> Array:
    # the added constant must pass through the same angle quantiser
    step = config.quantization / config.rate_hz
    angle = np.cumsum(samples / config.rate_hz)
    counts = np.round(angle / step)
    return np.diff(np.concatenate(([0.0], counts))) * config.quantization


@dataclass(frozen=True)
class InclinometerSimConfig:
    """Inclinometer: white noise (rad, per sample), biases (rad), sample rate (Hz)."""

    noise: float
    bias_roll: float
    bias_pitch: float
    rate_hz: float


class InclinometerSimulator:
    """Platform roll/pitch sensor with bias and white noise."""

    def __init__(self, config: InclinometerSimConfig, seed: int) -> None:
        """Create the sensor, deterministic from ``seed``."""
        self.config = config
        self._rng = np.random.default_rng(seed)

    def step(self, true_roll: float, true_pitch: float) -> tuple[float, float]:
        """One measurement (roll, pitch) in rad."""
        w = self._rng.standard_normal(2) * self.config.noise
        return (
            true_roll + self.config.bias_roll + float(w[0]),
            true_pitch + self.config.bias_pitch + float(w[1]),
        )

    def run(self, n: int, true_roll: float, true_pitch: float) -> tuple[Array, Array]:
        """n measurements at a constant true tilt (same stream as n step() calls)."""
        w = self._rng.standard_normal((n, 2)) * self.config.noise
        return (
            true_roll + self.config.bias_roll + w[:, 0],
            true_pitch + self.config.bias_pitch + w[:, 1],
        )


@dataclass(frozen=True)
class TurntableSimConfig:
    """Turntable: max_rate rad/s, acceleration rad/s², index_sigma rad (1σ error of the encoder
    angle at each stop: true = encoder + error), encoder_resolution rad (0 = exact),
    settle_time s (busy after arrival), min_angle/max_angle rad (commands outside refused)."""

    max_rate: float
    acceleration: float
    index_sigma: float
    encoder_resolution: float
    settle_time: float
    min_angle: float
    max_angle: float


class TurntableSimulator:
    """Trapezoidal-profile turntable with indexing error, encoder quantisation and settling."""

    _SUBSTEP = 1e-3

    def __init__(self, config: TurntableSimConfig, seed: int) -> None:
        """Start at rest at θ = 0 (true and encoder)."""
        if config.max_rate <= 0 or config.acceleration <= 0:
            raise ConfigError("turntable max_rate and acceleration must be > 0")
        self.config = config
        self._rng = np.random.default_rng(seed)
        self._pos = 0.0
        self._vel = 0.0
        self._target = 0.0
        self._index_error = 0.0
        self._moving = False
        self._settle_left = 0.0
        self.stalled = False

    def command(self, target: float) -> None:
        """Move to an absolute encoder angle (rad); the true stop is target + index error.

        Raises:
            DeviceError: target outside [min_angle, max_angle] or not finite.
        """
        if not math.isfinite(target) or not (
            self.config.min_angle <= target <= self.config.max_angle
        ):
            raise DeviceError(
                f"target {target!r} rad outside [{self.config.min_angle}, {self.config.max_angle}]"
            )
        self._index_error = float(self._rng.standard_normal()) * self.config.index_sigma
        self._target = target + self._index_error
        self._moving = True
        self._settle_left = self.config.settle_time

    def stop(self) -> None:
        """Stop where the table is (with the maximum deceleration)."""
        if self._moving:
            v = self._vel
            self._target = self._pos + math.copysign(v * v / (2 * self.config.acceleration), v)
            self._settle_left = self.config.settle_time

    def update(self, dt: float) -> float:
        """Advance by dt seconds; returns the true angle (rad)."""
        if dt < 0:
            raise ValueError("dt must be >= 0")
        left = dt
        while left > 0:
            h = min(self._SUBSTEP, left)
            left -= h
            if self.stalled:
                self._vel = 0.0
                continue
            if self._moving:
                self._advance(h)
            elif self._settle_left > 0:
                self._settle_left = max(0.0, self._settle_left - h)
        return self._pos

    def _advance(self, h: float) -> None:
        cfg = self.config
        d = self._target - self._pos
        v_des = math.copysign(min(cfg.max_rate, math.sqrt(2 * cfg.acceleration * abs(d))), d)
        dv = max(-cfg.acceleration * h, min(cfg.acceleration * h, v_des - self._vel))
        self._vel += dv
        step = self._vel * h
        if abs(step) >= abs(d) or abs(d) < 1e-12:
            self._pos = self._target
            self._vel = 0.0
            self._moving = False
        else:
            self._pos += step

    @property
    def true_angle(self) -> float:
        """True angle of the platform (rad)."""
        return self._pos

    @property
    def encoder_angle(self) -> float:
        """Encoder reading (rad): true angle minus the current index error, quantised."""
        raw = self._pos - self._index_error
        res = self.config.encoder_resolution
        return round(raw / res) * res if res > 0 else raw

    @property
    def busy(self) -> bool:
        """True while moving, settling, or stalled with a pending move."""
        return self._moving or self._settle_left > 0


@dataclass(frozen=True)
class BaseTilt:
    """Rigid base under the turntable, tilted by roll (about x) and pitch (about y) of the
    platform frame at θ = 0 (rad)."""

    roll: float
    pitch: float

    def _matrix(self, theta: float) -> Array:
        cr, sr = math.cos(self.roll), math.sin(self.roll)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        ct, st = math.cos(theta), math.sin(theta)
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rz = np.array([[ct, -st, 0], [st, ct, 0], [0, 0, 1]])
        return np.asarray(ry @ rx @ rz)

    def platform_tilt(self, theta: float) -> tuple[float, float]:
        """Platform (roll, pitch) at turntable angle θ (ZYX Euler angles, rad)."""
        r = self._matrix(theta)
        return math.atan2(r[2, 1], r[2, 2]), -math.asin(max(-1.0, min(1.0, r[2, 0])))

    def axis_elevation(self, theta: float) -> float:
        """Elevation α of the sensitive axis at θ (rad) = −pitch."""
        return -self.platform_tilt(theta)[1]


@dataclass(frozen=True)
class FixSimulation:
    """Everything simulate_fix can be told beyond the required arguments."""

    inclinometer: InclinometerSimConfig | None = None
    turntable: TurntableSimConfig | None = None
    disturbances: tuple[Disturbance, ...] = field(default_factory=tuple)


DEFAULT_TURNTABLE = TurntableSimConfig(
    max_rate=math.radians(30),
    acceleration=math.radians(60),
    index_sigma=0.0,
    encoder_resolution=0.0,
    settle_time=1.0,
    min_angle=-4 * math.pi,
    max_angle=4 * math.pi,
)


def simulate_fix(
    scheme: str,
    *,
    truth_azimuth: float,
    latitude: float,
    gyro: GyroSimConfig,
    dwell_time: float,
    seed: int,
    base: BaseTilt | None = None,
    inclinometer: InclinometerSimConfig | None = None,
    turntable: TurntableSimConfig | None = None,
    disturbances: Sequence[Disturbance] = (),
    resolve_quadrant: bool = True,
    positions: int = 4,
    errors: ErrorModel | None = None,
    inclinometer_decimation: int = 10,
) -> list[Dwell]:
    """Run a scheme's plan through the sample-level simulators and the DwellAccumulator.

    Args:
        scheme: one of SCHEMES (adaptive solves its coarse stage with estimators.solve).
        truth_azimuth: true γ0 (rad).
        latitude: true latitude (rad); also used for the adaptive coarse solve.
        gyro: gyro grade.
        dwell_time: dwell per main position (s), see schemes.plan.
        seed: the whole run is deterministic from it.
        base: rigid base tilt (None = level).
        inclinometer: tilt sensor (None = no tilt data: dwells carry roll = pitch = 0).
        turntable: turntable (None = DEFAULT_TURNTABLE, exact encoder).
        disturbances: bumps on the gyro (times on the gyro clock, first sample t = 0).
        resolve_quadrant: for the two-position schemes.
        positions: for multi_position.
        errors: error model for the adaptive coarse solve (default: from the gyro config).
        inclinometer_decimation: gyro samples per inclinometer sample.

    Returns:
        The dwells, in the order visited.
    """
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, 2**63 - 1, size=3)
    g = GyroSimulator(gyro, truth_azimuth, latitude, int(seeds[0]), disturbances=disturbances)
    incl = InclinometerSimulator(inclinometer, int(seeds[1])) if inclinometer else None
    table = TurntableSimulator(turntable or DEFAULT_TURNTABLE, int(seeds[2]))
    tilt = base or BaseTilt(0.0, 0.0)
    dwells: list[Dwell] = []

    def visit(positions_: list[PlannedPosition]) -> None:
        for p in positions_:
            table.command(p.angle)
            while table.busy:
                th = table.update(g.dt)
                g.step(th, tilt.axis_elevation(th))
            th = table.true_angle
            n = max(2, round(p.dwell * gyro.rate_hz))
            acc = DwellAccumulator(table.encoder_angle, role=p.role)
            t = g.time + np.arange(n) * g.dt
            acc.add_many(t, g.run(np.full(n, th), np.full(n, tilt.axis_elevation(th))))
            if incl is not None:
                roll, pitch = tilt.platform_tilt(th)
                rr, pp = incl.run(max(2, n // inclinometer_decimation), roll, pitch)
                for r_, p_ in zip(rr.tolist(), pp.tolist(), strict=True):
                    acc.add_tilt(r_, p_)
            dwells.append(acc.finish())

    visit(plan(scheme, dwell_time, resolve_quadrant=resolve_quadrant, positions=positions))
    if scheme == "adaptive":
        from nfs_ros.core.estimators import solve  # the estimator layer sits beside this one

        em = errors or ErrorModel(
            0.0, gyro.arw, gyro.bias_instability, 0.0, 0.0, 0.0, gyro.rate_random_walk
        )
        coarse = solve("four_position", dwells, latitude=latitude, errors=em)
        visit(plan_adaptive_fine(coarse, dwell_time))
    return dwells
