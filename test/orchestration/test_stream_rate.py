"""The arrival rate the gyro-rate guard judges: over seconds, from the first sample."""

import pytest

from nfs_ros.orchestration.run import RATE_HORIZON, StreamStats


def feed(stats: StreamStats, start: float, seconds: int, per_second: list[int]) -> float:
    """One diagnostics roll a second; ``per_second[k]`` samples arrive in second k."""
    t = start
    for k in range(seconds):
        stats.arrived(t + 0.5, per_second[k % len(per_second)])
        t += 1.0
        stats.roll_window(t)
    return t


def test_a_lossless_stream_read_late_then_caught_up_keeps_its_rate() -> None:
    stats = StreamStats(window_start=0.0)
    feed(stats, 0.0, 11, [1000, 1000, 750, 1250])  # ends on a late second (750 read)
    assert stats.rate_hz == pytest.approx(1000.0, rel=0.06)


def test_a_slow_stream_reads_slow() -> None:
    stats = StreamStats(window_start=0.0)
    feed(stats, 0.0, 12, [500])
    assert stats.rate_hz == pytest.approx(500.0, rel=0.01)


def test_the_rate_counts_from_the_first_sample() -> None:
    stats = StreamStats(window_start=0.0)
    for t in (1.0, 2.0, 3.0):
        stats.roll_window(t)  # subscribed, nothing yet
    assert stats.rate_hz == 0.0
    stats.arrived(3.0, 1)
    feed(stats, 3.0, 2, [1000])
    assert stats.rate_hz == pytest.approx(1000.0, rel=0.01)
    assert RATE_HORIZON >= 3.0  # long enough to average over a late second and its catch-up
