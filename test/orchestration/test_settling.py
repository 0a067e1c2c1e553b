"""Settling from the data: the segmenter sees the stage ring after a stop and waits it out."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.sim.physics import FixRun
from nfs_ros.sim.world import SimParams, SimWorld

BOUND = 2.0


def _segment(ringing_deg: float, grade: str = "dsp1760", seed: int = 0) -> tuple[list, float]:
    """Two stops (0°, 180°) on the simulated stage: the dwells and the arrival at 180°."""
    params = SimParams(gyro__grade=grade, turntable__ringing_amplitude_deg=ringing_deg)
    world = SimWorld(params)
    table = params.turntable_config()
    run = FixRun(world.rig, params.gyro_config(1000.0), seed, turntable=table, record=True)
    run.visit([0.0, math.pi], [1.5, 1.5], settle=BOUND)
    assert run.recording is not None
    a = run.recording.arrays()
    segmenter = DwellSegmenter(settle_time=BOUND, settle_from_data=True, min_dwell=1.0)
    for t, angle in zip(a["joint_t"], a["angle"], strict=True):
        segmenter.feed_joint(float(t), float(angle))
    segmenter.feed_rates(a["gyro_t"], a["rate"])
    segmenter.close()
    moving = np.flatnonzero(np.abs(np.diff(a["angle"])) > 1e-5)
    arrival = float(a["joint_t"][moving[-1] + 1])
    return segmenter.dwells, arrival


def test_the_ringing_is_waited_out_and_no_longer() -> None:
    dwells, arrival = _segment(0.0003)
    first, second = dwells
    assert first.t_start < 1.0  # the first stop needs no move: it counts almost at once
    waited = second.t_start - arrival
    # the ring (54 °/h at the stop, τ = 0.2 s) is seen: no sample of its first 0.1 s counts,
    # and the data, not the 2 s bound, end the wait
    assert 0.1 < waited < 1.0


def test_a_quiet_stage_settles_at_once_and_a_quieter_gyro_waits_longer() -> None:
    quiet, arrival = _segment(0.0)
    assert quiet[1].t_start - arrival < 0.2
    fine, arrival_fine = _segment(0.0003, grade="navigation")
    noisy, arrival_noisy = _segment(0.0003)
    # a quieter gyro resolves the ringing longer: it must wait for it to decay further
    assert fine[1].t_start - arrival_fine > noisy[1].t_start - arrival_noisy


def test_the_bound_holds_when_the_data_never_settle() -> None:
    segmenter = DwellSegmenter(settle_time=BOUND, settle_from_data=True, min_dwell=1.0)
    t = np.arange(0, 6000) / 1000.0
    rate = 1e-4 * np.sin(2 * math.pi * 3.0 * t)  # a rocking that never decays
    segmenter.feed_joint(0.0, 0.0)
    segmenter.feed_joint(6.0, 0.0)
    segmenter.feed_rates(t, rate + 1e-6 * np.random.default_rng(0).standard_normal(t.size))
    segmenter.close()
    (dwell,) = segmenter.dwells
    assert dwell.t_start == pytest.approx(BOUND, abs=2e-3)


def test_the_fixed_rule_is_kept_without_the_test() -> None:
    segmenter = DwellSegmenter(settle_time=0.5, min_dwell=1.0)
    t = np.arange(0, 3000) / 1000.0
    segmenter.feed_joint(0.0, 0.0)
    segmenter.feed_joint(3.0, 0.0)
    segmenter.feed_rates(t, np.zeros(t.size))
    segmenter.close()
    assert segmenter.dwells[0].t_start == pytest.approx(0.5, abs=2e-3)


def _short_dwells(noise_after_window: bool, rate_hz: float) -> float:
    """Sixteen 1 s dwells after 90° moves on the simulated stage (white noise only): their
    noise density pooled, over the configured ARW²."""
    params = SimParams(turntable__ringing_amplitude_deg=0.0003)
    gyro = replace(params.gyro_config(rate_hz), bias_instability=0.0, rate_random_walk=0.0)
    run = FixRun(SimWorld(params).rig, gyro, 3, turntable=params.turntable_config(), record=True)
    run.visit([math.radians(90.0 * (k % 4)) for k in range(1, 17)], [1.3] * 16, settle=0.0)
    assert run.recording is not None
    a = run.recording.arrays()
    segmenter = DwellSegmenter(
        settle_time=BOUND, settle_from_data=True, min_dwell=0.5,
        noise_after_settle_window=noise_after_window,
    )  # fmt: skip
    segmenter.feed_joints(a["joint_t"], a["angle"])
    segmenter.feed_rates(a["gyro_t"], a["rate"])
    segmenter.close()
    dwells = segmenter.dwells  # every one after a move (the rig starts at 0°, no samples)
    assert len(dwells) >= 12
    density = sum(d.mean_rate_variance * d.duration**2 for d in dwells)
    return density / sum(d.duration for d in dwells) / gyro.arw**2


@pytest.mark.parametrize("rate_hz", [1000.0, 100.0])
def test_a_short_dwell_after_a_move_estimates_its_noise_past_the_ringing(rate_hz: float) -> None:
    # the ringing the test leaves raised the pooled density of such dwells 1.15-1.45x at 1 kHz
    # and 2.0-2.6x at 100 Hz (seeds 0-7; seed 3: 1.22x, 2.34x); past the test's window it is
    # white noise's (0.89-1.18x, 0.94-1.03x; seed 3: 1.00x, 0.96x)
    assert _short_dwells(noise_after_window=False, rate_hz=rate_hz) > 1.15
    assert _short_dwells(noise_after_window=True, rate_hz=rate_hz) < 1.1
