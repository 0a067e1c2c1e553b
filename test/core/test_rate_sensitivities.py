"""The estimator's analytic sensitivities (core.model.rate_sensitivities) against central
differences of the model they differentiate, on tilted bases and at many headings."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import numpy as np
import pytest

from nfs_ros.core.geometry import tilt_of
from nfs_ros.core.model import rate_coefficients, rate_sensitivities


def _rate(theta: np.ndarray, up: np.ndarray, lat: np.ndarray, g: np.ndarray) -> np.ndarray:
    roll, pitch = tilt_of(up)
    a, b, c = rate_coefficients(theta, lat[:, None], roll[:, None], pitch[:, None])
    return a * np.cos(g)[:, None] + b * np.sin(g)[:, None] + c


def _moved_up(
    theta: np.ndarray, up: np.ndarray, lat: np.ndarray, g: np.ndarray, step: np.ndarray, e: float
) -> np.ndarray:
    return _rate(theta, up + e * step, lat, g)


@pytest.mark.parametrize("tilt", [0.0, 0.02, 0.3])
def test_analytic_sensitivities_are_the_central_differences(tilt: float) -> None:
    rng = np.random.default_rng(int(tilt * 100))
    rows = 6
    theta = np.sort(rng.uniform(0.0, 2 * np.pi, (rows, 5)), axis=1)
    direction = rng.uniform(0.0, 2 * np.pi, rows)
    up = tilt * np.stack([np.cos(direction), np.sin(direction)], axis=1)
    lat = rng.uniform(-1.4, 1.4, rows)
    g = rng.uniform(0.0, 2 * np.pi, rows)
    d = rate_sensitivities(theta, up, lat, g)
    h = 1e-6  # differences good to ~1e-14 rad/s here (rounding ~ε·Ω/h, truncation ~h²·Ω)

    def central(f: Callable[[float], np.ndarray]) -> np.ndarray:
        return (f(h) - f(-h)) / (2 * h)

    checks = {
        "gamma0": central(lambda e: _rate(theta, up, lat, g + e)),
        "latitude": central(lambda e: _rate(theta, up, lat + e, g)),
        "theta": central(lambda e: _rate(theta + e, up, lat, g)),
    }
    for k in range(2):
        step = np.zeros(2)
        step[k] = 1.0
        checks[f"up{k}"] = central(partial(_moved_up, theta, up, lat, g, step))
    for name, want in checks.items():
        got = d["up"][..., int(name[2])] if name.startswith("up") else d[name]
        assert np.abs(got - want).max() < 1e-12, name  # Ω ≈ 7.3e-5 rad/s: 1e-8 of it
        assert np.abs(got).max() > 1e-7, name  # and the derivative is not trivially zero
