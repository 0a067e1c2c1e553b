"""Sample times from a frame counter: gaps stay gaps, spacing stays even, the anchor follows."""

from __future__ import annotations

import itertools
import random
from collections.abc import Callable, Iterable

import pytest

from nfs_ros.protocols.sample_clock import (
    NO_STAMP,
    SampleClock,
    SampleClockConfig,
    WallClockMap,
)

RATE = 1000
PERIOD_NS = 1e9 / RATE * (1 + 60e-6)  # the device's crystal runs 60 ppm slow
LATENCY_NS = 400_000
T0 = 10**12


def _kvh_clock() -> SampleClock:
    return SampleClock(SampleClockConfig(rate_hz=RATE, counter_modulus=128))


def _stream(
    clock: SampleClock,
    frames: Iterable[tuple[int, float, int]],
    *,
    read_every_ns: float = 5e6,
    counter: bool = True,
    seed: int = 3,
    floor_jitter_ns: float = 0.0,
    stall: Callable[[float], float] | None = None,
    buffer_frames: int = 0,
) -> dict[int, int]:
    """Feed (index, sample time, counter) frames, read in chunks every ~``read_every_ns`` with a
    jittery latency; returns index -> stamp. ``floor_jitter_ns``: the latency's floor moves by up
    to that much every 0.5 s (a real pty's: its earliest arrival per second varies by ~100 µs).
    ``stall``: extra ns the reader sleeps after a read at that time (a loaded machine);
    ``buffer_frames``: the pty holds that many frames, the device drops what does not fit."""
    rng = random.Random(seed)
    floor, floor_until = 0.0, 0.0
    pending = sorted(frames, key=lambda f: f[1])
    stamps: dict[int, int] = {}
    read_at = pending[0][1] + LATENCY_NS
    i = 0
    while i < len(pending):
        read_at += read_every_ns * rng.uniform(0.5, 1.5) + (stall(read_at) if stall else 0.0)
        chunk, first = [], pending[i][0]
        while i < len(pending) and pending[i][1] + LATENCY_NS <= read_at:
            if not buffer_frames or pending[i][0] - first < buffer_frames:
                chunk.append(pending[i])
            i += 1
        if floor_jitter_ns and read_at > floor_until:
            floor, floor_until = rng.uniform(0.0, floor_jitter_ns), read_at + 5e8
        if chunk:
            arrival = round(read_at + floor + rng.expovariate(1 / 50_000))
            counters: list[int] | int = [c for _, _, c in chunk] if counter else len(chunk)
            stamped = clock.stamp(counters, arrival)
            stamps.update(zip((k for k, _, _ in chunk), stamped, strict=True))
    return stamps


def _frames(n: int, drop: Iterable[int] = (), period: float = PERIOD_NS) -> list:
    skip = set(drop)
    return [(k, T0 + k * period, k % 128) for k in range(n) if k not in skip]


def test_a_dropped_frame_leaves_a_gap_and_the_spacing_stays_even() -> None:
    clock = _kvh_clock()
    stamps = _stream(clock, _frames(20_000, drop=(15_000, 17_000, 17_001)))
    settled = sorted(k for k in stamps if k >= 10_000)  # the loop has converged
    steps = [(b - a, stamps[b] - stamps[a]) for a, b in itertools.pairwise(settled)]
    singles = [dt for dk, dt in steps if dk == 1]
    period = sorted(singles)[len(singles) // 2]
    assert period == pytest.approx(PERIOD_NS, abs=5)  # the crystal's error, learnt
    assert max(abs(dt - period) for dt in singles) < 1_000  # evenly spaced: < 1 µs
    gaps = [(dk, dt) for dk, dt in steps if dk > 1]
    assert [dk for dk, _ in gaps] == [2, 3]
    for dk, dt in gaps:
        assert dt == pytest.approx(dk * period, abs=1_000)  # a gap, not a shift
    assert (clock.gaps, clock.lost, clock.reanchors) == (2, 3, 0)
    ordered = [stamps[k] for k in sorted(stamps)]
    assert all(b > a for a, b in itertools.pairwise(ordered))  # from the start
    # anchored to the earliest arrivals: late by the link's least latency, never ahead
    late = [stamps[k] - (T0 + k * PERIOD_NS) for k in settled]
    # (the envelope's slope is learnt over seconds: its phase may lead the floor by ~20 µs)
    assert min(late) > LATENCY_NS - 30_000 and max(late) < LATENCY_NS + 150_000


def _assert_even(stamps: dict[int, int], period: float, after: int, slack_ppm: float) -> None:
    """From index ``after`` on, every spacing is its whole number of periods within the
    clock's slew (100 ppm) plus ``slack_ppm`` of a period: no step anywhere."""
    settled = sorted(k for k in stamps if k >= after)
    for a, b in itertools.pairwise(settled):
        spacing = stamps[b] - stamps[a]
        slack = (b - a) * period * (100 + slack_ppm) * 1e-6
        assert spacing == pytest.approx((b - a) * period, abs=slack)


def test_a_loaded_reader_never_moves_the_stamps_and_a_drop_stays_a_whole_period_gap() -> None:
    """What a pty under load gave the old loop: the reader sleeping 50-400 ms between reads
    (every arrival late by up to 0.4 s, 100 frames a chunk) during the acquisition and after.
    The acquisition's earliest arrival is then late by ms; later arrivals come before their
    stamps. The stamps may only slew back (the old loop stepped: a spacing 1.2 ms short)."""
    rate = 250
    period = 1e9 / rate
    clock = SampleClock(SampleClockConfig(rate_hz=rate, counter_modulus=128))
    t_quiet = T0 + 12e9

    def stall(t: float) -> float:
        return random.Random(int(t)).uniform(5e7, 4e8) if t < t_quiet else 0.0

    drops = (rate * 8, rate * 20)  # one dropped while loaded, one after
    stamps = _stream(clock, _frames(rate * 40, drop=drops, period=period), stall=stall)
    assert clock.locked and clock.reanchors == 0 and clock.overlapped == 0
    _assert_even(stamps, period, after=rate * 3, slack_ppm=150)
    assert (clock.gaps, clock.lost) == (2, 2)
    for k in drops:
        assert stamps[k + 1] - stamps[k - 1] == pytest.approx(2 * period, rel=1e-3)


def test_a_full_pty_chunk_with_a_drop_takes_the_alias_not_after_its_arrival() -> None:
    """At 1 kHz the counter's cycle is 128 ms. The reader sleeps 213 ms; the pty holds 113
    frames (4 kB), so the chunk it then reads is the 113 oldest, the last written 100 ms before
    the read, with a frame dropped among them. The alias nearest to the elapsed time makes that
    drop 129 frames (stamps 128 ms ahead of their arrival, then a step back); the only alias
    whose stamps are not after the arrival is the one frame."""
    clock = _kvh_clock()
    stall_at = T0 + 6e9

    def stall(t: float) -> float:
        return 2.13e8 if stall_at <= t < stall_at + 5e6 else 0.0

    frames = _frames(12_000, drop=(6_050,))
    stamps = _stream(clock, frames, stall=stall, buffer_frames=113, read_every_ns=5e6)
    assert clock.reanchors == 0 and clock.overlapped == 0
    assert clock.gaps == 2  # the drop, and the frames the full pty lost
    assert clock.lost == 10_000 + 2_000 - len(stamps)
    _assert_even(stamps, PERIOD_NS, after=3_000, slack_ppm=50)


def test_a_wandering_latency_floor_is_tracked_without_a_step() -> None:
    """The period learnt in the 1-s acquisition is off by ~100 ppm on such a link: more than the
    phase slew's bound. The loop must still trim it (it once froze the trim while the slew
    saturated, ran ahead and re-anchored: a step back, a dropped frame's gap swallowed)."""
    rate, seconds = 250, 60
    period = 1e9 / rate * (1 + 60e-6)
    clock = SampleClock(SampleClockConfig(rate_hz=rate, counter_modulus=128))
    drops = range(rate * 10, rate * seconds, rate * 3)
    frames = _frames(rate * seconds, drop=drops, period=period)
    stamps = _stream(clock, frames, floor_jitter_ns=300_000, seed=5)
    assert clock.reanchors == 0 and clock.overlapped == 0
    assert clock.drift_ppm == pytest.approx(60, abs=25)
    settled = sorted(k for k in stamps if k >= rate * 3)  # after the 2-s acquisition
    for a, b in itertools.pairwise(settled):
        # the slew: at most 100 ppm of a period (0.4 µs at 250 Hz), a period trim far less
        assert stamps[b] - stamps[a] == pytest.approx((b - a) * period, abs=1_000 + 5e-4 * period)


def test_an_outage_longer_than_the_counter_cycle_keeps_its_length() -> None:
    clock = _kvh_clock()
    stamps = _stream(clock, _frames(8000, drop=range(5000, 5300)))  # the counter alone: 44
    assert (stamps[5300] - stamps[4999]) / PERIOD_NS == pytest.approx(301, abs=0.05)
    assert clock.lost == 300


def test_without_a_counter_a_missing_report_is_a_gap_from_the_elapsed_time() -> None:
    period = 2e8 * (1 + 60e-6)  # 5 Hz, one report per read
    clock = SampleClock(SampleClockConfig(rate_hz=5, window_s=4.0))
    stamps = _stream(
        clock, _frames(200, drop=(150,), period=period), read_every_ns=2e7, counter=False
    )
    assert (stamps[151] - stamps[149]) / period == pytest.approx(2, abs=0.02)
    assert (stamps[149] - stamps[148]) / period == pytest.approx(1, abs=0.01)
    assert clock.gaps == 1


def test_a_device_that_restarts_its_counter_makes_the_clock_reanchor() -> None:
    """Unannounced (the driver resets the clock on the KVH's power-up marker): the counter's
    alias is then wrong by up to a cycle, behind the arrivals, and 30 windows later the clock
    steps; a silence alone is no reason (the reader may have been starved)."""
    clock = _kvh_clock()
    before = _frames(6000)
    # a power cycle: 2.0173 s of silence, then the counter starts again from 0
    restart = T0 + 6000 * PERIOD_NS + 2.0173e9
    after = [(6000 + k, restart + k * PERIOD_NS, k % 128) for k in range(40_000)]
    stamps = _stream(clock, before + after)
    assert clock.reanchors == 1
    given = [stamps[k] for k in sorted(stamps) if stamps[k] != NO_STAMP]
    assert all(b > a for a, b in itertools.pairwise(given))
    assert min(b - a for a, b in itertools.pairwise(given)) > 0.5 * PERIOD_NS  # none
    # squeezed together: what overlaps the stamps already given is dropped (and counted)
    assert clock.overlapped == sum(1 for v in stamps.values() if v == NO_STAMP)
    late = [stamps[k] - t for k, t, _ in after[35_000:]]  # slewed (<= 100 ppm) or stepped
    assert min(late) > LATENCY_NS - 50_000 and max(late) < LATENCY_NS + 150_000


def test_wall_clock_map_follows_a_step_and_ignores_a_preempted_reading() -> None:
    wall = WallClockMap()
    wall.observe(1_000, 5_000_001_000, 1_000)
    assert wall.to_wall([2_000]) == [5_000_002_000]
    wall.observe(10_000, 5_005_010_000, 9_000_000)  # preempted between the reads: ignored
    assert wall.to_wall([2_000]) == [5_000_002_000] and wall.steps == 0
    for t in (20_000, 30_000):  # the clock was set 1 s ahead: seen twice, applied
        wall.observe(t, 6_000_000_000 + t, t)
    assert wall.to_wall([2_000]) == [6_000_002_000] and wall.steps == 1
