"""Simulated static gyro records with known noise terms, for `./nfs bench allan` and test/allan.

Drawn from the physics world's gyro (nfs_ros.sim.physics: its noise generator, output stage and
quantiser; no noise is made here). Units SI: N rad/√s, B rad/s,
K rad/s/√s, Q rad (IEEE 952: σ² = 3Q²/τ² + N²/τ + 0.664²B² + K²τ/3).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from nfs_ros.sim.physics import GyroSimConfig, simulate_static_gyro

DEG = math.pi / 180.0
ARW = 0.02 * DEG / 60.0  # 0.02 °/√h: Allan 1.2 °/h at 1 s
BI = 0.57 * DEG / 3600.0  # 0.57 °/h: floor 0.38 °/h, meets the ARW line at 10 s
RRW = 4.0 * DEG / 3600.0 / 60.0  # 4 °/h/√h: meets the floor at 100 s, the ARW line at 31 s

# record type → (N, B, K, quantisation on: the angle step is 2 per-sample ARW angles, so the
# rounding error is white and Q = step/√12 holds)
RECORD_TYPES = {
    "arw+rrw": (ARW, 0.0, RRW, False),
    "arw+bi": (ARW, BI, 0.0, False),
    "arw+bi+rrw": (ARW, BI, RRW, False),
    "quantization+arw": (ARW, 0.0, 0.0, True),
}


def truth(kind: str, rate_hz: float) -> dict[str, float]:
    """The true fit terms of a record type at a sample rate (names as allan.FIT_TERMS)."""
    n, b, k, quantized = RECORD_TYPES[kind]
    step = 2.0 * n / math.sqrt(rate_hz) if quantized else 0.0
    return {
        "quantization": step / math.sqrt(12.0),
        "arw": n,
        "bias_instability": b,
        "rate_random_walk": k,
        "rate_ramp": 0.0,
    }


def record(kind: str, n_samples: int, rate_hz: float, seed: int) -> NDArray[np.float64]:
    """A static record (rad/s, bias 1.23e-3 rad/s) of one of ``RECORD_TYPES``."""
    n, b, k, quantized = RECORD_TYPES[kind]
    step = 2.0 * n / math.sqrt(rate_hz) if quantized else 0.0
    config = GyroSimConfig(
        arw=n,
        bias=1.234567e-3,
        bias_instability=b,
        rate_random_walk=k,
        scale_factor_error=0.0,
        quantization=step * rate_hz,  # the simulator's quantum is a rate: step = q·dt
        rate_hz=rate_hz,
        flicker_tau_min=2.0 / rate_hz,  # flicker down to the shortest τ analysed
        flicker_tau_max=2.0e5,
    )
    return simulate_static_gyro(n_samples, config, seed)
