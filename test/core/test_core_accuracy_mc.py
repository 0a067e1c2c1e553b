"""The benchmark's direct dwell-mean simulation agrees with the sample-level simulator, and
small fixed-seed NEES checks per scheme."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nfs_ros.bench import accuracy
from nfs_ros.core.model import bias_mean_covariance
from nfs_ros.core.types import SCHEMES
from nfs_ros.core.units import deg_per_h_to_rad_per_s, deg_per_sqrt_h_to_rad_per_sqrt_s
from nfs_ros.sim.physics import GyroSimConfig, Rig, simulate_fix


def test_dwell_mean_statistics_match_the_sample_level_simulator() -> None:
    cfg = GyroSimConfig(arw=deg_per_sqrt_h_to_rad_per_sqrt_s(0.05), bias=0.0,
                        bias_instability=deg_per_h_to_rad_per_s(0.5), rate_random_walk=3e-9,
                        scale_factor_error=0.0, quantization=0.0, rate_hz=20.0)
    az, lat = 1.1, math.radians(45.0)
    res, var_est = [], []
    for seed in range(120):
        dw = simulate_fix("four_position", truth_azimuth=az, latitude=lat, gyro=cfg,
                          dwell_time=20.0, seed=seed)
        truth = np.array([float(Rig(az, lat).earth_rate(d.angle)) for d in dw])
        res.append(np.array([d.mean_rate for d in dw]) - truth)
        var_est.append([d.mean_rate_variance for d in dw])
        t0 = np.array([d.t_start for d in dw])
        t1 = t0 + np.array([d.duration for d in dw])
    r = np.array(res)
    diffs = np.diff(r, axis=1)  # bias-free: differences of neighbouring dwell means
    dur = t1 - t0
    model = bias_mean_covariance(t0, t1, cfg.bias_instability, cfg.rate_random_walk) + np.diag(
        cfg.arw**2 / dur)
    d = np.diff(np.eye(4), axis=0)
    predicted = np.diag(d @ model @ d.T)
    observed = diffs.var(axis=0)
    assert np.all(np.abs(observed / predicted - 1) < 0.4)  # 120 runs: ±13 % 1σ
    assert float(np.mean(observed / predicted)) == pytest.approx(1.0, abs=0.2)
    # the batch-means variance of each dwell mean covers its white and correlated parts
    assert float(np.mean(var_est)) >= 0.8 * float(np.mean(cfg.arw**2 / dur))


@pytest.mark.parametrize("scheme", SCHEMES)
def test_nees_and_coverage_per_scheme(scheme: str) -> None:
    rng = np.random.default_rng(11)
    d = accuracy._simulate(scheme, "kvh", "all", 45.0, 12, rng)
    nees = float(np.mean(d["err"] ** 2 / d["var"]))
    cover = float(np.mean(np.abs(d["err"]) <= 1.96 * np.sqrt(d["var"])))
    assert 0.75 < nees < 1.3
    assert 0.9 < cover < 0.99
