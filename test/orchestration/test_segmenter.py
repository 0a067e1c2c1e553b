"""The dwell-segmentation rule: same dwells whatever order the streams arrive in."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from nfs_ros.core.guards import DisturbanceRule
from nfs_ros.core.segmenter import DwellSegmenter, SegmentationError
from nfs_ros.core.types import JOINT_AT_REST, JOINT_IN_MOTION, joint_motion

SETTLE = 0.5


def schedule() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Joint states at 20 Hz: 0 rad for 6 s, a 1 s move, π for 6 s, a 0.3 s pause, home."""
    t_joint = np.arange(0.0, 16.0, 0.05)
    angle = np.zeros_like(t_joint)
    moving = (t_joint > 6.0) & (t_joint < 7.0)
    angle[moving] = (t_joint[moving] - 6.0) * math.pi
    angle[(t_joint >= 7.0) & (t_joint < 13.0)] = math.pi
    angle[(t_joint >= 13.0) & (t_joint < 13.3)] = 2.0  # a short stop, not a dwell
    angle[t_joint >= 13.3] = 0.0
    t_rate = np.arange(0.003, 16.0, 0.01)
    rng = np.random.default_rng(7)
    rate = np.where(np.interp(t_rate, t_joint, angle) > 1.5, -1e-5, 1e-5)
    rate = rate + rng.normal(0.0, 1e-6, t_rate.size)
    return t_joint, angle, t_rate, rate


def replay_order(segmenter: DwellSegmenter) -> None:
    t_joint, angle, t_rate, rate = schedule()
    for t, a in zip(t_joint, angle, strict=True):
        segmenter.feed_joint(float(t), float(a))
    segmenter.feed_rates(t_rate, rate)
    segmenter.close()


def test_dwells_follow_the_rule() -> None:
    segmenter = DwellSegmenter(settle_time=SETTLE, min_dwell=1.0)
    replay_order(segmenter)
    dwells = segmenter.dwells
    assert [round(d.angle, 6) for d in dwells] == [0.0, round(math.pi, 6), 0.0]
    first, second, last = dwells
    assert first.t_start >= 0.0 + SETTLE and first.t_end <= 6.0
    assert second.t_start >= 7.0 + SETTLE and second.t_end <= 12.95 + 1e-9
    assert last.t_start >= 13.3 + SETTLE
    assert first.mean_rate == pytest.approx(1e-5, abs=3e-7)
    assert second.mean_rate == pytest.approx(-1e-5, abs=3e-7)
    # The 0.3 s stop at 2 rad is not a dwell.
    assert all(abs(d.angle - 2.0) > 1e-3 for d in dwells)


def test_live_arrival_order_gives_identical_dwells() -> None:
    """Rates arriving before the joint states that cover them (live) change nothing."""
    t_joint, angle, t_rate, rate = schedule()
    reference = DwellSegmenter(settle_time=SETTLE)
    replay_order(reference)

    live = DwellSegmenter(settle_time=SETTLE)
    rng = random.Random(3)

    def arrivals(stamps: np.ndarray, max_latency: float) -> list[float]:
        # Random latency, but one publisher's messages stay in order (DDS reliable, one writer).
        out, last = [], -math.inf
        for t in stamps:
            last = max(last, float(t) + rng.uniform(0.0, max_latency))
            out.append(last)
        return out

    # Joint states reach the orchestrator up to 80 ms late, gyro samples up to 5 ms late.
    events = [
        (arrive, 0, float(t), float(a))
        for arrive, t, a in zip(arrivals(t_joint, 0.08), t_joint, angle, strict=True)
    ]
    events += [
        (arrive, 1, float(t), float(r))
        for arrive, t, r in zip(arrivals(t_rate, 0.005), t_rate, rate, strict=True)
    ]
    for _, kind, t, value in sorted(events):
        if kind == 0:
            live.feed_joint(t, value)
        else:
            live.feed_rate(t, value)
    live.close()
    assert len(live.dwells) == len(reference.dwells) == 3
    assert live.dwells == reference.dwells  # bit for bit


RULE = DisturbanceRule(
    chunk_time=0.5, threshold_sigma=6.0, arw=0.0, bias_instability=0.0,
    tilt_change=math.radians(0.02),
)  # fmt: skip


@pytest.mark.parametrize(
    ("settle_from_data", "bumped"), [(False, False), (True, False), (False, True), (True, True)]
)
def test_chunks_of_any_size_give_the_same_bits(settle_from_data: bool, bumped: bool) -> None:
    """The orchestrator's batches (any size, before or after their joint states) and a whole
    bag at once go through the same code to the same dwells, to the last bit; ``bumped``: with
    a rate bump in the first dwell and a tilt shove in the second, cut out the same way."""
    t_joint, angle, t_rate, rate = schedule()
    tilt_t = np.arange(0.01, 16.0, 0.1)
    roll = 1e-3 + 1e-6 * np.random.default_rng(2).standard_normal(tilt_t.size)
    rule = RULE if bumped else None
    if bumped:
        rate = rate + np.where((t_rate > 3.0) & (t_rate < 3.2), 1e-4, 0.0)
        roll = roll + np.where((tilt_t > 9.0) & (tilt_t < 9.5), 1e-3, 0.0)
    kw = {"settle_from_data": settle_from_data, "noise_after_settle_window": settle_from_data}
    whole = DwellSegmenter(settle_time=SETTLE, disturbance=rule, **kw)
    whole.feed_joints(t_joint, angle)
    whole.feed_tilts(tilt_t, roll, -roll)
    whole.feed_rates(t_rate, rate)
    whole.close()
    rng = np.random.default_rng(5)
    live = DwellSegmenter(settle_time=SETTLE, disturbance=rule, **kw)
    i = j = k = 0
    while i < t_joint.size:  # joint states one by one; samples in random batches around them
        live.feed_joint(float(t_joint[i]), float(angle[i]))
        i += 1
        n = int(rng.integers(0, 12))
        end = min(t_rate.size, int(np.searchsorted(t_rate, t_joint[i - 1] + 0.03)), j + n)
        live.feed_rates(t_rate[j:end], rate[j:end])
        j = end
        while k < tilt_t.size and tilt_t[k] <= t_joint[i - 1] + 0.05:
            live.feed_tilt(float(tilt_t[k]), float(roll[k]), float(-roll[k]))
            k += 1
    live.feed_rates(t_rate[j:], rate[j:])
    live.close()
    assert len(whole.dwells) == 3
    assert live.dwells == whole.dwells
    if bumped:
        first, second, _ = whole.dwells
        # cut: the chunk of each disturbance and one either side, the dwell in two parts
        assert (first.parts, second.parts) == (2, 2)
        assert first.cut_time == pytest.approx(1.5, abs=0.02)
        assert second.cut_time == pytest.approx(1.5, abs=0.02)
        assert first.mean_rate == pytest.approx(1e-5, abs=3e-7)  # the bump is not in it
        # the fixed settle of 0.5 s; from the data this synthetic quiet rate counts at once
        counted = 5.5 if not settle_from_data else 6.0
        assert first.duration == pytest.approx(counted - 1.5, abs=0.02)
        # the error model's span: the counted length, centred on the samples' mean stamp
        kept = (t_rate >= first.t_start) & (t_rate <= first.t_end)
        kept &= (t_rate < 2.5) | (t_rate >= 4.0)
        assert np.mean(t_rate[kept]) == pytest.approx(first.t_mid, abs=0.01)
        assert first.span[1] - first.span[0] == pytest.approx(first.duration)


def test_open_dwell_duration_grows_then_resets_on_move() -> None:
    segmenter = DwellSegmenter(settle_time=SETTLE)
    for k in range(41):
        t = k * 0.05
        segmenter.feed_joint(t, 0.0)
    for k in range(200):
        segmenter.feed_rate(k * 0.01, 0.0)
    assert segmenter.open_dwell_duration == pytest.approx(2.0 - SETTLE, abs=0.02)
    assert segmenter.open_angle == 0.0
    segmenter.feed_joint(2.05, 0.3)
    assert segmenter.open_dwell_duration == 0.0


def test_uncovered_gyro_samples_show_how_far_the_open_dwell_has_come() -> None:
    segmenter = DwellSegmenter(settle_time=SETTLE)
    for k in range(41):  # joint states to 2.0 s, gyro samples to 2.29 s
        segmenter.feed_joint(k * 0.05, 0.0)
    segmenter.feed_rates(np.arange(0, 230) * 0.01, np.zeros(230))
    assert segmenter.open_dwell_duration == pytest.approx(2.0 - SETTLE, abs=0.02)
    assert segmenter.open_dwell_uncovered == pytest.approx(0.29, abs=1e-9)
    segmenter.feed_joint(2.3, 0.0)  # now covered: counted, none left over
    assert segmenter.open_dwell_duration == pytest.approx(2.3 - SETTLE, abs=0.02)
    assert segmenter.open_dwell_uncovered == 0.0
    segmenter.feed_joint(2.35, 0.3)  # a move: no open dwell
    assert segmenter.open_dwell_uncovered == 0.0


def test_a_dwell_is_final_once_the_evenly_spaced_tilt_stream_has_no_report_left_in_it() -> None:
    """5 Hz reports at 0.0, 0.2, ...: a dwell ending at 4.05 s or 4.15 s has its last one at 4.0,
    the next is due at 4.2: final at once, not on the 4.2 report; one ending at 4.19 (within the
    margin left for a stamp off the grid) waits for it."""
    for end, final_early in ((4.05, True), (4.15, True), (4.19, False)):
        segmenter = DwellSegmenter(settle_time=SETTLE)
        for k in range(round(end / 0.01) + 1):
            segmenter.feed_joint(k * 0.01, 0.0)
        segmenter.feed_tilts(np.arange(0, 21) * 0.2, np.zeros(21), np.full(21, 0.002))
        segmenter.feed_rates(np.arange(0, 430) * 0.01, np.zeros(430))
        segmenter.close(wait_for_streams=True)
        assert len(segmenter.dwells) == (1 if final_early else 0), end
        segmenter.feed_tilt(4.2, 0.0, 0.5)  # past the end either way: never counted
        (dwell,) = segmenter.dwells
        assert dwell.pitch == pytest.approx(0.002)


def test_tilt_is_averaged_over_the_same_window() -> None:
    segmenter = DwellSegmenter(settle_time=SETTLE)
    for k in range(101):
        segmenter.feed_joint(k * 0.05, 0.0)
    for k in range(50):
        t = k * 0.1
        # the tilt during settling is off (the table still rings); it must not count
        segmenter.feed_tilt(t, 0.01, 0.5 if t < SETTLE else 0.002)
    segmenter.feed_rates(np.arange(0, 5, 0.01), np.zeros(500))
    segmenter.close()
    (dwell,) = segmenter.dwells
    assert dwell.pitch == pytest.approx(0.002)
    assert dwell.roll == pytest.approx(0.01)


def test_stalled_turntable_stream_is_an_error() -> None:
    segmenter = DwellSegmenter(settle_time=SETTLE, max_pending=100)
    segmenter.feed_joint(0.0, 0.0)
    with pytest.raises(SegmentationError, match="stalled"):
        for k in range(1, 200):
            segmenter.feed_rate(k * 0.01, 0.0)


def test_jitter_within_tolerance_keeps_one_segment() -> None:
    segmenter = DwellSegmenter(settle_time=SETTLE, tolerance=1e-4)
    for k in range(101):
        segmenter.feed_joint(k * 0.05, 5e-5 * (k % 2))
    segmenter.feed_rates(np.arange(0, 5, 0.01), np.zeros(500))
    segmenter.close()
    assert len(segmenter.dwells) == 1


def test_non_finite_joint_state_is_refused() -> None:
    segmenter = DwellSegmenter(settle_time=SETTLE)
    with pytest.raises(SegmentationError, match="non-finite"):
        segmenter.feed_joint(0.0, math.nan)


def _stop_and_go(
    motions: tuple[int, int, int],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A stop after a move (0.2 s busy settling, then idle at 20 Hz), the move's command at 4.0
    s (the still state stamped there), its first poll 3 ms in: 0.81e-3 deg moved at 180
    deg/s², inside the 1e-3 deg tolerance; then polls every 10 ms as it accelerates. The
    motions are those of the states settling, still and moving (a real stage's BUSY/IDLE)."""
    settling, still, moving = motions
    acc = math.radians(180.0)
    t_joint = np.concatenate((np.arange(0.0, 4.0, 0.05), [4.0], 4.003 + np.arange(20) * 0.01))
    since = np.clip(t_joint - 4.0, 0.0, None)
    angle = 0.5 * acc * since**2
    motion = np.where(t_joint < 0.2, settling, np.where(t_joint <= 4.0, still, moving))
    t_rate = np.arange(0.0, 4.2, 0.001)
    # the jolt of the move's start, which the horizontal sensitive axis senses (its turn only
    # through the elevation misalignment): any rate after the command marks counted motion
    rate = 1e-5 + acc * np.clip(t_rate - 4.0, 0.0, None)
    return t_joint, angle, motion, t_rate, rate


@pytest.mark.parametrize("arrival", ["replay", "live"])
def test_a_dwell_ends_on_the_last_idle_state_before_a_move_inside_the_tolerance(
    arrival: str,
) -> None:
    """The controller's BUSY after IDLE (the JointState velocity's motion) ends the dwell on
    the still state however little the first poll of the move shows; the dwell still starts at
    the first still state though the controller settles BUSY there. By the angle alone the
    dwell would run to 4.003 s and count the 3 ms of motion (0.81e-3 deg of turn, and whatever
    its start shook the platform by: here a rate the gyro senses from the command on)."""
    t_joint, angle, motion, t_rate, rate = _stop_and_go(
        (JOINT_IN_MOTION, JOINT_AT_REST, JOINT_IN_MOTION)
    )
    segmenter = DwellSegmenter(settle_time=0.3, tolerance=math.radians(1e-3))
    if arrival == "replay":
        segmenter.feed_joints(t_joint, angle, motion)
    else:
        for t, a, m in zip(t_joint.tolist(), angle.tolist(), motion.tolist(), strict=True):
            segmenter.feed_joint(t, a, m)
            segmenter.feed_rates(*(x[(t_rate > t - 0.05) & (t_rate <= t)] for x in (t_rate, rate)))
    if arrival == "replay":
        segmenter.feed_rates(t_rate, rate)
    segmenter.close()
    (dwell,) = segmenter.dwells
    assert dwell.t_start == pytest.approx(0.3) and dwell.t_end <= 4.0 + 1e-12
    assert dwell.mean_rate == pytest.approx(1e-5, rel=1e-9)
    # by the angle alone (no velocity in the joint states): the old rule, motion counted
    plain = DwellSegmenter(settle_time=0.3, tolerance=math.radians(1e-3))
    plain.feed_joints(t_joint, angle)
    plain.feed_rates(t_rate, rate)
    plain.close()
    assert plain.dwells[0].t_end > 4.002 and plain.dwells[0].mean_rate > 1.01e-5


def test_another_drivers_dithering_velocity_does_not_cut_a_dwell() -> None:
    """A driver that differentiates its encoder publishes 0.0 at rest and a finite velocity
    when the servo holding the table dithers by a count (inside the tolerance): that is no
    move (only NaN, the turntable's BUSY, says one began), so one stop stays one dwell."""
    t_joint = np.arange(0.0, 20.0, 0.01)
    count = math.radians(2e-4)
    dither = np.isin(np.arange(t_joint.size), [300, 700, 1000, 1300, 1600, 1900])
    angle = np.where(dither, count, 0.0)
    velocity = np.where(dither, count / 0.01, 0.0)
    motion = np.array([joint_motion(float(v)) for v in velocity])
    segmenter = DwellSegmenter(settle_time=0.3, tolerance=math.radians(1e-3))
    segmenter.feed_joints(t_joint, angle, motion)
    t_rate = np.arange(0.0, 20.0, 0.001)
    segmenter.feed_rates(t_rate, np.full(t_rate.size, 1e-5))
    segmenter.close()
    assert [(d.t_start, d.t_end) for d in segmenter.dwells] == [
        (pytest.approx(0.3), pytest.approx(t_joint[-1]))
    ]


def test_a_move_commanded_while_the_controller_settles_falls_back_to_the_angle() -> None:
    """No IDLE state before the move (commanded while still BUSY from the arrival): no edge,
    the angle rule ends the dwell; and a dwell all at rest is not cut anywhere."""
    t_joint, angle, motion, t_rate, rate = _stop_and_go(
        (JOINT_IN_MOTION, JOINT_IN_MOTION, JOINT_IN_MOTION)
    )
    segmenter = DwellSegmenter(settle_time=0.3, tolerance=math.radians(1e-3))
    segmenter.feed_joints(t_joint, angle, motion)
    segmenter.feed_rates(t_rate, rate)
    segmenter.close()
    assert [d.t_end for d in segmenter.dwells] == [pytest.approx(4.003)]
    resting = DwellSegmenter(settle_time=0.3, tolerance=math.radians(1e-3))
    resting.feed_joints(t_joint[:81], angle[:81], np.full(81, JOINT_AT_REST))
    resting.feed_rates(t_rate[t_rate <= 4.0], rate[t_rate <= 4.0])
    resting.close()
    assert [(d.t_start, d.t_end) for d in resting.dwells] == [
        (pytest.approx(0.3), pytest.approx(4.0))
    ]
