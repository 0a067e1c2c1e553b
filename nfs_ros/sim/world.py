"""The simulated world the three devices share: truth, base tilt and the turntable's physics.

The gyro, inclinometer and turntable simulators run in their own threads; they all ask this object
for the current turntable angle and platform tilt, so the gyro sees the Earth rate at the angle the
turntable is really at. The physics is nfs_ros.sim.physics (the rig's rotation matrices) and
nfs_ros.sim.stage (the turntable's moves and ringing). No rclpy here.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from nfs_ros.core.units import deg_per_h_to_rad_per_s, deg_per_sqrt_h_to_rad_per_sqrt_s
from nfs_ros.errors import ConfigError
from nfs_ros.sim import frames
from nfs_ros.sim.physics import (
    BaseTilt,
    GyroSimConfig,
    InclinometerSimConfig,
    Rig,
    TurntableSimConfig,
)
from nfs_ros.sim.stage import TurntableStage, rocking

#: Gyro grades: (ARW °/√h, bias °/h, bias instability °/h, scale-factor error ppm).
#: dsp1760: KVH DSP-1760 datasheet class (ARW ≤ 0.012 °/√h, bias instability ≤ 0.05 °/h).
GYRO_GRADES: dict[str, tuple[float, float, float, float]] = {
    "dsp1760": (0.012, 0.5, 0.05, 50.0),
    "navigation": (0.002, 0.05, 0.005, 10.0),
    "tactical": (0.1, 5.0, 1.0, 300.0),
    "ideal": (0.0, 0.0, 0.0, 0.0),
}


@dataclass(frozen=True, slots=True)
class SimParams:
    """Everything the simulated devices need (units in the names, as in config/sim.yaml).

    The ROS parameter of each field is ``sim.<field with '__' read as '.'>``; see
    :meth:`from_parameters`.
    """

    azimuth_deg: float = 30.0
    latitude_deg: float = 45.0
    seed: int = 1
    base_roll_deg: float = 0.0
    base_pitch_deg: float = 0.0
    gyro__grade: str = "dsp1760"
    gyro__arw_deg_per_sqrt_h: float = math.nan  # nan: from the grade
    gyro__bias_deg_per_h: float = math.nan
    gyro__bias_instability_deg_per_h: float = math.nan
    gyro__scale_factor_error_ppm: float = math.nan
    inclinometer__noise_deg: float = 0.002
    inclinometer__bias_roll_deg: float = 0.0
    inclinometer__bias_pitch_deg: float = 0.0
    turntable__max_rate_deg_per_s: float = 90.0
    turntable__acceleration_deg_per_s2: float = 180.0
    turntable__index_sigma_deg: float = 0.005
    turntable__encoder_resolution_deg: float = 0.0002
    turntable__settle_time: float = 0.2
    turntable__min_angle_deg: float = -360.0
    turntable__max_angle_deg: float = 360.0
    turntable__ringing_amplitude_deg: float = 0.0003
    turntable__ringing_frequency_hz: float = 8.0
    turntable__ringing_decay: float = 0.2

    def __post_init__(self) -> None:
        if self.gyro__grade not in GYRO_GRADES:
            raise ConfigError(
                f"sim.gyro.grade {self.gyro__grade!r} not one of {list(GYRO_GRADES)}"
            )
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and math.isinf(value):
                raise ConfigError(f"sim.{f.name.replace('__', '.')} must be finite")
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise ConfigError(f"sim.latitude_deg {self.latitude_deg} outside [-90, 90]")

    @staticmethod
    def parameter_names() -> dict[str, str]:
        """ROS parameter name (``sim.gyro.grade``) -> field name."""
        return {"sim." + f.name.replace("__", "."): f.name for f in fields(SimParams)}

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any]) -> SimParams:
        """Build from flat ROS parameters (``{"sim.azimuth_deg": 30.0, ...}``); others ignored.

        Raises:
            ConfigError: a value has the wrong type or is out of range.
        """
        kwargs: dict[str, Any] = {}
        types = {f.name: f.type for f in fields(cls)}
        for name, field_name in cls.parameter_names().items():
            if name not in params:
                continue
            value = params[name]
            want = types[field_name]
            try:
                if want in ("float", float):
                    value = float(value)
                elif want in ("int", int):
                    value = int(value)
                else:
                    value = str(value)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"{name}: {value!r} is not a {want}") from exc
            kwargs[field_name] = value
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path: str | Path) -> SimParams:
        """Read the ``sim.*`` parameters of a ROS parameter file (any top-level node key).

        Raises:
            ConfigError: the file is missing or malformed.
        """
        return cls.from_parameters(sim_parameters(path))

    def gyro_config(self, rate_hz: float) -> GyroSimConfig:
        """The core gyro config at ``rate_hz`` (grade values unless given explicitly)."""
        arw, bias, bi, sf = GYRO_GRADES[self.gyro__grade]

        def pick(explicit: float, grade: float) -> float:
            return grade if math.isnan(explicit) else explicit

        return GyroSimConfig(
            arw=float(deg_per_sqrt_h_to_rad_per_sqrt_s(pick(self.gyro__arw_deg_per_sqrt_h, arw))),
            bias=float(deg_per_h_to_rad_per_s(pick(self.gyro__bias_deg_per_h, bias))),
            bias_instability=float(
                deg_per_h_to_rad_per_s(pick(self.gyro__bias_instability_deg_per_h, bi))
            ),
            rate_random_walk=0.0,
            scale_factor_error=pick(self.gyro__scale_factor_error_ppm, sf) * 1e-6,
            quantization=0.0,
            rate_hz=float(rate_hz),
        )

    def inclinometer_config(self, rate_hz: float) -> InclinometerSimConfig:
        """The core inclinometer config at ``rate_hz``."""
        return InclinometerSimConfig(
            noise=math.radians(self.inclinometer__noise_deg),
            bias_roll=math.radians(self.inclinometer__bias_roll_deg),
            bias_pitch=math.radians(self.inclinometer__bias_pitch_deg),
            rate_hz=float(rate_hz),
        )

    def turntable_config(self) -> TurntableSimConfig:
        """The core turntable config."""
        return TurntableSimConfig(
            max_rate=math.radians(self.turntable__max_rate_deg_per_s),
            acceleration=math.radians(self.turntable__acceleration_deg_per_s2),
            index_sigma=math.radians(self.turntable__index_sigma_deg),
            encoder_resolution=math.radians(self.turntable__encoder_resolution_deg),
            settle_time=self.turntable__settle_time,
            min_angle=math.radians(self.turntable__min_angle_deg),
            max_angle=math.radians(self.turntable__max_angle_deg),
            ringing_amplitude=math.radians(self.turntable__ringing_amplitude_deg),
            ringing_frequency=self.turntable__ringing_frequency_hz,
            ringing_decay=self.turntable__ringing_decay,
        )


def sim_parameters(path: str | Path) -> dict[str, Any]:
    """The flat parameters (``{"sim.azimuth_deg": 30.0, ...}``, others too) of a ROS parameter
    file, from every top-level node key; a later key of the same name wins.

    Raises:
        ConfigError: the file is missing or malformed.
    """
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read sim parameters from {path}: {exc}") from exc
    flat: dict[str, Any] = {}
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: not a ROS parameter file")
    for node in doc.values():
        if isinstance(node, dict) and isinstance(node.get("ros__parameters"), dict):
            _flatten(node["ros__parameters"], "", flat)
    return flat


def _flatten(tree: Mapping[str, Any], prefix: str, out: dict[str, Any]) -> None:
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            _flatten(value, name + ".", out)
        else:
            out[name] = value


@dataclass(frozen=True, slots=True)
class Bump:
    """A disturbance: extra rate (rad/s) seen by the gyro from t_start for duration s."""

    t_start: float
    duration: float
    rate: float


class SimWorld:
    """Truth and turntable physics, advanced in real (monotonic) time, thread-safe."""

    def __init__(self, params: SimParams) -> None:
        """Create the world at rest with the turntable at θ = 0."""
        self.params = params
        self.truth_azimuth = math.radians(params.azimuth_deg)
        self.latitude = math.radians(params.latitude_deg)
        self.base = BaseTilt(
            math.radians(params.base_roll_deg), math.radians(params.base_pitch_deg)
        )
        self._turntable = TurntableStage(
            params.turntable_config(), np.random.default_rng(params.seed + 3)
        )
        self._lock = threading.RLock()
        self._t = time.monotonic()
        self._bumps: list[Bump] = []

    @property
    def rig(self) -> Rig:
        """The true geometry (``base`` may be changed at run time, e.g. by fault tests)."""
        return Rig(self.truth_azimuth, self.latitude, self.base)

    def _advance(self) -> float:
        now = time.monotonic()
        if now > self._t:
            self._turntable.update(now - self._t)
            self._t = now
        return now

    def theta(self) -> float:
        """True turntable angle now (rad)."""
        with self._lock:
            self._advance()
            return self._turntable.true_angle

    def gyro_rate(self) -> float:
        """True inertial rate about the sensitive axis now, rad/s: Earth, table, ringing, bumps."""
        with self._lock:
            now = self._advance()
            table = self._turntable
            eps, eps_dot = rocking(table.since_arrival, table.config)
            rate = float(self.rig.sensed_rate(table.true_angle, table.rate, eps, eps_dot))
            rate += sum(b.rate for b in self._bumps if b.t_start <= now < b.t_start + b.duration)
            self._bumps = [b for b in self._bumps if now < b.t_start + b.duration]
        return rate

    def up_in_platform(self) -> frames.Vec:
        """World up in the platform frame now (what the inclinometer senses)."""
        with self._lock:
            self._advance()
            table = self._turntable
            eps, _ = rocking(table.since_arrival, table.config)
            return self.rig.up_in_platform(table.true_angle, eps)

    def platform_tilt(self) -> tuple[float, float]:
        """True platform (roll, pitch) now (rad)."""
        roll, pitch = frames.roll_pitch_from_up(self.up_in_platform())
        return float(roll), float(pitch)

    # ---- turntable, for the simulated controller ----

    def command_turntable(self, target: float) -> None:
        """Start a move to the absolute encoder angle ``target`` (rad).

        Raises:
            DeviceError: outside the limits or not finite.
        """
        with self._lock:
            self._advance()
            self._turntable.command(target)

    def stop_turntable(self) -> None:
        """Decelerate to a stop."""
        with self._lock:
            self._advance()
            self._turntable.stop()

    def turntable_state(self) -> tuple[float, bool]:
        """(encoder angle rad, busy)."""
        with self._lock:
            self._advance()
            return self._turntable.encoder_angle, self._turntable.busy

    @property
    def turntable_limits(self) -> tuple[float, float]:
        """(min, max) encoder angle the controller accepts, rad."""
        cfg = self._turntable.config
        return cfg.min_angle, cfg.max_angle

    # ---- fault injection ----

    def set_stalled(self, stalled: bool) -> None:
        """Stall the turntable (busy, not moving) or release it."""
        with self._lock:
            self._advance()
            self._turntable.stalled = stalled

    def bump(self, rate: float, duration: float) -> None:
        """A knock on the platform: ``rate`` rad/s more on the gyro for ``duration`` s from now."""
        with self._lock:
            self._bumps.append(Bump(time.monotonic(), duration, rate))
