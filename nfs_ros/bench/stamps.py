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
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from typing import Any

import numpy as np

from nfs_ros.bench.drivers import ChainRecord, stream_through_driver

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
    }


def run(args: argparse.Namespace) -> int:
    """``./nfs bench stamps``."""
    record = stream_through_driver(
        args.duration,
        args.rate,
        clock_ppm=args.clock_ppm,
        during=_dropper(args.drops, args.seed),
    )
    result = analyse(record, args.rate)
    result["clock_ppm"] = args.clock_ppm
    result["drops_injected"] = args.drops
    result["targets_met"] = {
        f"spacing_jitter_max_us < {TARGET_JITTER_US}": result["spacing_jitter_max_us"]
        < TARGET_JITTER_US,
        "every gap detected": result["every_gap_detected"]
        and result["gaps_in_indices"] >= args.drops,
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(
        f"Sample stamps at {args.rate} Hz over {result['duration_s']:.0f} s, device clock "
        f"{args.clock_ppm:+.0f} ppm, {args.drops} frames dropped"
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
    ]  # fmt: skip
    for name, value in rows:
        print(f"  {name:<30} {value}")
    print(
        "targets: "
        + ", ".join(f"{k}: {'met' if v else 'MISSED'}" for k, v in result["targets_met"].items())
    )
    return 0
