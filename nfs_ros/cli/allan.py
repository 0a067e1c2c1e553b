"""`./nfs allan BAG|CSV|NPY`: Allan deviation, gyro noise terms and the accuracy they allow.

Input: a rosbag2 bag (MCAP or SQLite3; directory or bare .mcap) with a sensor_msgs/Imu topic, or
a CSV / .npy of rate samples (rad/s): one column (give --rate) or two columns (time s, rate).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nfs_ros.core import allan
from nfs_ros.core.units import (
    deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s,
    rad_per_s_to_deg_per_h,
    rad_per_sqrt_s_to_deg_per_sqrt_h,
)
from nfs_ros.errors import ConfigError, EstimationError

DEFAULT_LATITUDE_DEG = 45.0
PARAM_KEYS = {  # CONTRACT §4 names (rate random walk added) → reading
    "arw_deg_per_sqrt_h": "arw",
    "bias_instability_deg_per_h": "bias_instability",
    "rate_random_walk_deg_per_h_per_sqrt_h": "rate_random_walk",
}
_RRW_SCALE = 1.0 / deg_per_h_per_sqrt_h_to_rad_per_s_per_sqrt_s(1.0)  # rad/s/√s → °/h/√h
_TO_USER = {
    "arw": rad_per_sqrt_s_to_deg_per_sqrt_h,
    "bias_instability": rad_per_s_to_deg_per_h,
    "rate_random_walk": lambda v: v * _RRW_SCALE,
}
_UNITS = {"arw": "°/√h", "bias_instability": "°/h", "rate_random_walk": "°/h/√h"}


@dataclass(frozen=True, eq=False)
class Recording:
    """Rate samples and where they came from."""

    source: str
    topic: str | None
    rate: NDArray[np.float64]
    rate_hz: float
    sampling: allan.SamplingReport | None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `./nfs allan`."""
    parser.add_argument("input", help="bag (directory or .mcap), .csv or .npy of rate in rad/s")
    parser.add_argument("--topic", help="Imu topic (default /nfs/gyro/rate or the only Imu)")
    parser.add_argument("--rate", type=float, help="sample rate, Hz (csv/npy without times)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="write the log-log plot")
    parser.add_argument(
        "--write-params",
        type=Path,
        metavar="FILE",
        help="write gyro.* into this orchestrator YAML (other keys kept)",
    )
    parser.add_argument(
        "--latitude",
        type=float,
        default=DEFAULT_LATITUDE_DEG,
        metavar="DEG",
        help=f"latitude for the accuracy prediction (default {DEFAULT_LATITUDE_DEG})",
    )
    parser.add_argument("--taus", choices=allan.TAU_SPACINGS, default="octave")


def _read_table(path: Path) -> NDArray[np.float64]:
    if path.suffix.lower() == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{path}: not a readable .npy file ({exc})") from exc
        return np.asarray(data, dtype=np.float64)
    rows: list[list[float]] = []
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc})") from exc
    for number, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        cells = [c.strip() for c in text.replace(";", ",").split(",")]
        try:
            rows.append([float(c) for c in cells])
        except ValueError:
            if rows:  # only a header line before the data is allowed
                raise ConfigError(f"{path}:{number}: not a number in '{line}'") from None
    if not rows or len({len(r) for r in rows}) != 1:
        raise ConfigError(f"{path}: expected rows of 1 (rate) or 2 (time, rate) numbers")
    return np.array(rows, dtype=np.float64)


def load_recording(path: Path, topic: str | None, rate_hz: float | None) -> Recording:
    """Rate samples of a bag, CSV or .npy, with the sample rate and a sampling report."""
    suffix = path.suffix.lower()
    if suffix in (".csv", ".txt", ".npy"):
        if not path.exists():
            raise ConfigError(f"{path}: no such file")
        table = _read_table(path)
        if table.ndim == 2 and table.shape[1] == 1:
            table = table[:, 0]
        if table.ndim == 1:
            if rate_hz is None:
                raise ConfigError(f"{path}: rate samples without times need --rate HZ")
            return Recording(str(path), None, table, rate_hz, None)
        if table.ndim != 2 or table.shape[1] != 2:
            raise ConfigError(f"{path}: expected 1 (rate) or 2 (time, rate) columns")
        stamps, rate = table[:, 0], table[:, 1]
    else:
        from nfs_ros.bag.imu_reader import read_imu

        series = read_imu(path, topic)
        stamps, rate, topic = series.stamps, series.rate, series.topic
    report = allan.check_sampling(stamps)
    return Recording(str(path), topic, rate, rate_hz or report.rate_hz, report)


def _sampling_warning(report: allan.SamplingReport) -> str | None:
    if report.regular:
        return None
    parts = []
    if report.non_monotonic:
        parts.append(f"{report.non_monotonic} repeated or backwards stamps")
    if report.gaps:
        parts.append(
            f"{report.gaps} gaps ({report.missing_samples} samples missing, "
            f"largest {report.largest_gap:.3g} s)"
        )
    if report.irregular:
        parts.append(f"{report.irregular} irregular intervals (jitter {report.jitter_rms:.1%})")
    return "irregular sampling: " + "; ".join(parts) + " (the analysis assumes uniform samples)"


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _reading_json(name: str, r: allan.LineReading) -> dict[str, Any]:
    conv = _TO_USER[name]
    return {
        "value": _num(conv(r.value)),
        "tau_s": _num(r.tau),
        "tau_range_s": [_num(r.tau_range[0]), _num(r.tau_range[1])],
        "slope": _num(r.slope),
        "observed": r.observed,
    }


def build_report(
    rec: Recording, curve: allan.AllanCurve, terms: allan.NoiseTerms, pred: allan.HeadingPrediction
) -> dict[str, Any]:
    """The JSON object of `./nfs allan --json` (user units: °/h, °/√h, °/h/√h, °, s)."""
    deg_h = rad_per_s_to_deg_per_h
    fit = terms.fit
    s = rec.sampling
    return {
        "source": rec.source,
        "topic": rec.topic,
        "n_samples": curve.n_samples,
        "rate_hz": curve.rate_hz,
        "duration_s": curve.n_samples / curve.rate_hz,
        "sampling": None
        if s is None
        else {
            "regular": s.regular,
            "rate_hz": s.rate_hz,
            "non_monotonic": s.non_monotonic,
            "gaps": s.gaps,
            "missing_samples": s.missing_samples,
            "largest_gap_s": s.largest_gap,
            "irregular": s.irregular,
            "jitter_rms": s.jitter_rms,
        },
        "allan": {
            "confidence": curve.confidence,
            "tau_s": curve.tau.tolist(),
            "adev_deg_per_h": deg_h(curve.adev).tolist(),
            "adev_lo_deg_per_h": deg_h(curve.adev_lo).tolist(),
            "adev_hi_deg_per_h": deg_h(curve.adev_hi).tolist(),
            "edf": curve.edf.tolist(),
            "alpha": curve.alpha.tolist(),
        },
        "noise": {
            "arw_deg_per_sqrt_h": _reading_json("arw", terms.arw),
            "bias_instability_deg_per_h": _reading_json(
                "bias_instability", terms.bias_instability
            ),
            "rate_random_walk_deg_per_h_per_sqrt_h": _reading_json(
                "rate_random_walk", terms.rate_random_walk
            ),
        },
        "fit": {
            "quantization_urad": fit.quantization * 1e6,
            "arw_deg_per_sqrt_h": _TO_USER["arw"](fit.arw),
            "bias_instability_deg_per_h": deg_h(fit.bias_instability),
            "rate_random_walk_deg_per_h_per_sqrt_h": _TO_USER["rate_random_walk"](
                fit.rate_random_walk
            ),
            "rate_ramp_deg_per_h_per_h": deg_h(fit.rate_ramp) * 3600.0,
            "rms_relative_residual": fit.rms_relative_residual,
        },
        "prediction": {
            "latitude_deg": math.degrees(pred.latitude),
            "total_time_s": pred.total_time.tolist(),
            "sigma_deg": {k: np.degrees(v).tolist() for k, v in pred.sigma.items()},
            "two_position_from_curve_deg": [
                _num(math.degrees(v)) for v in pred.two_position_from_curve
            ],
            "best": {
                k: {"total_time_s": pred.best_time[k], "sigma_deg": math.degrees(v)}
                for k, v in pred.best_sigma.items()
            },
        },
    }


def _print_table(report: dict[str, Any]) -> None:
    a = report["allan"]
    print(
        f"{report['source']}"
        + (f" {report['topic']}" if report["topic"] else "")
        + f": {report['n_samples']} samples at {report['rate_hz']:.6g} Hz"
        + f" ({report['duration_s']:.1f} s)"
    )
    print(f"\n{'tau s':>10} {'ADEV °/h':>11} {'1σ low':>11} {'1σ high':>11} {'EDF':>10} {'α':>3}")
    for row in zip(
        a["tau_s"], a["adev_deg_per_h"], a["adev_lo_deg_per_h"], a["adev_hi_deg_per_h"],
        a["edf"], a["alpha"], strict=True,
    ):  # fmt: skip
        print(f"{row[0]:10.4g} {row[1]:11.4g} {row[2]:11.4g} {row[3]:11.4g} {row[4]:10.4g} "
              f"{row[5]:3d}")  # fmt: skip
    print("\nIEEE 952 readings                     value   read from τ (s)   slope  observed")
    labels = {
        "arw_deg_per_sqrt_h": "angle random walk (−½ line at 1 s)  °/√h",
        "bias_instability_deg_per_h": "bias instability (min / 0.664)      °/h",
        "rate_random_walk_deg_per_h_per_sqrt_h": "rate random walk (+½ line at 3 s)°/h/√h",
    }
    for key, label in labels.items():
        r = report["noise"][key]
        lo, hi = r["tau_range_s"]
        value = "n/a" if r["value"] is None else f"{r['value']:.4g}"
        span = "n/a" if lo is None else f"{lo:.3g} – {hi:.3g}"
        slope = "n/a" if r["slope"] is None else f"{r['slope']:+.2f}"
        print(f"{label} {value:>9} {span:>17} {slope:>7}  {'yes' if r['observed'] else 'no'}")
    f = report["fit"]
    print(
        f"\nnoise-model fit (cross-check): ARW {f['arw_deg_per_sqrt_h']:.4g} °/√h, "
        f"bias instability {f['bias_instability_deg_per_h']:.4g} °/h, "
        f"RRW {f['rate_random_walk_deg_per_h_per_sqrt_h']:.4g} °/h/√h, "
        f"quantisation {f['quantization_urad']:.4g} µrad, "
        f"ramp {f['rate_ramp_deg_per_h_per_h']:.4g} °/h², "
        f"rms residual {f['rms_relative_residual']:.1%}"
    )
    p = report["prediction"]
    schemes = list(p["sigma_deg"])
    print(f"\npredicted heading 1σ (°) at latitude {p['latitude_deg']:.4g}°, best geometry")
    print(f"{'T s':>10} " + " ".join(f"{s[:12]:>12}" for s in schemes) + f" {'2-pos curve':>12}")
    times = p["total_time_s"]
    for i in range(0, len(times), max(1, len(times) // 15)):
        curve_v = p["two_position_from_curve_deg"][i]
        cells = " ".join(f"{p['sigma_deg'][s][i]:12.4g}" for s in schemes)
        print(f"{times[i]:10.4g} {cells} {'' if curve_v is None else f'{curve_v:12.4g}'}")
    print("best total time: " + ", ".join(
        f"{s} {b['total_time_s']:.4g} s → {b['sigma_deg']:.4g}°" for s, b in p["best"].items()
    ))  # fmt: skip


def plot_report(
    path: Path,
    curve: allan.AllanCurve,
    terms: allan.NoiseTerms,
    pred: allan.HeadingPrediction,
) -> None:
    """Write the log-log Allan plot (band, fitted model, IEEE lines, terms) and the prediction."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ConfigError("--plot needs matplotlib (pip install matplotlib)") from exc
    deg_h = rad_per_s_to_deg_per_h
    tau = curve.tau
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5.5))
    ax.fill_between(tau, deg_h(curve.adev_lo), deg_h(curve.adev_hi), alpha=0.25,
                    label=f"{curve.confidence:.0%} confidence")  # fmt: skip
    ax.loglog(tau, deg_h(curve.adev), "o-", ms=3, label="overlapping ADEV")
    fine = np.geomspace(tau[0], tau[-1], 200)
    ax.loglog(fine, deg_h(terms.fit.adev(fine)), "k:", label="noise-model fit")
    n, b, k = terms.arw, terms.bias_instability, terms.rate_random_walk
    if math.isfinite(n.value):
        ax.loglog(fine, deg_h(n.value / np.sqrt(fine)), "--", label="−½ line (ARW)")
    if math.isfinite(b.value):
        ax.axhline(deg_h(b.value * allan.BIAS_INSTABILITY_FACTOR), ls="--", c="C3",
                   label="0.664·B")  # fmt: skip
    if math.isfinite(k.value):
        ax.loglog(fine, deg_h(k.value * np.sqrt(fine / 3.0)), "--", label="+½ line (RRW)")
    text = "\n".join(
        f"{label} = {_TO_USER[name](r.value):.4g} {_UNITS[name]}"
        + ("" if r.observed else " (bound)")
        for label, name, r in (("N", "arw", n), ("B", "bias_instability", b),
                               ("K", "rate_random_walk", k))
    )  # fmt: skip
    ax.text(0.03, 0.04, text, transform=ax.transAxes, va="bottom",
            bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8})  # fmt: skip
    ax.set_ylim(bottom=0.5 * deg_h(float(np.min(curve.adev_lo))))
    ax.set_xlabel("τ (s)")
    ax.set_ylabel("Allan deviation (°/h)")
    ax.set_title("Gyro Allan deviation")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    for name, sigma in pred.sigma.items():
        bx.loglog(pred.total_time, np.degrees(sigma), label=name)
        bx.plot(pred.best_time[name], math.degrees(pred.best_sigma[name]), "k.", ms=8)
    bx.loglog(pred.total_time, np.degrees(pred.two_position_from_curve), "k--", lw=1,
              label="two_position, from curve")  # fmt: skip
    bx.set_xlabel("total measuring time T (s)")
    bx.set_ylabel("heading 1σ (°)")
    bx.set_title(f"Heading accuracy to expect, latitude {math.degrees(pred.latitude):.3g}°")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write the plot ({exc})") from exc
    finally:
        plt.close(fig)


def write_params(path: Path, terms: allan.NoiseTerms) -> dict[str, float]:
    """Write the IEEE 952 readings as gyro.* parameters into an orchestrator YAML."""
    from nfs_ros.cli.params_yaml import update_parameters

    values: dict[str, float] = {}
    for key, name in PARAM_KEYS.items():
        reading: allan.LineReading = getattr(terms, name)
        if not math.isfinite(reading.value):
            raise EstimationError(f"cannot write gyro.{key}: the curve gives no reading")
        values[key] = float(_TO_USER[name](reading.value))
    update_parameters(path, "gyro", values)
    return values


def run(args: argparse.Namespace) -> int:
    """Run `./nfs allan`."""
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise ConfigError(f"--rate must be a positive number of Hz, got {args.rate}")
    if not math.isfinite(args.latitude) or abs(args.latitude) > 89.9:
        raise ConfigError(f"--latitude must be within ±89.9°, got {args.latitude}")
    rec = load_recording(Path(args.input), args.topic, args.rate)
    if rec.sampling is not None and (warning := _sampling_warning(rec.sampling)):
        print(f"nfs allan: warning: {warning}", file=sys.stderr)
    curve = allan.allan_deviation(rec.rate, rec.rate_hz, taus=args.taus)
    terms = allan.read_noise_terms(curve)
    pred = allan.predict_heading_sigma(curve, terms.fit, math.radians(args.latitude))
    report = build_report(rec, curve, terms, pred)
    if args.plot is not None:
        plot_report(args.plot, curve, terms, pred)
        report["plot"] = str(args.plot)
    if args.write_params is not None:
        report["written_params"] = {
            f"gyro.{k}": v for k, v in write_params(args.write_params, terms).items()
        }
        report["params_file"] = str(args.write_params)
    if args.json:
        print(json.dumps(report, allow_nan=False))
    else:
        _print_table(report)
        if "plot" in report:
            print(f"plot written to {report['plot']}")
        if "params_file" in report:
            print(f"gyro parameters written to {report['params_file']}")
    return 0
