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
from nfs_ros.errors import BagError, ConfigError, EstimationError

DEFAULT_LATITUDE_DEG = 45.0
TURNTABLE_TOLERANCE_DEG = 0.05  # turntable angle range over the record that counts as moved
TILT_TOLERANCE_DEG = 0.05  # change of the inclinometer's orientation that counts as moved
PARAM_KEYS = {  # CONTRACT §4 names (rate random walk added) → fit term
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
_FIT_KEYS = {  # fit term → (JSON key, conversion to user units, unit, symbol)
    "quantization": ("quantization_urad", lambda v: v * 1e6, "µrad", "Q"),
    "arw": ("arw_deg_per_sqrt_h", _TO_USER["arw"], _UNITS["arw"], "N"),
    "bias_instability": (
        "bias_instability_deg_per_h",
        _TO_USER["bias_instability"],
        _UNITS["bias_instability"],
        "B",
    ),
    "rate_random_walk": (
        "rate_random_walk_deg_per_h_per_sqrt_h",
        _TO_USER["rate_random_walk"],
        _UNITS["rate_random_walk"],
        "K",
    ),
    "rate_ramp": (
        "rate_ramp_deg_per_h_per_h",
        lambda v: rad_per_s_to_deg_per_h(v) * 3600.0,
        "°/h²",
        "R",
    ),
}


@dataclass(frozen=True, eq=False)
class Recording:
    """Rate samples and where they came from."""

    source: str
    topic: str | None
    rate: NDArray[np.float64]
    rate_hz: float
    sampling: allan.SamplingReport | None
    motion: tuple[str, ...] = ()  # why the record is not static (empty: it is)
    notes: tuple[str, ...] = ()  # warnings about the input that do not stop the analysis


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `./nfs allan`."""
    parser.add_argument("input", help="bag (directory or .mcap), .csv or .npy of rate in rad/s")
    parser.add_argument(
        "--topic", help="Imu topic (default: the bag's one gyro/rate Imu topic, any namespace)"
    )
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
    parser.add_argument(
        "--allow-motion",
        action="store_true",
        help="analyse a record that is not static anyway (loud warnings; never writes params)",
    )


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
            return Recording(str(path), None, table, rate_hz, None, _rate_motion(table, rate_hz))
        if table.ndim != 2 or table.shape[1] != 2:
            raise ConfigError(f"{path}: expected 1 (rate) or 2 (time, rate) columns")
        stamps, rate = table[:, 0], table[:, 1]
    else:
        return _load_bag(path, topic, rate_hz)
    report = allan.check_sampling(stamps)
    hz = rate_hz or report.rate_hz
    return Recording(str(path), topic, rate, hz, report, _rate_motion(rate, hz))


def _rate_motion(rate: NDArray[np.float64], rate_hz: float) -> tuple[str, ...]:
    steps = allan.find_rate_steps(rate, rate_hz)
    if not steps:
        return ()
    big = max(steps, key=lambda st: abs(st.size))
    return (
        f"the mean rate jumps ({len(steps)} step{'' if len(steps) == 1 else 's'}, largest "
        f"{rad_per_s_to_deg_per_h(big.size):+.3g} °/h at t = {big.time:.1f} s, "
        f"{big.score:.0f} robust σ)",
    )


def _load_bag(path: Path, topic: str | None, rate_hz: float | None) -> Recording:
    """The gyro topic of a bag, with the static checks the bag allows (turntable, tilt)."""
    from nfs_ros.bag.reader import GYRO_SUFFIX, read_bag
    from nfs_ros.bag.typestore import IMU_TYPE

    contents = read_bag(path)
    types = {name: info.msgtype for name, info in contents.topics.items()}
    imu = sorted(t for t, kind in types.items() if kind == IMU_TYPE)
    notes: list[str] = []
    if topic is not None:
        if topic not in types:
            raise BagError(f"{path}: no topic {topic} (Imu topics: {', '.join(imu) or 'none'})")
        if types[topic] != IMU_TYPE:
            raise BagError(f"{path}: topic {topic} is {types[topic]}, not {IMU_TYPE}")
        if not (topic.lstrip("/") == GYRO_SUFFIX or topic.endswith("/" + GYRO_SUFFIX)):
            notes.append(f"{topic} is not a gyro/rate topic: analysing its angular_velocity.x")
        chosen = topic
    else:
        found = contents.find_topic(GYRO_SUFFIX, IMU_TYPE, required=False)
        if found is None:
            raise BagError(
                f"{path}: no gyro/rate Imu topic (Imu topics: {', '.join(imu) or 'none'}); "
                "name one with --topic to analyse it anyway"
            )
        chosen = found
    series = contents.imu[chosen]
    if series.stamp.size == 0:
        raise BagError(f"{path}: topic {chosen} has no messages")
    report = allan.check_sampling(series.stamp)
    hz = rate_hz or report.rate_hz
    rate = series.angular_velocity_x
    motion = list(_rate_motion(rate, hz))
    start, end = float(np.min(series.stamp)), float(np.max(series.stamp))
    for name, joints in sorted(contents.joints.items()):
        inside = (joints.stamp >= start) & (joints.stamp <= end)
        if np.count_nonzero(inside) >= 2:
            span = math.degrees(float(np.ptp(joints.position[inside])))
            if span > TURNTABLE_TOLERANCE_DEG:
                motion.append(f"the turntable moved {span:.3g}° during the record ({name})")
    for name, tilt in sorted(contents.imu.items()):
        if name == chosen or tilt.orientation is None or tilt.orientation.shape[0] < 2:
            continue
        q = tilt.orientation[(tilt.stamp >= start) & (tilt.stamp <= end)]
        change = _orientation_change_deg(q)
        if change > TILT_TOLERANCE_DEG:
            motion.append(f"the tilt changed {change:.3g}° during the record ({name})")
    if not contents.complete:
        notes.append(contents.warning)
    return Recording(str(path), chosen, rate, hz, report, tuple(motion), tuple(notes))


def _orientation_change_deg(quat: NDArray[np.float64]) -> float:
    """Largest rotation (°) between the median orientations of 32 blocks of a stream (medians,
    so single noisy samples do not count): 2·acos|q_i·q_j| over every pair of blocks."""
    if quat.shape[0] < 2:
        return 0.0
    blocks = min(32, quat.shape[0])
    means = np.array([np.median(b, axis=0) for b in np.array_split(quat, blocks)])
    means /= np.linalg.norm(means, axis=1, keepdims=True)
    dots = np.clip(np.abs(means @ means.T), 0.0, 1.0)
    return float(np.degrees(2.0 * np.arccos(np.min(dots))))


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
        "kind": "measured" if r.observed else "upper bound",
    }


def _estimate_json(name: str, e: allan.TermEstimate) -> dict[str, Any]:
    conv = _FIT_KEYS[name][1]
    return {
        "value": conv(e.value),
        "lo": conv(e.lo),
        "hi": conv(e.hi),
        "detected": e.detected,
        "kind": "measured" if e.detected else "upper bound",
    }


def describe_estimate(name: str, e: allan.TermEstimate, confidence: float) -> str:
    """One phrase for a fitted term: "0.01203 °/√h (68 % interval 0.0119–0.0121), measured" or
    "not in the data: 0 (≤ 0.0042 °/h at 68 %), a bound"."""
    _, conv, unit, _ = _FIT_KEYS[name]
    level = f"{confidence:.0%}"
    if e.detected:
        return (
            f"{conv(e.value):.4g} {unit} ({level} interval {conv(e.lo):.4g}–{conv(e.hi):.4g}), "
            "measured"
        )
    return f"not in the data: 0 (≤ {conv(e.hi):.3g} {unit} at {level}), a bound"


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
            **{key: conv(getattr(fit, name)) for name, (key, conv, _, _) in _FIT_KEYS.items()},
            "rms_relative_residual": fit.rms_relative_residual,
            "reduced_chi2": _num(fit.reduced_chi2),
            "confidence": fit.confidence,
            "terms": {
                key: _estimate_json(name, fit.estimates[name])
                for name, (key, _, _, _) in _FIT_KEYS.items()
            },
        },
        "static": {"static": not rec.motion, "reasons": list(rec.motion)},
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


_FIT_LABELS = {
    "quantization_urad": "quantisation Q",
    "arw_deg_per_sqrt_h": "angle random walk N",
    "bias_instability_deg_per_h": "bias instability B",
    "rate_random_walk_deg_per_h_per_sqrt_h": "rate random walk K",
    "rate_ramp_deg_per_h_per_h": "rate ramp R",
}
_FIT_NAME = {key: name for name, (key, _, _, _) in _FIT_KEYS.items()}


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
    print("\nIEEE 952 readings (cross-check)       value   read from τ (s)   slope  kind")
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
        print(f"{label} {value:>9} {span:>17} {slope:>7}  {r['kind']}")
    f = report["fit"]
    print(
        f"\nnoise-model fit (written by --write-params; {f['confidence']:.0%} intervals, "
        f"rms residual {f['rms_relative_residual']:.1%}, reduced χ² {f['reduced_chi2'] or 0:.2g})"
    )
    for key, label in _FIT_LABELS.items():
        t = f["terms"][key]
        unit = _FIT_KEYS[_FIT_NAME[key]][2]
        if t["detected"]:
            text = f"{t['value']:.4g} {unit}  [{t['lo']:.4g}, {t['hi']:.4g}]  measured"
        else:
            text = f"0  (≤ {t['hi']:.3g} {unit})  not in the data: upper bound"
        print(f"  {label:<26} {text}")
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


def term_labels(terms: allan.NoiseTerms) -> dict[str, str]:
    """Legend labels of the plot: fit terms (measured or bound) and the IEEE 952 readings.

    Keys: the fit term names, and "reading_" + reading name. A term the fit does not find is
    labelled as a bound, and so is a reading the fit does not confirm: nothing that is only a
    bound is labelled as a measurement.
    """
    fit = terms.fit
    labels: dict[str, str] = {}
    for name, (_, conv, unit, symbol) in _FIT_KEYS.items():
        e = fit.estimates[name]
        if e.detected:
            labels[name] = (
                f"{symbol} = {conv(e.value):.4g} {unit} [{conv(e.lo):.4g}, {conv(e.hi):.4g}]"
                " (fit, measured)"
            )
        else:
            labels[name] = f"{symbol} ≤ {conv(e.hi):.3g} {unit} (bound: not in the data)"
    for name, symbol, line in (
        ("arw", "N", "−½ line"),
        ("bias_instability", "B", "0.664·B floor"),
        ("rate_random_walk", "K", "+½ line"),
    ):
        r: allan.LineReading = getattr(terms, name)
        value = (
            f"{_TO_USER[name](r.value):.3g} {_UNITS[name]}" if math.isfinite(r.value) else "n/a"
        )
        kind = "reading, measured" if r.observed else "reading, upper bound only"
        labels["reading_" + name] = (
            f"{line}: {symbol} {'=' if r.observed else '≤'} {value} ({kind})"
        )
    return labels


def plot_report(
    path: Path,
    curve: allan.AllanCurve,
    terms: allan.NoiseTerms,
    pred: allan.HeadingPrediction,
) -> None:
    """Write the log-log Allan plot (band, fit and its terms, IEEE lines) and the prediction."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise ConfigError("--plot needs matplotlib (pip install matplotlib)") from exc
    deg_h = rad_per_s_to_deg_per_h
    tau = curve.tau
    labels = term_labels(terms)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(14, 6))
    ax.fill_between(tau, deg_h(curve.adev_lo), deg_h(curve.adev_hi), alpha=0.25,
                    label=f"{curve.confidence:.0%} confidence")  # fmt: skip
    ax.loglog(tau, deg_h(curve.adev), "o-", ms=3, label="overlapping ADEV")
    fine = np.geomspace(tau[0], tau[-1], 200)
    ax.loglog(fine, deg_h(terms.fit.adev(fine)), "k-", lw=1, label="noise-model fit")
    floor = 0.3 * deg_h(float(np.min(curve.adev_lo)))
    for k, name in enumerate(allan.FIT_TERMS):
        e = terms.fit.estimates[name]
        if e.detected:
            ax.loglog(fine, deg_h(terms.fit.term_adev(name, fine)), "-", c=f"C{k + 1}", lw=1.2,
                      label=labels[name])  # fmt: skip
        elif e.hi > 0.0:  # dotted and grey: the most of it the data allow
            ax.loglog(fine, deg_h(terms.fit.term_adev(name, fine, e.hi)), ":", c="0.55",
                      lw=1, label=labels[name])  # fmt: skip
    for name, style in (("arw", "--"), ("rate_random_walk", "--")):
        r: allan.LineReading = getattr(terms, name)
        if math.isfinite(r.value):
            line = r.value / np.sqrt(fine) if name == "arw" else r.value * np.sqrt(fine / 3.0)
            ax.loglog(fine, deg_h(line), style, c="0.3" if r.observed else "0.75", lw=0.8,
                      label=labels["reading_" + name])  # fmt: skip
    b = terms.bias_instability
    if math.isfinite(b.value):
        ax.axhline(deg_h(b.value * allan.BIAS_INSTABILITY_FACTOR), ls="--", lw=0.8,
                   c="0.3" if b.observed else "0.75",
                   label=labels["reading_bias_instability"])  # fmt: skip
    ax.set_ylim(bottom=floor)
    ax.set_xlabel("τ (s)")
    ax.set_ylabel("Allan deviation (°/h)")
    ax.set_title("Gyro Allan deviation: fit terms measured (solid) or bounds (dotted)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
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
    """Write the noise-model fit as gyro.* parameters into an orchestrator YAML.

    A term the fit does not find is written as 0; each line's comment says which values are
    measured (with their interval) and which are bounds.
    """
    from nfs_ros.cli.params_yaml import update_parameters

    fit = terms.fit
    values: dict[str, float] = {}
    comments: dict[str, str] = {}
    for key, name in PARAM_KEYS.items():
        e = fit.estimates[name]
        values[key] = float(_TO_USER[name](e.value))
        comments[key] = "./nfs allan fit: " + describe_estimate(name, e, fit.confidence)
    update_parameters(path, "gyro", values, comments=comments)
    return values


def run(args: argparse.Namespace) -> int:
    """Run `./nfs allan`."""
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise ConfigError(f"--rate must be a positive number of Hz, got {args.rate}")
    if not math.isfinite(args.latitude) or abs(args.latitude) > 89.9:
        raise ConfigError(f"--latitude must be within ±89.9°, got {args.latitude}")
    rec = load_recording(Path(args.input), args.topic, args.rate)
    if rec.motion and not args.allow_motion:
        raise EstimationError(
            f"{rec.source}: not a static record: "
            + "; ".join(rec.motion)
            + " (cut the static part, or --allow-motion to analyse it anyway)"
        )
    if rec.motion and args.write_params is not None:
        raise ConfigError(
            f"{rec.source}: not a static record, refusing --write-params: " + "; ".join(rec.motion)
        )
    for note in rec.notes:
        print(f"nfs allan: warning: {note}", file=sys.stderr)
    for reason in rec.motion:
        print(f"nfs allan: warning: NOT STATIC, the noise terms are wrong: {reason}",
              file=sys.stderr)  # fmt: skip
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
            print(f"gyro parameters (the fit) written to {report['params_file']}")
    return 0
