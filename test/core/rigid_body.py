"""Noise-free dwells from rigid-body rotations (scipy's Rotation, not the estimator's algebra).

World ENU, base attitude from_euler('ZYX', [π/2 − γ0, pitch0, roll0]), the turntable a rotation
about the base z axis, the gyro axis the platform x axis, the inclinometer the platform's own
ZYX roll and pitch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from nfs_ros.core.types import Dwell

OMEGA = 7.2921150e-5


def rigid_dwells(
    gamma0: float,
    latitude: float,
    angles: Sequence[float],
    *,
    base_roll: float = 0.0,
    base_pitch: float = 0.0,
    bias: float = 2e-5,
    dwell: float = 60.0,
    gap: float = 10.0,
    rate_variance: float = 1e-16,
    inclinometer_bias: tuple[float, float] = (0.0, 0.0),
    scale_error: float = 0.0,
    true_offsets: Sequence[float] | None = None,
    roles: Sequence[str] | None = None,
) -> list[Dwell]:
    """Dwells at encoder ``angles``; the table really stands at angle + true_offsets[i]."""
    base = Rotation.from_euler("ZYX", [math.pi / 2 - gamma0, base_pitch, base_roll])
    earth = OMEGA * np.array([0.0, math.cos(latitude), math.sin(latitude)])
    out = []
    for i, theta in enumerate(angles):
        true = theta + (true_offsets[i] if true_offsets is not None else 0.0)
        platform = base * Rotation.from_euler("z", true)
        axis = platform.apply([1.0, 0.0, 0.0])
        _, pitch, roll = platform.as_euler("ZYX")
        t0 = i * (dwell + gap)
        out.append(
            Dwell(
                angle=theta,
                mean_rate=float((1.0 + scale_error) * earth @ axis) + bias,
                mean_rate_variance=rate_variance,
                duration=dwell,
                t_start=t0,
                t_end=t0 + dwell,
                sample_count=int(dwell * 20),
                roll=float(roll) + inclinometer_bias[0],
                pitch=float(pitch) + inclinometer_bias[1],
                role=roles[i] if roles is not None else "",
            )
        )
    return out
