"""`./nfs bench allan`: overlapping Allan deviation speed and peak memory vs allantools.

Both run on the same array in the same process: octave τ, rate data. Time is wall clock of one
call (best of ``--repeat``); peak memory is the largest traced allocation above the input during a
separate call under tracemalloc (numpy reports its buffers to it). Targets (issue 6): at least 2×
faster than allantools.oadev, peak at most 3× the input array, agreement within 1e-9 relative.
"""

from __future__ import annotations

import argparse
import json
import math
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core import allan
from nfs_ros.errors import ConfigError

RATE_HZ = 1000.0
TARGET_SPEEDUP = 2.0
TARGET_PEAK_RATIO = 3.0
TARGET_AGREEMENT = 1e-9


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `./nfs bench allan`."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--samples", type=int, default=10_000_000, help="default 1e7 (2.8 h)")
    parser.add_argument("--repeat", type=int, default=3, help="timed calls each (best kept)")
    parser.add_argument("--seed", type=int, default=1)


def gyro_record(n: int, seed: int) -> NDArray[np.float64]:
    """KVH-class static record at 1 kHz: bias + ARW 0.012 °/√h + RRW, rad/s (cheap to make)."""
    rng = np.random.default_rng(seed)
    arw = math.radians(0.012) / 60.0
    rrw = math.radians(0.05) / 3600.0 / 60.0
    y = rng.standard_normal(n)
    y *= arw * math.sqrt(RATE_HZ)
    walk = rng.standard_normal(n)
    walk *= rrw / math.sqrt(RATE_HZ)
    np.cumsum(walk, out=walk)
    y += walk
    del walk
    y += 3.0e-5  # bias plus Earth rate component
    return y


def _measure(
    fn: Callable[[], NDArray[np.float64]], repeat: int
) -> tuple[NDArray[np.float64], float, int]:
    best = math.inf
    result = fn()
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return result, best, peak


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print a table or JSON."""
    if args.samples < 1000 or args.repeat < 1:
        raise ConfigError("--samples must be >= 1000 and --repeat >= 1")
    try:
        import allantools
    except ImportError as exc:
        raise ConfigError("bench allan needs allantools (pip install allantools)") from exc
    y = gyro_record(args.samples, args.seed)
    m = allan.averaging_factors(y.size, "octave")
    taus = m / RATE_HZ

    def ours() -> NDArray[np.float64]:
        return allan.oadev(y, RATE_HZ, taus="octave")[1]

    def theirs() -> NDArray[np.float64]:
        out = allantools.oadev(y, rate=RATE_HZ, data_type="freq", taus=taus)
        return np.asarray(out[1], dtype=np.float64)

    ours_dev, ours_time, ours_peak = _measure(ours, args.repeat)
    theirs_dev, theirs_time, theirs_peak = _measure(theirs, args.repeat)
    t0 = time.perf_counter()
    allan.allan_deviation(y, RATE_HZ)
    full_time = time.perf_counter() - t0
    if theirs_dev.size != ours_dev.size:
        raise ConfigError(f"allantools returned {theirs_dev.size} τ, expected {ours_dev.size}")
    rel = float(np.max(np.abs(ours_dev / theirs_dev - 1.0)))
    result: dict[str, Any] = {
        "samples": int(y.size),
        "rate_hz": RATE_HZ,
        "taus": int(m.size),
        "input_mb": y.nbytes / 1e6,
        "nfs_ros": {
            "time_s": ours_time,
            "peak_mb": ours_peak / 1e6,
            "peak_over_input": ours_peak / y.nbytes,
            "with_edf_and_noise_id_s": full_time,
        },
        "allantools": {
            "version": getattr(allantools, "__version__", "unknown"),
            "time_s": theirs_time,
            "peak_mb": theirs_peak / 1e6,
            "peak_over_input": theirs_peak / y.nbytes,
        },
        "speedup": theirs_time / ours_time,
        "max_relative_difference": rel,
    }
    result["targets_met"] = {
        "speedup_at_least_2": result["speedup"] >= TARGET_SPEEDUP,
        "peak_at_most_3x_input": ours_peak / y.nbytes <= TARGET_PEAK_RATIO,
        "agreement_1e-9": rel <= TARGET_AGREEMENT,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    o, a = result["nfs_ros"], result["allantools"]
    print(f"overlapping ADEV, {y.size} samples ({result['input_mb']:.0f} MB), {m.size} octave τ")
    print(f"{'':12} {'time s':>8} {'peak MB':>9} {'peak/input':>11}")
    print(f"{'nfs_ros':12} {o['time_s']:8.3f} {o['peak_mb']:9.1f} {o['peak_over_input']:11.2f}")
    print(f"{'allantools':12} {a['time_s']:8.3f} {a['peak_mb']:9.1f} {a['peak_over_input']:11.2f}")
    print(f"speedup {result['speedup']:.2f}× (target ≥ {TARGET_SPEEDUP:g}×), "
          f"max relative difference {rel:.2e} (target ≤ {TARGET_AGREEMENT:g}), "
          f"with EDF + noise id {full_time:.3f} s")  # fmt: skip
    print("targets met: " + ", ".join(f"{k} {v}" for k, v in result["targets_met"].items()))
    return 0
