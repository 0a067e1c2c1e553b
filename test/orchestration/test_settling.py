"""Settling from the data: the segmenter sees the stage ring after a stop and waits it out."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from nfs_ros.core.segmenter import SETTLE_VARIANCE_RATIO, DwellSegmenter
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
    for t, angle, motion in zip(a["joint_t"], a["angle"], a["motion"], strict=True):
        segmenter.feed_joint(float(t), float(angle), int(motion))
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
    segmenter.feed_joints(a["joint_t"], a["angle"], a["motion"])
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


def _settle_and_residual(
    block_time: float, ratio: float = 2.0, seed: int = 2, stops: int = 40
) -> tuple[float, float]:
    """Stops after 90° moves on the simulated stage (white noise only): the mean wait from the
    arrival to the count start, and the rms ringing angle the counted samples still hold (its
    integral over them) over the white-noise angle N·√T of a 7.5 s dwell."""
    streams = []
    for ringing in (0.0003, 0.0):  # the same noise, with and without the ring
        params = SimParams(turntable__ringing_amplitude_deg=ringing)
        gyro = replace(params.gyro_config(1000.0), bias_instability=0.0, rate_random_walk=0.0)
        table = params.turntable_config()
        run = FixRun(SimWorld(params).rig, gyro, seed, turntable=table, record=True)
        angles = [math.radians(90.0 * (k % 4)) for k in range(1, stops + 1)]
        run.visit(angles, [1.5] * stops, settle=0.0)
        assert run.recording is not None
        streams.append(run.recording.arrays())
    a, quiet = streams
    ring = a["rate"] - quiet["rate"]
    t, joint_t = a["gyro_t"], a["joint_t"]
    rings = np.flatnonzero(ring)
    arrivals = t[rings[np.concatenate(([0], np.flatnonzero(np.diff(rings) > 1) + 1))]]
    # live, the first still joint state comes a poll after the arrival (100 Hz while moving)
    seen = np.ones(joint_t.size, dtype=bool)
    lags = np.random.default_rng(seed).uniform(0.0, 0.02, arrivals.size)
    for arrival, lag in zip(arrivals, lags, strict=True):
        seen &= ~((joint_t >= arrival - 0.01) & (joint_t < arrival + lag))
    segmenter = DwellSegmenter(
        settle_time=BOUND, settle_from_data=True, min_dwell=0.5, settle_block_time=block_time,
        settle_variance_ratio=ratio,
    )  # fmt: skip
    segmenter.feed_joints(joint_t[seen], a["angle"][seen], a["motion"][seen])
    segmenter.feed_rates(t, a["rate"])
    segmenter.close()
    assert len(segmenter.dwells) == stops == arrivals.size
    waits, left = [], []
    for dwell, arrival in zip(segmenter.dwells, arrivals, strict=True):
        counted = (t >= dwell.t_start) & (t <= dwell.t_end)
        waits.append(dwell.t_start - arrival)
        left.append(float(ring[counted].sum()) / 1000.0)
    white = gyro.arw * math.sqrt(7.5)
    return float(np.mean(waits)), math.sqrt(float(np.mean(np.square(left)))) / white


def test_25_ms_blocks_pass_sooner_and_leave_no_more_ringing() -> None:
    old_wait, old_left = _settle_and_residual(0.05)  # the test of bags recorded before
    wait, left = _settle_and_residual(0.025)  # its blocks since, at the ratio of those bags
    # seed 2: 0.349 s -> 0.285 s, ringing left 0.092 -> 0.104 of a 7.5 s dwell's sigma (seeds
    # 0-7: 20-64 ms sooner, ringing left 0.92-1.21x; 400 stops: 0.34 -> 0.30 s, 0.092 -> 0.090).
    # Waiting 40 ms less with 50 ms blocks would leave e^(0.04/0.2) = 1.22x the ringing.
    assert wait < old_wait - 0.015
    assert left < 1.25 * old_left
    assert left < 0.11  # about 1 % of a 7.5 s dwell's white-noise variance


def test_the_default_ratio_counts_sooner_and_leaves_a_ringing_the_fix_can_carry() -> None:
    old_wait, _ = _settle_and_residual(0.025, ratio=2.0)  # before settle_variance_ratio
    wait, left = _settle_and_residual(0.025, ratio=SETTLE_VARIANCE_RATIO)
    # seed 2: 0.285 s -> 0.226 s, ringing left 0.104 -> 0.125 of a 7.5 s dwell's sigma (seeds
    # 0-7: 59-89 ms sooner, ringing left 0.116-0.135; 0.084-0.104 at 2.0)
    assert wait < old_wait - 0.03
    assert wait > 0.1  # the ring is still seen: its first 0.1 s never counts
    assert left < 0.16  # 2.5 % of a 7.5 s dwell's white-noise variance at most
