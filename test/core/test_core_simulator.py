"""Simulator, accumulator, model: stream semantics, noise statistics, devices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nfs_ros.core.accumulator import DwellAccumulator
from nfs_ros.core.model import FLICKER_ALLAN_FACTOR, axis_elevation, bias_mean_covariance
from nfs_ros.core.simulator import (
    BaseTilt,
    Disturbance,
    GyroSimConfig,
    GyroSimulator,
    TurntableSimConfig,
    TurntableSimulator,
    simulate_static_gyro,
)
from nfs_ros.core.units import deg_per_h_to_rad_per_s, deg_per_sqrt_h_to_rad_per_sqrt_s
from nfs_ros.errors import DeviceError

CFG = GyroSimConfig(arw=deg_per_sqrt_h_to_rad_per_sqrt_s(0.012), bias=1e-5,
                    bias_instability=deg_per_h_to_rad_per_s(0.05), rate_random_walk=1e-9,
                    scale_factor_error=1e-4, quantization=0.0, rate_hz=100.0)


def test_step_and_run_give_the_same_stream() -> None:
    a, b = GyroSimulator(CFG, 0.3, 0.8, seed=9), GyroSimulator(CFG, 0.3, 0.8, seed=9)
    th = np.linspace(0, 3, 300)
    fast = a.run(th, np.zeros_like(th))
    slow = np.array([b.step(float(x), 0.0) for x in th])
    assert np.allclose(fast, slow, rtol=0, atol=1e-15)


def test_white_noise_level_and_accumulator() -> None:
    cfg = GyroSimConfig(arw=1e-5, bias=0.0, bias_instability=0.0, rate_random_walk=0.0,
                        scale_factor_error=0.0, quantization=0.0, rate_hz=100.0)
    x = simulate_static_gyro(40000, cfg, seed=1)
    assert np.std(x) == pytest.approx(1e-5 * 10.0, rel=0.02)
    acc, acc2 = DwellAccumulator(0.0), DwellAccumulator(0.0)
    t = np.arange(x.size) / 100.0
    acc.add_many(t, x)
    for ti, xi in zip(t[:5000], x[:5000], strict=True):
        acc2.add(float(ti), float(xi))
    acc2.add_many(t[5000:], x[5000:])
    d, d2 = acc.finish(), acc2.finish()
    assert d.mean_rate == pytest.approx(float(np.mean(x)), abs=1e-15)
    assert d2.mean_rate == pytest.approx(d.mean_rate, abs=1e-15)
    assert d2.mean_rate_variance == pytest.approx(d.mean_rate_variance, rel=1e-9)
    assert d.duration == pytest.approx(400.0)
    # batch-means variance of the mean ≈ N²/T (16..32 batches: loose)
    assert d.mean_rate_variance == pytest.approx(1e-10 / 400.0, rel=0.6)
    assert acc.finish(arw_floor=1e-4).mean_rate_variance == pytest.approx(1e-8 / 400.0)


def test_flicker_bank_allan_floor_and_rrw_slope() -> None:
    b = 1e-7
    for tau in (3.0, 30.0, 300.0, 3000.0):
        c = bias_mean_covariance([0.0, tau], [tau, 2 * tau], b)
        adev = math.sqrt(0.5 * (c[0, 0] + c[1, 1] - 2 * c[0, 1]))
        assert adev == pytest.approx(FLICKER_ALLAN_FACTOR * b, rel=0.08)
    k = 1e-9
    c = bias_mean_covariance([0.0, 50.0], [50.0, 100.0], 0.0, k)
    assert math.sqrt(0.5 * (c[0, 0] + c[1, 1] - 2 * c[0, 1])) == pytest.approx(
        k * math.sqrt(50.0 / 3.0), rel=1e-9)


def test_simulated_bias_instability_shows_in_allan_deviation() -> None:
    cfg = GyroSimConfig(arw=0.0, bias=0.0, bias_instability=1e-7, rate_random_walk=0.0,
                        scale_factor_error=0.0, quantization=0.0, rate_hz=10.0)
    x = simulate_static_gyro(200_000, cfg, seed=4)
    m = 100  # τ = 10 s, 10 000 clusters
    means = x[: x.size // m * m].reshape(-1, m).mean(axis=1)
    adev = math.sqrt(0.5 * np.mean(np.diff(means) ** 2))
    assert adev == pytest.approx(FLICKER_ALLAN_FACTOR * 1e-7, rel=0.1)


def test_disturbance_and_quantisation() -> None:
    cfg = GyroSimConfig(arw=0.0, bias=0.0, bias_instability=0.0, rate_random_walk=0.0,
                        scale_factor_error=0.0, quantization=1e-6, rate_hz=10.0)
    g = GyroSimulator(cfg, 0.0, 0.0, seed=1, disturbances=[Disturbance(1.0, 0.5, 3e-5)])
    out = g.run(np.full(30, -math.pi / 2), np.zeros(30))
    assert np.allclose(out / 1e-6, np.round(out / 1e-6))
    assert out[:10].sum() == 0.0 and out[10:15].sum() == pytest.approx(5 * 3e-5, abs=1e-6)


def test_turntable_moves_indexes_and_refuses() -> None:
    cfg = TurntableSimConfig(max_rate=math.radians(20), acceleration=math.radians(40),
                             index_sigma=math.radians(0.01), encoder_resolution=1e-5,
                             settle_time=0.5, min_angle=-math.pi, max_angle=2 * math.pi)
    tt = TurntableSimulator(cfg, seed=2)
    tt.command(math.pi)
    steps = 0
    while tt.busy and steps < 10000:
        tt.update(0.01)
        steps += 1
    assert steps * 0.01 == pytest.approx(9.0 + 0.5 + 0.5, abs=0.3)  # 180° at 20°/s + ramps
    assert tt.encoder_angle == pytest.approx(math.pi, abs=1e-5)
    assert 0 < abs(tt.true_angle - math.pi) < math.radians(0.05)
    with pytest.raises(DeviceError):
        tt.command(3 * math.pi)
    tt.stalled = True
    tt.command(0.0)
    tt.update(1.0)
    assert tt.busy and tt.true_angle == pytest.approx(math.pi, abs=1e-3)


def test_base_tilt_elevation() -> None:
    base = BaseTilt(roll=math.radians(0.3), pitch=math.radians(-0.6))
    assert base.axis_elevation(0.0) == pytest.approx(math.radians(0.6), abs=1e-12)
    assert base.axis_elevation(math.pi / 2) == pytest.approx(math.radians(0.3), rel=1e-3)
    roll, pitch = base.platform_tilt(1.0)
    assert axis_elevation(roll, pitch) == pytest.approx(base.axis_elevation(1.0))
