"""The one physics world: a gyro and an inclinometer on a turntable on a tilted vehicle.

Everything derives from rotation matrices (frames.py), never from the estimator's measurement
model. With ψ = π/2 − γ0 (ENU yaw of the vehicle axis, γ0 the true heading: azimuth of the
horizontal projection of the base x axis, its ZYX yaw) and the base's ZYX roll r and pitch p:

    R_WB = Rz(ψ)·Ry(p)·Rx(r)                   base (vehicle) in the world (ENU)
    R_WP = R_WB·Rz(θ)·Rx(ε)                    platform: turntable angle θ about the base normal
                                               (CCW from above), ringing ε about the platform x
    axis = R_WP·m,  m = (cos e·cos a, cos e·sin a, sin e)   the sensitive axis, misaligned by
                                               a (azimuth) and e (elevation) in the platform
    ω_sensed = (1 + s)·[axis·Ω_W + m·(Rx(−ε)·θ̇·e_z) + m_x·ε̇] + bias(t) + noise (noise.py)
    inclinometer: roll, pitch of R_WP·R_PI from the up vector in its frame, + bias, scale, noise

Ω_W = Ω·(0, cos φ, sin φ) in ENU. ``FixRun`` runs a schedule of turntable positions for many
runs at once (arrays (R, n)), cuts the dwells with core.accumulator.DwellAccumulator exactly as
the segmenter does, and can record the raw streams for synthetic bags. The pty devices
(world.py) use the same ``Rig``, ``GyroOutput`` and ``Inclinometer``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.core.accumulator import DwellAccumulator
from nfs_ros.core.schemes import PlannedPosition, plan
from nfs_ros.core.types import JOINT_AT_REST, JOINT_IN_MOTION, Dwell
from nfs_ros.errors import ConfigError
from nfs_ros.sim import frames
from nfs_ros.sim.noise import GyroNoise, GyroSimConfig
from nfs_ros.sim.stage import (
    DEFAULT_TURNTABLE,
    TurntableSimConfig,
    check_target,
    encoder_reading,
    index_error_during,
    move_state,
    move_time,
    rocking,
)

Array = NDArray[np.float64]

__all__ = [
    "DEFAULT_TURNTABLE",
    "BaseTilt",
    "Disturbance",
    "FixRun",
    "GyroOutput",
    "GyroSimConfig",
    "Inclinometer",
    "InclinometerSimConfig",
    "Recording",
    "Rig",
    "TurntableSimConfig",
    "simulate_fix",
    "simulate_static_gyro",
]


@dataclass(frozen=True)
class BaseTilt:
    """The base (vehicle) attitude under the turntable: ZYX roll and pitch, rad (arrays allowed,
    one value per run)."""

    roll: ArrayLike
    pitch: ArrayLike

    @classmethod
    def from_tilt(cls, magnitude: ArrayLike, direction: ArrayLike) -> BaseTilt:
        """The base whose normal leans by ``magnitude`` toward ``direction`` (rad, counter-
        clockwise from the base x axis, in the base's heading frame)."""
        mag, dirn = np.asarray(magnitude, dtype=float), np.asarray(direction, dtype=float)
        nx, ny, nz = np.sin(mag) * np.cos(dirn), np.sin(mag) * np.sin(dirn), np.cos(mag)
        # Ry(p)·Rx(r)·e_z = (cos r·sin p, −sin r, cos r·cos p)
        roll, pitch = np.arcsin(-ny), np.arctan2(nx, nz)
        return cls(roll if roll.ndim else float(roll), pitch if pitch.ndim else float(pitch))

    def platform_tilt(self, theta: ArrayLike) -> tuple[Array, Array]:
        """True ZYX roll and pitch of the platform at turntable angle θ (rad)."""
        return Rig(0.0, 0.0, self).platform_roll_pitch(theta)

    def axis_elevation(self, theta: ArrayLike) -> Array:
        """Elevation of the platform x axis at θ (rad, positive up)."""
        return np.asarray(-self.platform_tilt(theta)[1])


LEVEL = BaseTilt(0.0, 0.0)


@dataclass(frozen=True)
class InclinometerSimConfig:
    """Inclinometer errors: white noise (rad per sample), biases (rad), sample rate (Hz), scale
    factor error (fraction) and its mounting rotation on the platform (ZYX, rad)."""

    noise: float
    bias_roll: float
    bias_pitch: float
    rate_hz: float
    scale: float = 0.0
    mount: tuple[float, float, float] = (0.0, 0.0, 0.0)  # yaw, pitch, roll


@dataclass(frozen=True)
class Disturbance:
    """A bump: extra rotation rate (rad/s) about the sensitive axis during
    [t_start, t_start + duration) s of the run's clock."""

    t_start: float
    duration: float
    rate: float


def _col(x: ArrayLike) -> Array:
    """Per-run parameters as a column (R, 1), scalars as they are."""
    a = np.asarray(x, dtype=float)
    return a[:, None] if a.ndim == 1 else a


@dataclass(frozen=True)
class Rig:
    """The true geometry: heading γ0 (rad), latitude φ (rad), base tilt, sensitive-axis
    misalignment (azimuth a, elevation e in the platform, rad). Per-run arrays allowed."""

    heading: ArrayLike
    latitude: ArrayLike
    base: BaseTilt = LEVEL
    axis_misalignment: tuple[ArrayLike, ArrayLike] = (0.0, 0.0)

    def _axis(self) -> frames.Vec:
        a, e = (_col(v) for v in self.axis_misalignment)
        return frames.vec(np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e))

    def axis_world(self, theta: ArrayLike, eps: ArrayLike = 0.0) -> frames.Vec:
        """The sensitive axis in ENU at turntable angle θ and ringing ε."""
        v = frames.rot_z(frames.rot_x(self._axis(), eps), theta)
        v = frames.rot_x(v, _col(self.base.roll))
        v = frames.rot_y(v, _col(self.base.pitch))
        return frames.rot_z(v, frames.enu_yaw(_col(self.heading)))

    def vehicle_azimuth(self, boresight: ArrayLike) -> Array:
        """Azimuth of a vehicle axis mounted ``boresight`` (rad, clockwise seen from above)
        from the base x axis, turned about the base normal: the truth of a fix's heading."""
        v = frames.rot_z(frames.vec(1.0, 0.0, 0.0), -np.asarray(boresight, dtype=float))
        v = frames.rot_y(frames.rot_x(v, _col(self.base.roll)), _col(self.base.pitch))
        return frames.azimuth_of(frames.rot_z(v, frames.enu_yaw(_col(self.heading))))

    def earth_rate(self, theta: ArrayLike, eps: ArrayLike = 0.0) -> Array:
        """Earth rate along the sensitive axis, rad/s."""
        return frames.dot(self.axis_world(theta, eps), frames.earth_rate_enu(_col(self.latitude)))

    def sensed_rate(
        self,
        theta: ArrayLike,
        theta_dot: ArrayLike = 0.0,
        eps: ArrayLike = 0.0,
        eps_dot: ArrayLike = 0.0,
    ) -> Array:
        """True inertial rate about the sensitive axis (rad/s): Earth + table + ringing."""
        m = self._axis()
        # platform rate relative to the world, in the platform: Rx(−ε)·θ̇·e_z + ε̇·e_x
        table = np.asarray(theta_dot) * (m[1] * np.sin(eps) + m[2] * np.cos(eps))
        return np.asarray(self.earth_rate(theta, eps) + table + m[0] * np.asarray(eps_dot))

    def up_in_platform(self, theta: ArrayLike, eps: ArrayLike = 0.0) -> frames.Vec:
        """World up in the platform frame: R_WPᵀ·e_z (the heading drops out)."""
        v = frames.rot_y(frames.vec(0.0, 0.0, 1.0), -_col(self.base.pitch))
        v = frames.rot_x(v, -_col(self.base.roll))
        return frames.rot_x(frames.rot_z(v, -np.asarray(theta)), -np.asarray(eps))

    def platform_roll_pitch(self, theta: ArrayLike, eps: ArrayLike = 0.0) -> tuple[Array, Array]:
        """True ZYX roll and pitch of the platform (rad)."""
        return frames.roll_pitch_from_up(self.up_in_platform(theta, eps))


class GyroOutput:
    """The gyro's output stage for R runs: (1 + s)·true rate + bias + noise, then quantised."""

    def __init__(
        self,
        config: GyroSimConfig,
        rng: np.random.Generator,
        *,
        runs: int = 1,
        bias: ArrayLike | None = None,
        drift: ArrayLike | None = None,
        scale_factor_error: ArrayLike | None = None,
    ) -> None:
        """Per-run bias, drift and scale factor override the config's."""
        self.config = config
        self.noise = GyroNoise(config, rng, runs=runs, bias=bias, drift=drift)
        s = config.scale_factor_error if scale_factor_error is None else scale_factor_error
        self._scale = 1.0 + _col(np.broadcast_to(np.asarray(s, dtype=float), (runs,)))
        self._residual = np.zeros((runs, 1))

    @property
    def dt(self) -> float:
        """Sample period, s."""
        return self.noise.dt

    @property
    def time(self) -> float:
        """Time of the next sample, s."""
        return self.noise.time

    def run(self, true_rate: ArrayLike) -> Array:
        """Output samples for the true rates of the next n samples ((R, n) or (n,)), (R, n)."""
        r = np.atleast_2d(np.asarray(true_rate, dtype=float))
        n = r.shape[-1]
        out = self._scale * r + self.noise.run(n)
        q = self.config.quantization
        if q > 0.0:
            step = q * self.dt
            angle = self._residual + np.cumsum(out * self.dt, axis=1)
            counts = np.round(angle / step)
            out = np.diff(counts, axis=1, prepend=0.0) * q
            self._residual = angle[:, -1:] - counts[:, -1:] * step
        return np.asarray(out)


class Inclinometer:
    """Roll/pitch sensor on the platform for R runs: the ZYX angles of its own frame."""

    def __init__(self, config: InclinometerSimConfig, rng: np.random.Generator) -> None:
        """Errors from ``config``, noise from ``rng``."""
        self.config = config
        self._rng = rng

    def read(self, up_in_platform: frames.Vec) -> tuple[Array, Array]:
        """Roll and pitch readings (rad) for world-up vectors in the platform frame."""
        cfg = self.config
        yaw, pitch, roll = cfg.mount
        up = frames.rot_z(frames.rot_y(frames.rot_x(up_in_platform, -roll), -pitch), -yaw)
        r, p = frames.roll_pitch_from_up(up)
        noise = self._rng.standard_normal((2, *r.shape)) * cfg.noise
        k = 1.0 + cfg.scale
        return k * r + cfg.bias_roll + noise[0], k * p + cfg.bias_pitch + noise[1]


@dataclass
class Recording:
    """Raw streams of one run (s, rad, rad/s), as the drivers would publish them."""

    gyro_t: list[Array] = field(default_factory=list)
    rate: list[Array] = field(default_factory=list)
    joint_t: list[Array] = field(default_factory=list)
    angle: list[Array] = field(default_factory=list)
    #: per joint state, the controller's BUSY/IDLE as the turntable publishes it
    #: (core.types.joint_motion: in motion from the move's start to settle_time after arrival)
    motion: list[NDArray[np.int8]] = field(default_factory=list)
    tilt_t: list[Array] = field(default_factory=list)
    roll: list[Array] = field(default_factory=list)
    pitch: list[Array] = field(default_factory=list)

    def arrays(self) -> dict[str, Array]:
        """Each stream as one array."""
        return {
            k: np.concatenate(v) if v else np.zeros(0) for k, v in self.__dict__.items()
        }


class FixRun:
    """R simulated runs of one schedule, advancing together on one sample clock.

    Each ``visit`` moves every run's turntable to its target, waits ``settle`` s after arrival,
    dwells, and returns the dwells. A visit's slot is as long as its slowest run; a faster run
    simply stands idle at the end of its slot.
    """

    def __init__(
        self,
        rig: Rig,
        gyro: GyroSimConfig,
        seed: int | np.random.Generator,
        *,
        runs: int = 1,
        inclinometer: InclinometerSimConfig | None = None,
        turntable: TurntableSimConfig | None = None,
        gyro_bias: ArrayLike | None = None,
        gyro_drift: ArrayLike | None = None,
        scale_factor_error: ArrayLike | None = None,
        disturbances: Sequence[Disturbance] = (),
        floors: tuple[float, float] = (0.0, 0.0),
        record: bool = False,
        joint_hz: float = 20.0,
        zero_offset: ArrayLike | None = None,
        tilt_bias: tuple[ArrayLike, ArrayLike] = (0.0, 0.0),
        tilt_scale: ArrayLike = 0.0,
        tilt_repeatability: float = 0.0,
        tilt_mount_yaw: ArrayLike = 0.0,
    ) -> None:
        """Create the runs at rest at encoder 0, t = 0.

        Args:
            rig: the truth (per-run arrays allowed).
            gyro: gyro grade and rate.
            seed: seed or generator; everything is deterministic from it.
            runs: R.
            inclinometer: None = no tilt samples (dwells carry roll = pitch = 0).
            turntable: stage (DEFAULT_TURNTABLE when None).
            gyro_bias: per-run constant bias (default the grade's).
            gyro_drift: per-run linear drift, rad/s² (default the grade's).
            scale_factor_error: per-run scale factor error (default the grade's).
            disturbances: bumps (same for every run).
            floors: (arw, bias instability) handed to DwellAccumulator.finish, as the segmenter.
            record: keep the raw streams (runs must be 1).
            joint_hz: joint-state rate of the recording while standing.
            zero_offset: per-run true angle of the encoder zero (default the turntable's).
            tilt_bias: per-run inclinometer (roll, pitch) bias added to the config's, rad.
            tilt_scale: per-run inclinometer scale error added to the config's.
            tilt_repeatability: 1σ of a fresh inclinometer offset per stop and axis, rad (kept
                by ``stay``: the same stop).
            tilt_mount_yaw: per-run rotation of the inclinometer's axes about the platform
                normal against the sensitive axis, rad (added to the config's mount).
        """
        if record and runs != 1:
            raise ConfigError("FixRun: record needs runs == 1")
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self.rig, self.runs, self.floors = rig, runs, floors
        self.table = turntable or DEFAULT_TURNTABLE
        self.gyro = GyroOutput(
            gyro, rng, runs=runs, bias=gyro_bias, drift=gyro_drift,
            scale_factor_error=scale_factor_error,
        )
        self._rng = rng
        self.inclinometer = Inclinometer(inclinometer, rng) if inclinometer else None
        f = gyro.rate_hz
        self._tilt_div = max(1, round(f / inclinometer.rate_hz)) if inclinometer else 0
        self._joint_div = max(1, round(f / joint_hz))
        self.disturbances = tuple(disturbances)
        zero = self.table.zero_offset if zero_offset is None else zero_offset
        self.zero = np.broadcast_to(np.asarray(zero, dtype=float), (runs,))
        self.theta = self.zero.copy()  # true angle now
        self.index_error = np.zeros(runs)
        self._tilt_bias = tuple(_col(np.broadcast_to(np.asarray(b, float), (runs,)))
                                for b in tilt_bias)
        self._tilt_scale = _col(np.broadcast_to(np.asarray(tilt_scale, float), (runs,)))
        self._repeatability = tilt_repeatability
        self._tilt_offset: Array | None = None  # the stop's: kept while it is extended
        self._mount_yaw = _col(np.broadcast_to(np.asarray(tilt_mount_yaw, float), (runs,)))
        self.recording = Recording() if record else None
        self._busy_until = -np.inf  # the recorded controller answers BUSY until then (s)

    @property
    def samples(self) -> int:
        """Samples generated so far."""
        return self.gyro.noise.samples

    def visit(
        self,
        angles: ArrayLike,
        dwells: Sequence[float],
        roles: Sequence[str] = (),
        *,
        settle: float | None = None,
    ) -> list[list[Dwell]]:
        """Visit encoder angles in turn ((k,) for all runs or (R, k)); dwell s at each.

        Returns:
            Per run, the k dwells of this visit.
        """
        targets = np.broadcast_to(np.asarray(angles, dtype=float), (self.runs, len(dwells)))
        settle = self.table.settle_time if settle is None else settle
        out: list[list[Dwell]] = [[] for _ in range(self.runs)]
        for j, dwell in enumerate(dwells):
            role = roles[j] if j < len(roles) else ""
            for r, d in enumerate(self._slot(targets[:, j], float(dwell), role, settle)):
                out[r].append(d)
        return out

    def visit_plan(self, positions: Sequence[PlannedPosition], **kw: float) -> list[list[Dwell]]:
        """visit() of a schemes.plan schedule."""
        return self.visit(
            [p.angle for p in positions], [p.dwell for p in positions],
            [p.role for p in positions], **kw,
        )

    def stay(self, dwell: float, role: str = "") -> list[Dwell]:
        """Go on dwelling where every run stands (no move: the same index error, no ringing,
        no settling), as a dwell extended in place; per run, the dwell of this stretch."""
        return self._slot(np.zeros(self.runs), float(dwell), role, 0.0, stay=True)

    def _slot(
        self, target: Array, dwell: float, role: str, settle: float, *, stay: bool = False
    ) -> list[Dwell]:
        cfg, f, dt = self.table, self.gyro.config.rate_hz, self.gyro.dt
        for t in target:
            check_target(float(t), cfg)
        if stay:
            index_error, distance = self.index_error, np.zeros(self.runs)
        else:
            index_error = self._rng.standard_normal(self.runs) * cfg.index_sigma
            distance = target + self.zero + index_error - self.theta
        arrive = move_time(distance, cfg.max_rate, cfg.acceleration)
        m = max(2, round(dwell * f))
        first = np.ceil((arrive + settle) * f - 1e-9).astype(np.int64)  # first dwell sample
        n = int(first.max()) + m + 1
        k0 = self.samples
        tau = np.arange(n) * dt
        pos, vel = move_state(tau[None, :], distance[:, None], cfg.max_rate, cfg.acceleration)
        theta = self.theta[:, None] + pos
        eps, eps_dot = np.zeros((self.runs, n)), np.zeros((self.runs, n))
        if cfg.ringing_amplitude > 0.0:  # only where it rings: from arrival for 50 decay times
            lo = int(np.searchsorted(tau, arrive.min()))
            hi = int(np.searchsorted(tau, arrive.max() + 50.0 * cfg.ringing_decay)) + 1
            e, ed = rocking(tau[None, lo:hi] - arrive[:, None], cfg)
            moved = (distance != 0.0)[:, None]
            eps[:, lo:hi], eps_dot[:, lo:hi] = e * moved, ed * moved
        true_rate = self.rig.sensed_rate(theta, vel, eps, eps_dot)
        t_abs = np.asarray((k0 + np.arange(n)) * dt, dtype=np.float64)
        for bump in self.disturbances:
            on = (t_abs >= bump.t_start) & (t_abs < bump.t_start + bump.duration)
            true_rate = true_rate + np.where(on, bump.rate, 0.0)
        rate = self.gyro.run(np.broadcast_to(true_rate, (self.runs, n)))
        # the encoder's error passes from the last stop's index error to this one's over the
        # move (no jump while the table still stands at the slot's start)
        moving_error = index_error_during(
            pos, distance[:, None], self.index_error[:, None], index_error[:, None]
        )
        encoder = encoder_reading(theta, self.zero[:, None] + moving_error, cfg)
        tilt_idx = (
            np.arange((-k0) % self._tilt_div, n, self._tilt_div) if self.inclinometer else None
        )
        roll = pitch = np.zeros((self.runs, 0))
        if self.inclinometer is not None and tilt_idx is not None:
            up = self.rig.up_in_platform(theta[:, tilt_idx], eps[:, tilt_idx])
            up = frames.rot_z(up, -self._mount_yaw)
            roll, pitch = self.inclinometer.read(up)
            offset = self._tilt_offset
            if not stay or offset is None:  # per stop; a stop extended in place keeps its own
                # (drawn afresh at every stretch, it stepped the tilt within one dwell: the
                # disturbance test saw changes beyond 0.02 deg and cut 43 s of one demand fix)
                offset = self._rng.standard_normal((2, self.runs, 1)) * self._repeatability
                self._tilt_offset = offset
            roll, pitch = (
                np.broadcast_to(x * (1.0 + self._tilt_scale) + b + o, (self.runs, tilt_idx.size))
                for x, b, o in zip((roll, pitch), self._tilt_bias, offset, strict=True)
            )
        if self.recording is not None:
            self._record(
                t_abs, rate[0], encoder[0], float(arrive[0]), bool(distance[0] != 0.0),
                tilt_idx, roll[0], pitch[0],
            )  # fmt: skip
        rows = np.arange(self.runs)[:, None]
        window = first[:, None] + np.arange(m)
        tilt_roll = tilt_pitch = None
        if tilt_idx is not None:
            # the inclinometer samples inside each run's window (the same count for every run)
            start = np.searchsorted(tilt_idx, first)
            count = int(np.min(np.searchsorted(tilt_idx, first + m) - start))
            pick = start[:, None] + np.arange(count)
            tilt_roll, tilt_pitch = roll[rows, pick], pitch[rows, pick]
        accumulators = DwellAccumulator.from_arrays(
            encoder[:, -1], t_abs[window], rate[rows, window], roll=tilt_roll, pitch=tilt_pitch,
            role=role,
        )
        # the ARW floor only: the drifting bias is the estimator's (counted once there)
        dwells = [acc.finish(self.floors[0]) for acc in accumulators]
        self.theta = theta[:, -1].copy()
        self.index_error = index_error
        return dwells

    def _record(
        self,
        t: Array,
        rate: Array,
        encoder: Array,
        arrive: float,
        moved: bool,
        tilt_idx: NDArray[np.int64] | None,
        roll: Array,
        pitch: Array,
    ) -> None:
        """Keep a slot's streams; ``arrive`` s into it the move (if ``moved``) ends."""
        rec = self.recording
        assert rec is not None
        k0 = round(t[0] / self.gyro.dt)
        i = np.arange(t.size)
        tau = i * self.gyro.dt
        # every tick while moving (the encoder changes), then the joint rate, and the last tick
        moving = tau <= arrive
        on_grid = (k0 + i) % self._joint_div == 0
        keep = moving | on_grid
        keep[-1] = True
        # the controller: BUSY from the move's start to settle_time after arrival (into the
        # next slots if they come sooner), IDLE otherwise; a move's first tick is the still state
        # polled with `move abs`, BUSY only if the last move was still settling then
        before = self._busy_until
        if moved:
            self._busy_until = float(t[0]) + arrive + self.table.settle_time
        busy = t < self._busy_until
        busy[0] = t[0] < before
        rec.gyro_t.append(t)
        rec.rate.append(rate)
        rec.joint_t.append(t[keep])
        rec.angle.append(encoder[keep])
        rec.motion.append(np.where(busy[keep], JOINT_IN_MOTION, JOINT_AT_REST).astype(np.int8))
        if tilt_idx is not None:
            rec.tilt_t.append(t[tilt_idx])
            rec.roll.append(roll)
            rec.pitch.append(pitch)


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
    fine_plan: Callable[[list[Dwell]], Sequence[PlannedPosition]] | None = None,
    axis_misalignment: tuple[float, float] = (0.0, 0.0),
    floors: tuple[float, float] = (0.0, 0.0),
) -> list[Dwell]:
    """One fix of a scheme's plan through the physics, as dwells.

    Args:
        scheme: one of SCHEMES.
        truth_azimuth: true heading γ0 (rad).
        latitude: true latitude (rad).
        gyro: gyro grade.
        dwell_time: dwell per main position (s), see schemes.plan.
        seed: the whole run is deterministic from it.
        base: base tilt (None = level).
        inclinometer: tilt sensor (None = no tilt data).
        turntable: stage (None = DEFAULT_TURNTABLE); its settle_time is the wait after arrival.
        disturbances: bumps (times on the run's clock, first sample t = 0).
        resolve_quadrant: for the two-position schemes.
        positions: for multi_position.
        fine_plan: adaptive only: the second stage from the coarse dwells (the orchestrator's
            estimators.coarse_azimuth + schemes.plan_adaptive_fine; sim/ does not estimate).
        axis_misalignment: (azimuth, elevation) of the sensitive axis in the platform, rad.
        floors: (arw, bias instability) floors of the dwell statistics.

    Returns:
        The dwells, in the order visited.

    Raises:
        ConfigError: adaptive without fine_plan, bad plan.
    """
    if scheme == "adaptive" and fine_plan is None:
        raise ConfigError("simulate_fix: the adaptive scheme needs fine_plan")
    run = FixRun(
        Rig(truth_azimuth, latitude, base or LEVEL, axis_misalignment),
        gyro, seed, inclinometer=inclinometer, turntable=turntable,
        disturbances=disturbances, floors=floors,
    )
    first = plan(scheme, dwell_time, resolve_quadrant=resolve_quadrant, positions=positions)
    dwells = run.visit_plan(first)[0]
    if fine_plan is not None and scheme == "adaptive":
        dwells += run.visit_plan(list(fine_plan(dwells)))[0]
    return dwells


def simulate_static_gyro(
    n: int, config: GyroSimConfig, seed: int, *, rate: float = 0.0
) -> Array:
    """A static record of n samples: ``rate`` (rad/s, no Earth rate) through the output stage:
    scale, bias, every noise term of ``config`` and quantisation. For Allan tests."""
    if n < 1:
        raise ConfigError("n must be >= 1")
    out = GyroOutput(config, np.random.default_rng(seed))
    return out.run(np.full(n, float(rate)))[0]


def tilt_magnitude(roll: ArrayLike, pitch: ArrayLike) -> Array:
    """Angle between the platform normal and the vertical for ZYX roll and pitch (rad)."""
    return np.asarray(np.arccos(np.cos(np.asarray(roll)) * np.cos(np.asarray(pitch))))
