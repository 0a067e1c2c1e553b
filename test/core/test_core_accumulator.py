"""Accumulator and model statistics (moved from the retired core simulator's tests): the
dwell statistics on a white record from the physics world, the flicker/RRW dwell covariance."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from nfs_ros.core.accumulator import DwellAccumulator
from nfs_ros.core.model import FLICKER_ALLAN_FACTOR, bias_mean_covariance, flicker_bank
from nfs_ros.sim.physics import GyroSimConfig, simulate_static_gyro


def test_white_noise_level_and_accumulator() -> None:
    cfg = GyroSimConfig(arw=1e-5, rate_hz=100.0)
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
    floored = acc.finish(arw_floor=1e-4)
    assert floored.mean_rate_variance == pytest.approx(1e-8 / 400.0)
    # the estimate itself stays with the dwell, for the noise test to pool unfloored
    assert floored.batch_variance == d.batch_variance == d.mean_rate_variance < 1e-8 / 400.0


def test_flicker_bank_allan_floor_and_rrw_slope() -> None:
    """Mid-band, the bank's Allan deviation is IEEE 952's flicker floor √(2 ln 2/π)·B to 1 %
    (a bank 5 % too strong, as the nominal spacing ln 10/3 gave, over-counts every long dwell)."""
    b = 1e-7
    for tau in (10.0, 30.0, 300.0, 1000.0):
        c = bias_mean_covariance([0.0, tau], [tau, 2 * tau], b)
        adev = math.sqrt(0.5 * (c[0, 0] + c[1, 1] - 2 * c[0, 1]))
        assert adev == pytest.approx(FLICKER_ALLAN_FACTOR * b, rel=0.01)
    k = 1e-9
    c = bias_mean_covariance([0.0, 50.0], [50.0, 100.0], 0.0, k)
    assert math.sqrt(0.5 * (c[0, 0] + c[1, 1] - 2 * c[0, 1])) == pytest.approx(
        k * math.sqrt(50.0 / 3.0), rel=1e-9)


def test_flicker_bank_spectrum_is_one_over_f() -> None:
    """The bank's summed Gauss–Markov spectrum 4σ²τ/(1 + (2πfτ)²) is B²/(πf) mid-band, 1 %."""
    b = 2e-7
    taus, sigmas = flicker_bank(b)
    for f in (3e-4, 1e-3, 1e-2):
        psd = np.sum(4.0 * sigmas**2 * taus / (1.0 + (2 * math.pi * f * taus) ** 2))
        assert psd == pytest.approx(b * b / (math.pi * f), rel=0.01)


@pytest.mark.parametrize("n", [2, 31, 32, 33, 100, 1000, 4097])
def test_from_arrays_is_the_streaming_accumulator(n: int) -> None:
    rng = np.random.default_rng(n)
    t = 5.0 + np.arange(n)[None, :] * 0.01 + np.zeros((3, 1))
    rate = rng.standard_normal((3, n)) * 1e-5 + 3e-5
    roll, pitch = rng.standard_normal((2, 3, 17)) * 1e-3
    batch = DwellAccumulator.from_arrays([0.1, 0.2, 0.3], t, rate, roll=roll, pitch=pitch,
                                         role="main")
    for r, acc in enumerate(batch):
        ref = DwellAccumulator([0.1, 0.2, 0.3][r], role="main")
        ref.add_many(t[r, : n // 3], rate[r, : n // 3])
        for i in range(n // 3, n):
            ref.add(float(t[r, i]), float(rate[r, i]))
        for j in range(17):
            ref.add_tilt(float(roll[r, j]), float(pitch[r, j]))
        assert acc.finish(1e-7) == ref.finish(1e-7)  # bit for bit
        assert acc.finish() == ref.finish()


@pytest.mark.parametrize("n", [1, 2, 63, 64, 65, 1000, 5003])
def test_the_bits_do_not_depend_on_the_chunking(n: int) -> None:
    """Whole, one by one or in random chunks: the same dwell to the last bit (live = replay)."""
    rng = np.random.default_rng(n)
    t = 100.0 + np.arange(n) * 1e-3
    rate = 7e-5 + 1e-4 * rng.standard_normal(n)
    roll, pitch = 1e-3 + 1e-6 * rng.standard_normal((2, n))
    whole = DwellAccumulator(0.5)
    whole.add_many(t, rate)
    whole.add_tilt_many(roll, pitch)
    single = DwellAccumulator(0.5)
    chunked = DwellAccumulator(0.5)
    for i in range(min(n, 300)):
        single.add(float(t[i]), float(rate[i]))
        single.add_tilt(float(roll[i]), float(pitch[i]))
    single.add_many(t[300:], rate[300:])
    single.add_tilt_many(roll[300:], pitch[300:])
    cuts = np.unique(np.concatenate(([0, n], rng.integers(0, n, size=max(1, n // 20)))))
    for a, b in itertools.pairwise(cuts):
        chunked.add_many(t[a:b], rate[a:b])
        chunked.add_tilt_many(roll[a:b], pitch[a:b])
    if n < 2:
        assert whole.count == single.count == chunked.count == n
        return
    assert single.finish(1e-9) == whole.finish(1e-9) == chunked.finish(1e-9)
    d = whole.finish()
    assert d.mean_rate == pytest.approx(float(np.mean(rate)), rel=1e-13)
    assert d.rate_std == pytest.approx(float(np.std(rate, ddof=1)), rel=1e-12)
    assert d.pitch == pytest.approx(float(np.mean(pitch)), rel=1e-13)
    assert d.tilt_variance == pytest.approx(float(np.var(pitch, ddof=1)) / n, rel=1e-9)
