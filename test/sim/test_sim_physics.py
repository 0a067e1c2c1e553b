"""The physics world against facts that do not come from it (or from the estimator).

Hand-computed rates on a level base, geometric invariants of a turntable on a tilted base, the
inclinometer reading the tilt, the Allan levels of the noise read by allantools, stage kinematics.
"""

from __future__ import annotations

import math

import allantools
import numpy as np
import pytest

from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.types import JOINT_IN_MOTION
from nfs_ros.errors import DeviceError
from nfs_ros.sim import frames
from nfs_ros.sim.physics import (
    BaseTilt,
    Disturbance,
    FixRun,
    GyroSimConfig,
    InclinometerSimConfig,
    Rig,
    simulate_fix,
    simulate_static_gyro,
    tilt_magnitude,
)
from nfs_ros.sim.stage import (
    TurntableSimConfig,
    TurntableStage,
    move_state,
    move_time,
    rocking,
)

OMEGA = 7.2921150e-5
D = math.radians


def test_level_base_rates_by_hand() -> None:
    # γ0 = 30°, φ = 45°: axis azimuth 30° − θ; north rate Ω·cos φ, none along a horizontal axis
    # from the vertical component.
    rig = Rig(D(30.0), D(45.0))
    omh = OMEGA * math.cos(D(45.0))
    for theta_deg, azimuth_deg in ((0, 30), (30, 0), (90, -60), (120, -90), (210, -180)):
        want = omh * math.cos(D(azimuth_deg))
        assert float(rig.earth_rate(D(theta_deg))) == pytest.approx(want, rel=1e-12, abs=1e-18)
    # an axis 0.5° up out of the platform plane adds Ω·sin φ·sin e
    up = Rig(D(30.0), D(45.0), axis_misalignment=(0.0, D(0.5)))
    want = OMEGA * (math.cos(D(45)) * math.cos(D(0.5)) * math.cos(D(30)) +
                    math.sin(D(45)) * math.sin(D(0.5)))
    assert float(up.earth_rate(0.0)) == pytest.approx(want, rel=1e-12)


def test_earth_rate_vector_and_heading_definition() -> None:
    e, n, u = frames.earth_rate_enu(D(60.0))
    assert (float(e), float(n), float(u)) == pytest.approx(
        (0.0, OMEGA * 0.5, OMEGA * math.sqrt(3) / 2), rel=1e-12, abs=1e-20)
    # γ0 is the ZYX yaw: the azimuth of the axis's horizontal projection at θ = 0, any tilt
    for gamma in (0.0, 1.0, 3.5, 6.0):
        rig = Rig(gamma, 0.3, BaseTilt(D(2.0), D(-2.5)))
        azimuth = float(frames.azimuth_of(rig.axis_world(0.0)))
        assert azimuth == pytest.approx(gamma % (2 * math.pi))


def test_tilted_turntable_invariants() -> None:
    # the turntable turns about the base normal: the axis stays perpendicular to it, sweeps a
    # circle, and a full turn averages the Earth rate to zero; its amplitude is |Ω ⊥ normal|
    base = BaseTilt.from_tilt(D(2.8), D(65.0))
    rig = Rig(D(200.0), D(60.0), base)
    theta = np.linspace(0, 2 * math.pi, 3600, endpoint=False)
    axis = rig.axis_world(theta)
    nrm = frames.rot_z(frames.rot_y(frames.rot_x(frames.vec(0, 0, 1), base.roll), base.pitch),
                       frames.enu_yaw(D(200.0)))
    assert float(np.degrees(np.arccos(float(nrm[2])))) == pytest.approx(2.8, rel=1e-9)
    assert np.max(np.abs(frames.dot(axis, nrm))) < 1e-15
    rate = rig.earth_rate(theta)
    w = frames.earth_rate_enu(D(60.0))
    along = float(frames.dot(w, nrm))
    assert abs(float(rate.mean())) < 1e-18
    assert float(rate.max()) == pytest.approx(math.sqrt(OMEGA**2 - along**2), rel=1e-6)


def test_inclinometer_reads_the_tilt() -> None:
    base = BaseTilt.from_tilt(D(2.5), D(-120.0))
    # the platform's tilt magnitude is the base's at every θ; at θ = 0 roll/pitch are the base's
    for theta in np.radians([0.0, 37.0, 90.0, 181.0, 300.0]):
        roll, pitch = base.platform_tilt(theta)
        assert float(np.degrees(tilt_magnitude(roll, pitch))) == pytest.approx(2.5, rel=1e-9)
    r0, p0 = base.platform_tilt(0.0)
    assert (float(r0), float(p0)) == pytest.approx((base.roll, base.pitch))
    # pure pitch: nose down by p at θ = 0 (axis elevation −p), the axis level at θ = 90°
    pitched = BaseTilt(0.0, D(1.5))
    assert float(pitched.axis_elevation(0.0)) == pytest.approx(D(-1.5))
    assert float(pitched.axis_elevation(D(90.0))) == pytest.approx(0.0, abs=1e-15)
    # the sensor on the platform, noise-free, through the dwells; a bias shows as itself
    incl = InclinometerSimConfig(0.0, D(0.01), D(-0.02), 10.0)
    dwells = simulate_fix("four_position", truth_azimuth=1.0, latitude=0.5,
                          gyro=GyroSimConfig(rate_hz=20.0), dwell_time=3.0, seed=1, base=base,
                          inclinometer=incl)
    for d in dwells:
        roll, pitch = base.platform_tilt(d.angle)
        assert d.roll == pytest.approx(float(roll) + D(0.01), abs=1e-12)
        assert d.pitch == pytest.approx(float(pitch) - D(0.02), abs=1e-12)


def _oadev(x: np.ndarray, rate: float, taus: list[float]) -> np.ndarray:
    _, dev, _, _ = allantools.oadev(x, rate=rate, data_type="freq", taus=np.array(taus))
    return np.asarray(dev)


def test_noise_allan_levels() -> None:
    # ARW N: N/√τ;  BI B: flat 0.664·B;  RRW K: K·√(τ/3)   (IEEE Std 952, read by allantools)
    arw = GyroSimConfig(arw=2e-5, rate_hz=100.0)
    dev = _oadev(simulate_static_gyro(200_000, arw, seed=1), 100.0, [1.0, 10.0])
    assert dev == pytest.approx([2e-5, 2e-5 / math.sqrt(10)], rel=0.06)
    bi = GyroSimConfig(bias_instability=1e-6, rate_hz=10.0)
    dev = _oadev(simulate_static_gyro(400_000, bi, seed=2), 10.0, [3.0, 30.0, 300.0])
    assert dev == pytest.approx(np.full(3, 0.664 * 1e-6), rel=0.12)
    rrw = GyroSimConfig(rate_random_walk=1e-7, rate_hz=10.0)
    dev = _oadev(simulate_static_gyro(400_000, rrw, seed=3), 10.0, [100.0, 1000.0])
    assert dev == pytest.approx(1e-7 * np.sqrt(np.array([100.0, 1000.0]) / 3), rel=0.2)


def test_bias_drift_scale_quantisation_and_bumps() -> None:
    cfg = GyroSimConfig(bias=1e-5, drift=2e-8, scale_factor_error=1e-3, rate_hz=10.0)
    x = simulate_static_gyro(100, cfg, seed=1, rate=1e-4)
    t = np.arange(100) / 10.0
    assert x == pytest.approx(1.001e-4 + 1e-5 + 2e-8 * t, rel=1e-12)
    q = GyroSimConfig(quantization=1e-6, rate_hz=10.0)
    y = simulate_static_gyro(1000, q, seed=1, rate=3.3e-7)
    assert np.allclose(y / 1e-6, np.round(y / 1e-6))
    assert y.mean() == pytest.approx(3.3e-7, rel=0.01)
    run = FixRun(Rig(0.0, 0.0), GyroSimConfig(rate_hz=10.0), 1,
                 disturbances=[Disturbance(1.0, 0.5, 3e-5)])
    dwell = run.visit([0.0], [3.0], settle=0.0)[0][0]  # axis north at the equator: Ω, + bump
    assert dwell.mean_rate * dwell.sample_count == pytest.approx(
        OMEGA * dwell.sample_count + 5 * 3e-5, rel=1e-9)


def test_the_gyro_senses_the_table_through_its_misalignment() -> None:
    rig = Rig(0.0, 0.0, axis_misalignment=(0.0, D(1.0)))
    assert float(rig.sensed_rate(0.0, D(20)) - rig.sensed_rate(0.0, 0.0)) == pytest.approx(
        D(20) * math.sin(D(1.0)), rel=1e-12)


def test_stage_kinematics_and_limits() -> None:
    # 180° at 20°/s with 40°/s²: 0.5 s up, 8.5 s cruise, 0.5 s down
    assert float(move_time(math.pi, D(20), D(40))) == pytest.approx(9.5)
    pos, vel = move_state([0.25, 4.75, 9.5, 12.0], math.pi, D(20), D(40))
    assert np.degrees(pos) == pytest.approx([0.5 * 40 * 0.25**2, 90.0, 180.0, 180.0])
    assert np.degrees(vel) == pytest.approx([10.0, 20.0, 0.0, 0.0], abs=1e-9)
    # short move: triangular, peak √(a·d)
    assert float(move_time(D(10), D(20), D(40))) == pytest.approx(2 * math.sqrt(10 / 40))
    cfg = TurntableSimConfig(max_rate=D(20), acceleration=D(40), index_sigma=D(0.01),
                             encoder_resolution=1e-5, settle_time=0.5, min_angle=-math.pi,
                             max_angle=2 * math.pi)
    stage = TurntableStage(cfg, np.random.default_rng(2))
    stage.command(math.pi)
    stage.update(9.9)
    assert stage.busy
    stage.update(0.2)
    assert not stage.busy and stage.encoder_angle == pytest.approx(math.pi, abs=1e-5)
    assert 0 < abs(stage.true_angle - math.pi) < D(0.05)
    with pytest.raises(DeviceError):
        stage.command(3 * math.pi)
    stage.stalled = True
    stage.command(0.0)
    stage.update(1.0)
    assert stage.busy and stage.true_angle == pytest.approx(math.pi, abs=D(0.05))
    stage.stalled = False
    stage.update(2.0)
    stage.stop()
    stage.update(1.0)
    assert not stage.busy and 0.0 < stage.true_angle < math.pi


def test_the_encoder_reads_a_still_table_still_when_a_move_is_commanded() -> None:
    """The index error changes over the move, not at the command: a command leaves the
    encoder where it was until the table has moved (by about what it reads), the stop reads the
    target exactly and the true stop is off by the fresh error. (The error was redrawn at the
    command: the still table's reading jumped by ~0.007 deg at 0.005 deg sigma.)"""
    cfg = TurntableSimConfig(max_rate=D(90), acceleration=D(180), index_sigma=D(0.005))
    stage = TurntableStage(cfg, np.random.default_rng(4))
    for target in (D(90), D(-30), D(60)):
        before, true_before = stage.encoder_angle, stage.true_angle
        stage.command(target)
        assert stage.encoder_angle == before  # no time has passed: nothing moved
        stage.update(0.002)  # 2 ms into the move: 0.00036 deg moved
        moved = stage.true_angle - true_before
        assert abs(stage.encoder_angle - before - moved) <= 0.05 * abs(moved)
        stage.update(10.0)
        assert stage.encoder_angle == pytest.approx(target, abs=1e-12)
        assert abs(stage.true_angle - target) > 1e-9  # off by the fresh index error
    stage.command(D(0.0))
    stage.update(0.3)
    stage.stop()  # the error where it stops stays while it decelerates and stands
    stage.update(0.001)
    offset = stage.true_angle - stage.encoder_angle
    stage.update(5.0)
    assert stage.true_angle - stage.encoder_angle == pytest.approx(offset, abs=1e-15)
    # the batch physics: the recorded encoder leaves the stop by what the table moved
    table = TurntableSimConfig(max_rate=D(90), acceleration=D(180), index_sigma=D(0.1))
    run = FixRun(Rig(0.3, 0.6), GyroSimConfig(rate_hz=200.0), 1, turntable=table, record=True)
    run.visit([D(180), D(90)], [1.0, 1.0], settle=0.0)
    assert run.recording is not None
    angle = run.recording.arrays()["angle"]
    left = np.flatnonzero(np.abs(angle - D(180)) > 1e-12)
    left = left[left > np.argmax(np.abs(angle - D(180)) <= 1e-12)][0]  # after the first stop
    first_tick = 0.5 * D(180) * (1 / 200.0) ** 2  # the table moves this in the move's 1st tick
    assert abs(angle[left] - D(180)) <= 1.01 * first_tick, math.degrees(angle[left] - D(180))
    assert angle[-1] == pytest.approx(D(90), abs=1e-12)


def test_a_recording_says_busy_over_each_move_and_its_dwells_count_none_of_it() -> None:
    """The recorded joint states carry the controller's BUSY/IDLE as the turntable publishes
    them (in motion from a move's first tick to settle_time after arrival): the segmenter fed a
    recording ends each dwell at the move's start, where by the angle alone it counts the move's
    first ticks (the encoder moves less than the 0.001 deg tolerance in 3 ms at 180 deg/s²)."""
    table = TurntableSimConfig(max_rate=D(90), acceleration=D(180), settle_time=0.2)
    run = FixRun(Rig(0.3, 0.6), GyroSimConfig(rate_hz=1000.0), 1, turntable=table, record=True)
    run.visit([0.0, D(90), D(180)], [1.0, 1.0, 1.0], settle=0.3)
    assert run.recording is not None
    rec, a = run.recording, run.recording.arrays()
    starts = [float(t[0]) for t in rec.gyro_t[1:]]  # each move's start (still at its 1st tick)
    arrivals = [s + float(move_time(D(90), D(90), D(180))) for s in starts]
    busy = a["motion"] == JOINT_IN_MOTION
    for start, arrival in zip(starts, arrivals, strict=True):
        span = (a["joint_t"] > start + 1e-9) & (a["joint_t"] < arrival + 0.2 - 1e-9)
        assert busy[span].all() and span.any()
    assert not busy[a["joint_t"] <= starts[0]].any()  # no move to the first position
    assert not busy[np.isin(a["joint_t"], starts)].any()  # each move's still state: IDLE
    for motion, counts_the_move in ((a["motion"], False), (None, True)):
        segmenter = DwellSegmenter(settle_time=0.3, tolerance=D(1e-3))
        segmenter.feed_joints(a["joint_t"], a["angle"], motion)
        segmenter.feed_rates(a["gyro_t"], a["rate"])
        segmenter.close()
        ends = [d.t_end for d in segmenter.dwells][:2]
        assert len(ends) == 2
        assert all(end > start for end, start in zip(ends, starts, strict=True)) is (
            counts_the_move
        ), (ends, starts)


def test_a_recording_stays_busy_into_short_slots_and_a_move_from_busy_has_no_edge() -> None:
    """A stop shorter than the controller's settle_time: its BUSY goes on into what follows (a
    stay), and a move commanded then starts from a BUSY state (no IDLE-to-BUSY edge)."""
    table = TurntableSimConfig(max_rate=D(90), acceleration=D(180), settle_time=0.5)
    run = FixRun(Rig(0.3, 0.6), GyroSimConfig(rate_hz=200.0), 1, turntable=table, record=True)
    run.visit([D(10)], [0.1], settle=0.0)
    run.stay(0.1)
    run.visit([D(20)], [0.1], settle=0.0)
    assert run.recording is not None
    rec = run.recording
    busy = [m == JOINT_IN_MOTION for m in rec.motion]
    assert not busy[0][0] and busy[0][1:].all()  # from rest: the still state IDLE, then BUSY
    assert busy[1].all()  # the stay: still settling
    assert busy[2][0]  # the second move's still state: BUSY


def test_ringing_is_seen_by_the_gyro_and_dies_out() -> None:
    table = TurntableSimConfig(max_rate=D(30), acceleration=D(60), ringing_amplitude=2e-5)
    run = FixRun(Rig(0.3, 0.6), GyroSimConfig(rate_hz=200.0), 1, turntable=table, record=True)
    run.visit([math.pi], [5.0], settle=0.0)
    assert run.recording is not None
    rec = run.recording.arrays()
    still = rec["gyro_t"] > float(move_time(math.pi, D(30), D(60)))
    ringing = np.abs(rec["rate"][still] - np.median(rec["rate"][still]))
    assert ringing.max() > 1e-4 > 1e-9 > ringing[-200:].max()
    assert [float(x) for x in rocking(math.inf, table)] == [0.0, 0.0]  # long arrived


def test_a_stop_keeps_its_inclinometer_offset_while_it_is_extended() -> None:
    """The per-stop tilt offset (tilt_repeatability) belongs to the stop: a stay (the same stop,
    extended in place) keeps it, a new visit draws another. Drawn afresh at every stay, the tilt
    stepped inside one dwell, and the disturbance test cut 43 s of a quiet demand fix."""
    incl = InclinometerSimConfig(noise=0.0, bias_roll=0.0, bias_pitch=0.0, rate_hz=10.0)
    run = FixRun(
        Rig(0.3, 0.6), GyroSimConfig(rate_hz=100.0), 3, inclinometer=incl,
        record=True, tilt_repeatability=D(0.003),
    )  # fmt: skip
    run.visit([D(10)], [0.5], settle=0.0)
    for _ in range(3):
        run.stay(0.5)
    run.visit([D(10) + 1e-9], [0.5], settle=0.0)  # a new stop at (almost) the same angle
    assert run.recording is not None
    rec = run.recording
    slots = [np.stack([r, p]) for r, p in zip(rec.roll, rec.pitch, strict=True)]
    first = slots[0][:, -1:]  # (roll, pitch) of the first stop, the table there
    assert all(np.allclose(s, first, atol=1e-12, rtol=0) for s in slots[1:4])  # the stays
    assert np.abs(slots[4][:, -1:] - first).max() > D(1e-5)  # the next stop: another offset
