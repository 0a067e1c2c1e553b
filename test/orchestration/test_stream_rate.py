"""The rate the gyro-rate guard judges: the samples' own rate over seconds, not arrival bursts."""

import pytest

from nfs_ros.orchestration.run import StreamStats


def feed(stats: StreamStats, rate_hz: float, arrivals: list[int], stamped: bool) -> None:
    """One diagnostics roll a second; ``arrivals[k]`` samples are delivered in second k
    (a starved reader delivers few, then catches up); their stamps run at ``rate_hz``."""
    delivered = 0
    for k, count in enumerate(arrivals):
        delivered += count
        now = k + 0.5
        stats.arrived(now, count, delivered / rate_hz if stamped else None)
        stats.roll_window(k + 1.0)


def test_a_lossless_stream_delivered_late_keeps_its_rate() -> None:
    stats = StreamStats()
    # 11 s of a 1 kHz stream, the last 5 s delivered late: 650 samples a second
    feed(stats, 1000.0, [1000] * 6 + [650] * 5, stamped=True)
    assert stats.rate_hz == pytest.approx(1000.0, rel=1e-9)
    arrival = StreamStats()
    feed(arrival, 1000.0, [1000] * 6 + [650] * 5, stamped=False)
    assert arrival.rate_hz == pytest.approx(650.0, rel=0.01)  # what the guard used to judge


def test_a_device_at_the_wrong_rate_reads_that_rate() -> None:
    stats = StreamStats()
    feed(stats, 500.0, [500] * 8, stamped=True)
    assert stats.rate_hz == pytest.approx(500.0, rel=1e-9)


def test_the_first_samples_only_start_the_clock() -> None:
    stats = StreamStats()
    stats.roll_window(1.0)  # subscribed, nothing yet
    assert stats.rate_hz == 0.0
    feed(stats, 1000.0, [300, 1000], stamped=True)  # a backlog first, then the stream
    assert stats.rate_hz == pytest.approx(1000.0, rel=1e-9)
