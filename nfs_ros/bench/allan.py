"""`./nfs bench allan`: Allan deviation vs allantools, and the noise-model fit vs the truth.

1. Speed and memory: ours and allantools.oadev on the same array in the same process, octave τ,
   rate data. Time is wall clock of one call (best of ``--repeat``); peak memory is the largest
   traced allocation above the input during a separate call under tracemalloc. Targets (issue
   6): at least 2× faster, peak at most 3× the input array, agreement within 1e-9 relative.
2. Fit accuracy (issue 10): simulated static records of a few hours of each type (ARW+RRW,
   ARW+BI, ARW+BI+RRW, quantisation+ARW; ``allan_records``), ``--seeds`` each, fitted as
   ``./nfs allan`` does. Per type and term: truth, fitted values, worst error, interval
   coverage. Targets: ARW within 5 %, BI and RRW within 20 % where present; where absent, not
   detected (written as 0).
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

from nfs_ros.bench.allan_records import RECORD_TYPES, record, truth
from nfs_ros.core import allan
from nfs_ros.errors import ConfigError

RATE_HZ = 1000.0
TARGET_SPEEDUP = 2.0
TARGET_PEAK_RATIO = 3.0
TARGET_AGREEMENT = 1e-9
FIT_TARGETS = {"quantization": 0.10, "arw": 0.05, "bias_instability": 0.20,
               "rate_random_walk": 0.20}  # fmt: skip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `./nfs bench allan`."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--samples", type=int, default=10_000_000, help="default 1e7 (2.8 h)")
    parser.add_argument("--repeat", type=int, default=3, help="timed calls each (best kept)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--seeds", type=int, default=3, help="fit records per type (default 3)")
    parser.add_argument("--hours", type=float, default=4.0, help="fit record length (default 4)")
    parser.add_argument("--fit-rate", type=float, default=100.0, help="fit records' rate, Hz")
    parser.add_argument("--skip-speed", action="store_true", help="only the fit accuracy")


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


def fit_accuracy(hours: float, rate_hz: float, seeds: int) -> dict[str, Any]:
    """Truth vs fit per record type and term (module doc, part 2)."""
    n = int(hours * 3600.0 * rate_hz)
    out: dict[str, Any] = {"hours": hours, "rate_hz": rate_hz, "seeds": seeds, "types": {}}
    for kind in RECORD_TYPES:
        true = truth(kind, rate_hz)
        fits = []
        for seed in range(seeds):
            curve = allan.allan_deviation(record(kind, n, rate_hz, 1000 + seed), rate_hz)
            fits.append(allan.fit_noise_model(curve))
        terms: dict[str, Any] = {}
        for name in allan.FIT_TERMS:
            est = [f.estimates[name] for f in fits]
            t = true[name]
            row: dict[str, Any] = {
                "truth": t,
                "values": [e.value for e in est],
                "detected": sum(e.detected for e in est),
                "covered": sum(e.lo <= t <= e.hi for e in est),
            }
            if t > 0.0:
                errors = [e.value / t - 1.0 for e in est]
                row["worst_error"] = max(errors, key=abs)
                target = FIT_TARGETS.get(name)
                row["target"] = target
                row["met"] = target is None or all(abs(x) <= target for x in errors)
            else:
                row["largest_bound"] = max(e.hi for e in est)
                row["met"] = row["detected"] == 0 and all(e.value == 0.0 for e in est)
            terms[name] = row
        out["types"][kind] = terms
    out["all_met"] = all(r["met"] for t in out["types"].values() for r in t.values())
    return out


_SI_TO_USER = {  # term → (factor from SI, unit)
    "quantization": (1e6, "µrad"),
    "arw": (180.0 / math.pi * 60.0, "°/√h"),
    "bias_instability": (180.0 / math.pi * 3600.0, "°/h"),
    "rate_random_walk": (180.0 / math.pi * 3600.0 * 60.0, "°/h/√h"),
    "rate_ramp": (180.0 / math.pi * 3600.0 * 3600.0, "°/h²"),
}


def _print_fit(result: dict[str, Any]) -> None:
    print(f"\nnoise-model fit vs truth: {result['seeds']} records per type, "
          f"{result['hours']:g} h at {result['rate_hz']:g} Hz, 68 % intervals")  # fmt: skip
    print(f"{'record':<17} {'term':<17} {'truth':>10} {'fit (each record)':>30} "
          f"{'worst err':>9} {'target':>7} {'covered':>8} {'met':>4}")  # fmt: skip
    for kind, terms in result["types"].items():
        for name, r in terms.items():
            scale, unit = _SI_TO_USER[name]
            values = " ".join(f"{v * scale:.4g}" for v in r["values"])
            if r["truth"] > 0.0:
                err = f"{r['worst_error']:+.1%}"
                target = f"{r['target']:.0%}" if r["target"] is not None else "-"
            else:
                err = f"det {r['detected']}"
                target = "0 det"
                values += f" (≤{r['largest_bound'] * scale:.2g})"
            print(f"{kind:<17} {name:<17} {r['truth'] * scale:>10.4g} {values:>30} {err:>9} "
                  f"{target:>7} {r['covered']:>4}/{len(r['values']):<3} "
                  f"{'yes' if r['met'] else 'NO':>4}  {unit}")  # fmt: skip
    print(f"fit targets met: {result['all_met']}")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print a table or JSON."""
    if args.seeds < 1 or not (args.hours > 0.0 and args.fit_rate > 0.0):
        raise ConfigError("--seeds must be >= 1, --hours and --fit-rate > 0")
    fit = fit_accuracy(args.hours, args.fit_rate, args.seeds)
    if args.skip_speed:
        if args.json:
            print(json.dumps({"fit_accuracy": fit}))
        else:
            _print_fit(fit)
        return 0
    return _speed(args, fit)


def _speed(args: argparse.Namespace, fit: dict[str, Any]) -> int:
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
    result["fit_accuracy"] = fit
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
    _print_fit(fit)
    return 0
