"""``./nfs bench stamps``: the gyro driver's sample times over a long 1 kHz recording.

The chain of ``./nfs bench drivers`` (simulated KVH on a pty -> gyro_driver process -> subscriber
process), with a device crystal off by ``--clock-ppm`` and ``--drops`` single frames dropped by the
device at random moments (their sequence numbers used, the bytes never written). The simulated
device sends the frame index as the rate, so every received message is matched to its true
sample time (the device's schedule). Measured:

- spacing jitter: stamp differences between consecutive frames, against their median (the
  estimated period), over the whole window;
- gaps: where the stamps alone show a gap (a difference above 1.5 periods), against the frames
  that are really missing (their index never arrived);
- anchoring: the stamp minus the true sample time (the link's latency the stamp carries), its
  range and its trend over the window (the drift the clock model leaves), and the period error
  against the device's true period;
- the reference: the same statistics for the subscriber's receive times (what an arrival-time
  stamp would be).

On a loaded machine the simulated device itself is starved (its frames leave late, which no real
device does), so the run also reports how late the device wrote; ``--offline`` runs the same
analysis on the clock alone, fed by a modelled link (latency floor 0.4 ms, reads every 2.5-7.5 ms,
0.5 % of reads stalled by ~50 ms with a 4 kB pty buffer that drops what does not fit).
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from typing import Any

import numpy as np

from nfs_ros.bench.drivers import ChainRecord, stream_through_driver
from nfs_ros.protocols import kvh
from nfs_ros.protocols.sample_clock import SampleClock, SampleClockConfig

TARGET_JITTER_US = 1.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``./nfs bench stamps``."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--duration", type=float, default=600.0, help="s of 1 kHz recording")
    parser.add_argument("--rate", type=int, default=1000, help="gyro data rate, Hz")
    parser.add_argument("--drops", type=int, default=20, help="frames the device drops")
    parser.add_argument(
        "--clock-ppm", type=float, default=40.0, help="the device crystal's rate error, ppm"
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument(
        "--offline", action="store_true", help="the clock alone over a modelled link"
    )


def _dropper(drops: int, seed: int) -> Any:
    """A ``during`` hook: drop one frame at each of ``drops`` random moments of the window."""

    def during(gyro: Any, duration: float) -> None:
        rng = np.random.default_rng(seed)
        # at least 2 s apart, none in the first or last 5 s of the window
        moments = np.sort(rng.uniform(5.0, max(6.0, duration - 5.0), drops))
        t0 = time.monotonic()
        stop = threading.Event()
        for m in moments:
            stop.wait(max(0.0, t0 + m - time.monotonic()))
            gyro.drop_frames(1)
        stop.wait(max(0.0, t0 + duration - time.monotonic()))

    return during


def offline_record(duration: float, rate: int, clock_ppm: float, drops: int, seed: int) -> Any:
    """The sample clock alone, fed by a modelled serial link (see the module's docstring)."""
    rng = np.random.default_rng(seed)
    n = int(duration * rate)
    period = 1e9 / rate * (1 + clock_ppm * 1e-6)
    t0 = 1e12
    sample = t0 + np.arange(n) * period
    lost = np.zeros(n, dtype=bool)
    lost[rng.choice(np.arange(rate * 5, n - rate * 5), drops, replace=False)] = True
    buffer_frames = 4096 // kvh.FRAME_LEN
    clock = SampleClock(SampleClockConfig(rate_hz=rate, counter_modulus=kvh.SEQUENCE_MODULUS))
    latency = 0.4e6
    readable = sample + latency  # when each frame can first be read
    index, stamps, received = [], [], []
    k, read_at = 0, t0 + latency
    while k < n:
        read_at += 5e6 * rng.uniform(0.5, 1.5)
        if rng.random() < 0.005:
            read_at += rng.exponential(50e6)
        j = int(np.searchsorted(readable, read_at))
        if j - k > buffer_frames:  # the pty was full: the device dropped what did not fit
            lost[k + buffer_frames : j] = True
        chunk = [i for i in range(k, j) if not lost[i]]
        k = j
        if not chunk:
            continue
        arrival = int(read_at + rng.exponential(50e3))
        index += chunk
        stamps += clock.stamp([i % kvh.SEQUENCE_MODULUS for i in chunk], arrival)
        received += [arrival / 1e9] * len(chunk)
    first = rate * 5  # as the end-to-end run: the first 5 s are start-up
    return ChainRecord(
        first_index=first,
        last_index=n,
        window_s=duration - 5.0,
        driver_cpu_s=0.0,
        device_dropped_bytes=0,
        device_blocked_writes=0,
        device_max_block_s=0.0,
        index=np.array(index, dtype=np.int64),
        received=np.array(received),
        stamp_ns=np.array(stamps, dtype=np.int64),
        write_log={},
        schedule_log=[(0, t0 / 1e9, period / 1e9)],
        wall_minus_monotonic_ns=0,
    )


def _true_sample_times(r: ChainRecord, index: np.ndarray) -> np.ndarray:
    """Monotonic s of each frame's sample, from the device's schedule log."""
    log = np.array(r.schedule_log, dtype=np.float64)
    first, start, period = log[:, 0], log[:, 1], log[:, 2]
    burst = np.searchsorted(first, index, side="right") - 1
    return start[burst] + (index - first[burst]) * period[burst]


def analyse(r: ChainRecord, rate: int) -> dict[str, Any]:
    """The figures of one recording."""
    window = (r.index >= r.first_index) & (r.index < r.last_index)
    order = np.argsort(r.index[window], kind="stable")
    index = r.index[window][order]
    stamp = r.stamp_ns[window][order]
    received = r.received[window][order]
    step_index = np.diff(index)
    step_ns = np.diff(stamp).astype(np.float64)
    single = step_index == 1
    period_ns = float(np.median(step_ns[single]))
    dev = step_ns[single] - period_ns
    missing = np.setdiff1d(np.arange(r.first_index, r.last_index), index)
    # gaps as the stamps show them, and as the indices do
    stamp_gaps = np.flatnonzero(step_ns > 1.5 * period_ns)
    index_gaps = np.flatnonzero(step_index > 1)
    detected = bool(np.array_equal(stamp_gaps, index_gaps))
    gap_periods = np.rint(step_ns[index_gaps] / period_ns).astype(np.int64)
    gap_lengths_match = bool(np.array_equal(gap_periods, step_index[index_gaps]))
    # anchoring against the truth
    truth_s = _true_sample_times(r, index)
    latency_us = (stamp - r.wall_minus_monotonic_ns - np.rint(truth_s * 1e9)) / 1e3
    t_rel = truth_s - truth_s[0]
    trend_us = float(np.polyfit(t_rel, latency_us, 1)[0] * t_rel[-1]) if t_rel[-1] > 0 else 0.0
    true_period_ns = 1e9 * float(np.median(np.diff(truth_s)[single]))
    recv_dev = np.diff(received)[single] * 1e9 - period_ns
    dup = int(window.sum() - np.unique(index).size)
    written = np.array([r.write_log.get(int(i), np.nan) for i in index]) if r.write_log else None
    late_ms = (written - truth_s) * 1e3 if written is not None else np.zeros(1)
    return {
        "rate_hz": rate,
        "duration_s": r.window_s,
        "frames_in_window": int(r.last_index - r.first_index),
        "frames_received": int(index.size),
        "duplicates": dup,
        "missing_frames": int(missing.size),
        "gaps_in_indices": int(index_gaps.size),
        "gaps_in_stamps": int(stamp_gaps.size),
        "every_gap_detected": detected,
        "gap_lengths_match": gap_lengths_match,
        "period_ns": period_ns,
        "period_error_ppm": (period_ns / true_period_ns - 1.0) * 1e6,
        "spacing_jitter_max_us": float(np.max(np.abs(dev)) / 1e3),
        "spacing_jitter_std_us": float(np.std(dev) / 1e3),
        "stamp_minus_sample_min_us": float(latency_us.min()),
        "stamp_minus_sample_max_us": float(latency_us.max()),
        "stamp_minus_sample_trend_us": trend_us,
        "reference_arrival_jitter_max_us": float(np.max(np.abs(recv_dev)) / 1e3),
        "reference_arrival_jitter_std_us": float(np.std(recv_dev) / 1e3),
        "device_write_late_p99_ms": float(np.nanpercentile(late_ms, 99)),
        "device_write_late_max_ms": float(np.nanmax(late_ms)),
    }


def run(args: argparse.Namespace) -> int:
    """``./nfs bench stamps``."""
    if args.offline:
        record = offline_record(
            args.duration + 5.0, args.rate, args.clock_ppm, args.drops, args.seed
        )
    else:
        record = stream_through_driver(
            args.duration,
            args.rate,
            clock_ppm=args.clock_ppm,
            during=_dropper(args.drops, args.seed),
        )
    result = analyse(record, args.rate)
    result["mode"] = "offline (modelled link)" if args.offline else "end to end"
    result["clock_ppm"] = args.clock_ppm
    result["drops_injected"] = args.drops
    result["targets_met"] = {
        f"spacing_jitter_max_us < {TARGET_JITTER_US}": result["spacing_jitter_max_us"]
        < TARGET_JITTER_US,
        "every gap detected": result["every_gap_detected"]
        and result["gap_lengths_match"]
        and result["gaps_in_indices"] >= args.drops,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"Sample stamps ({result['mode']}) at {args.rate} Hz over {result['duration_s']:.0f} s, "
        f"device clock {args.clock_ppm:+.0f} ppm, {args.drops} frames dropped"
    )
    rows = [
        ("frames in window / received", f"{result['frames_in_window']:,} / "
         f"{result['frames_received']:,}"),
        ("missing frames (truth)", f"{result['missing_frames']}"),
        ("gaps: indices / stamps", f"{result['gaps_in_indices']} / {result['gaps_in_stamps']}"
         f"  (every gap detected: {result['every_gap_detected']}, lengths match: "
         f"{result['gap_lengths_match']})"),
        ("spacing jitter max / std", f"{result['spacing_jitter_max_us']:.3f} / "
         f"{result['spacing_jitter_std_us']:.3f} µs   (target max < {TARGET_JITTER_US} µs)"),
        ("  arrival times (reference)", f"{result['reference_arrival_jitter_max_us']:.0f} / "
         f"{result['reference_arrival_jitter_std_us']:.0f} µs"),
        ("period error vs device", f"{result['period_error_ppm']:+.2f} ppm"),
        ("stamp - true sample time", f"{result['stamp_minus_sample_min_us']:.0f} .. "
         f"{result['stamp_minus_sample_max_us']:.0f} µs, trend "
         f"{result['stamp_minus_sample_trend_us']:+.1f} µs over the window"),
        ("simulated device wrote late", f"p99 {result['device_write_late_p99_ms']:.1f} ms, max "
         f"{result['device_write_late_max_ms']:.1f} ms   (the machine's load; 0 on hardware)"),
    ]  # fmt: skip
    for name, value in rows:
        print(f"  {name:<30} {value}")
    print(
        "targets: "
        + ", ".join(f"{k}: {'met' if v else 'MISSED'}" for k, v in result["targets_met"].items())
    )
    return 0
