"""The turntable stage: time-optimal trapezoidal moves, ringing after each stop, encoder errors.

Kinematics are closed-form (constant-acceleration pieces), so a whole schedule of many runs is
evaluated as arrays, and the real-time stage of the pty devices (``TurntableStage``) asks the same
functions where the table is now.

Encoder: θ_true = θ_encoder + zero_offset + index error, the index error drawn afresh (1σ
``index_sigma``) for each commanded stop; the encoder reading is quantised to
``encoder_resolution``. Over a move the index error passes from the old stop's to the new one's
in proportion to the move's progress (:func:`index_error_during`): the encoder reads the target
exactly at the stop, the true stop is off by the fresh error, and the reading never jumps while
the table stands (a jump at the command would tell a still table from a moving one, which a real
encoder cannot). Ringing: after the stage arrives the platform rocks about its own x axis
by ε(t) = A·e^(−t/τ)·sin(2π f t) (a stiff mount excited by the deceleration); the gyro senses ε̇,
the inclinometer the roll it adds, the encoder nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.errors import ConfigError, DeviceError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TurntableSimConfig:
    """Turntable (SI).

    Attributes:
        max_rate: rad/s.
        acceleration: rad/s².
        index_sigma: 1σ error of the true stop vs the encoder at each stop, rad.
        encoder_resolution: rad (0 = exact).
        settle_time: the controller reports busy this long after arrival, s.
        min_angle: commands below are refused, rad.
        max_angle: commands above are refused, rad.
        zero_offset: true angle at encoder zero, rad.
        ringing_amplitude: A of the rocking after a stop, rad (0 = off).
        ringing_frequency: f, Hz.
        ringing_decay: τ, s.
    """

    max_rate: float
    acceleration: float
    index_sigma: float = 0.0
    encoder_resolution: float = 0.0
    settle_time: float = 0.0
    min_angle: float = -4 * math.pi
    max_angle: float = 4 * math.pi
    zero_offset: float = 0.0
    ringing_amplitude: float = 0.0
    ringing_frequency: float = 8.0
    ringing_decay: float = 0.2

    def __post_init__(self) -> None:
        if not (self.max_rate > 0.0 and self.acceleration > 0.0):
            raise ConfigError("turntable max_rate and acceleration must be > 0")
        if not (self.ringing_decay > 0.0 and self.ringing_frequency >= 0.0):
            raise ConfigError("turntable ringing_decay must be > 0, frequency >= 0")
        for name in ("index_sigma", "encoder_resolution", "settle_time", "ringing_amplitude"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(f"turntable {name} must be >= 0")


DEFAULT_TURNTABLE = TurntableSimConfig(
    max_rate=math.radians(30), acceleration=math.radians(60), settle_time=1.0
)


def _peak(distance: Array, max_rate: float, acceleration: float) -> Array:
    return np.minimum(max_rate, np.sqrt(acceleration * np.abs(distance)))


def move_time(distance: ArrayLike, max_rate: float, acceleration: float) -> Array:
    """Duration (s) of a rest-to-rest move over ``distance`` rad (0 for no move)."""
    d = np.abs(np.asarray(distance, dtype=float))
    peak = _peak(d, max_rate, acceleration)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = d / np.maximum(peak, 1e-300) + peak / acceleration
    return np.asarray(np.where(d > 0.0, total, 0.0))


def move_state(
    tau: ArrayLike, distance: ArrayLike, max_rate: float, acceleration: float
) -> tuple[Array, Array]:
    """Displacement (rad) and velocity (rad/s) ``tau`` s into a rest-to-rest move.

    Accelerate at ``acceleration`` to v_p = min(max_rate, √(a·|d|)), cruise, decelerate; before
    the move (tau < 0) nothing has happened, after it the displacement is ``distance``.
    """
    d = np.asarray(distance, dtype=float)
    t = np.asarray(tau, dtype=float)
    a = acceleration
    sign, dist = np.sign(d), np.abs(d)
    peak = _peak(dist, max_rate, a)
    total = move_time(dist, max_rate, a)
    t_acc = peak / a
    tc = np.clip(t, 0.0, total)
    left = total - tc
    pos = np.where(
        tc < t_acc,
        0.5 * a * tc**2,
        np.where(left < t_acc, dist - 0.5 * a * left**2, 0.5 * a * t_acc**2 + peak * (tc - t_acc)),
    )
    vel = np.where(tc < t_acc, a * tc, np.where(left < t_acc, a * left, peak))
    vel = np.where((t > 0.0) & (t < total), vel, 0.0)
    return np.asarray(sign * pos), np.asarray(sign * vel)


def rocking(since_stop: ArrayLike, config: TurntableSimConfig) -> tuple[Array, Array]:
    """Ringing angle ε (rad) about the platform x axis and its rate ε̇ (rad/s), ``since_stop``
    s after arrival (0 before)."""
    t = np.asarray(since_stop, dtype=float)
    amp, w = config.ringing_amplitude, 2 * math.pi * config.ringing_frequency
    if amp == 0.0:
        return np.zeros_like(t), np.zeros_like(t)
    long_gone = 50.0 * config.ringing_decay  # e^-50: nothing left (and no inf·0 for "never")
    tt = np.clip(t, 0.0, long_gone)
    env = amp * np.exp(-tt / config.ringing_decay)
    on = (t >= 0.0) & (t < long_gone)
    eps = np.where(on, env * np.sin(w * tt), 0.0)
    eps_dot = np.where(on, env * (w * np.cos(w * tt) - np.sin(w * tt) / config.ringing_decay), 0.0)
    return np.asarray(eps), np.asarray(eps_dot)


def index_error_during(
    displacement: ArrayLike, distance: ArrayLike, before: ArrayLike, after: ArrayLike
) -> Array:
    """The index error (rad) ``displacement`` rad into a move over ``distance`` rad, the error
    ``before`` at its start and ``after`` at its stop: in proportion to the progress (``after``
    for no move)."""
    d = np.asarray(distance, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        progress = np.where(d != 0.0, np.asarray(displacement, dtype=float) / d, 1.0)
    b, a = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    blend = b + (a - b) * np.clip(progress, 0.0, 1.0)
    return np.asarray(np.where(progress >= 1.0, a, blend))  # exactly the stop's at the stop


def encoder_reading(
    true_angle: ArrayLike, offset: ArrayLike, config: TurntableSimConfig
) -> Array:
    """What the encoder reads at a true angle, given the true angle of the encoder's zero at
    the current stop (zero offset + the stop's index error)."""
    raw = np.asarray(true_angle, dtype=float) - np.asarray(offset)
    res = config.encoder_resolution
    return np.asarray(np.round(raw / res) * res if res > 0 else raw)


def check_target(target: float, config: TurntableSimConfig) -> None:
    """Refuse a command the controller would refuse.

    Raises:
        DeviceError: not finite or outside [min_angle, max_angle].
    """
    if not math.isfinite(target) or not (config.min_angle <= target <= config.max_angle):
        raise DeviceError(
            f"target {target!r} rad outside [{config.min_angle}, {config.max_angle}]"
        )


class TurntableStage:
    """The stage in real time for the pty devices: advanced by ``update(dt)``, thread-unsafe
    (the SimWorld holds the lock)."""

    def __init__(self, config: TurntableSimConfig, rng: np.random.Generator) -> None:
        """At rest at encoder 0."""
        self.config = config
        self._rng = rng
        self._index_error = 0.0  # of the current (or last) stop
        self._index_before = 0.0  # where the current move began
        self._start = config.zero_offset  # true angle where the current move began
        self._distance = 0.0
        self._elapsed = math.inf  # s into the current move (inf: long arrived)
        self._decel: tuple[float, float] | None = None  # stop(): (start angle, velocity)
        self.stalled = False

    def _state(self) -> tuple[float, float]:
        cfg = self.config
        if self._decel is not None:
            p0, v0 = self._decel
            t = min(self._elapsed, abs(v0) / cfg.acceleration)
            return p0 + v0 * t - 0.5 * math.copysign(cfg.acceleration, v0) * t * t, (
                v0 - math.copysign(cfg.acceleration, v0) * t
            )
        pos, vel = move_state(self._elapsed, self._distance, cfg.max_rate, cfg.acceleration)
        return self._start + float(pos), float(vel)

    def _duration(self) -> float:
        cfg = self.config
        if self._decel is not None:
            return abs(self._decel[1]) / cfg.acceleration
        return float(move_time(self._distance, cfg.max_rate, cfg.acceleration))

    def _index_now(self) -> float:
        """The index error now: from the move's start to its stop in proportion to progress
        (frozen by a stop())."""
        if self._decel is not None:
            return self._index_error
        pos, _ = move_state(self._elapsed, self._distance, self.config.max_rate,
                            self.config.acceleration)  # fmt: skip
        return float(
            index_error_during(pos, self._distance, self._index_before, self._index_error)
        )

    def command(self, target: float) -> None:
        """Move to an absolute encoder angle (rad); the true stop is off by a fresh index error,
        which the encoder's error reaches over the move (no jump at the command).

        Raises:
            DeviceError: outside the limits or not finite.
        """
        check_target(target, self.config)
        start, _ = self._state()
        self._index_before = self._index_now()
        self._index_error = float(self._rng.standard_normal()) * self.config.index_sigma
        self._start = start
        self._distance = target + self.config.zero_offset + self._index_error - start
        self._decel = None
        self._elapsed = 0.0

    def stop(self) -> None:
        """Decelerate at full acceleration to a stop where the table is."""
        pos, vel = self._state()
        if vel != 0.0:
            self._index_error = self._index_before = self._index_now()  # where it stops
            self._decel, self._elapsed = (pos, vel), 0.0

    def update(self, dt: float) -> None:
        """Advance by dt seconds (a stalled stage does not advance its move)."""
        if dt < 0:
            raise ValueError("dt must be >= 0")
        if not self.stalled:
            self._elapsed += dt

    @property
    def true_angle(self) -> float:
        """True platform angle, rad."""
        return self._state()[0]

    @property
    def rate(self) -> float:
        """True platform rate about the turntable axis, rad/s."""
        return self._state()[1]

    @property
    def since_arrival(self) -> float:
        """s since the current move ended (negative while moving)."""
        return self._elapsed - self._duration()

    @property
    def encoder_angle(self) -> float:
        """Encoder reading, rad."""
        offset = self.config.zero_offset + self._index_now()
        return float(encoder_reading(self.true_angle, offset, self.config))

    @property
    def busy(self) -> bool:
        """True while moving, settling, or stalled with a move pending."""
        return self.since_arrival < self.config.settle_time
