"""`./nfs replay BAG [--params FILE] [--latitude DEG] [--json]`: recompute a fix from a bag.

`./nfs replay --check BAG...|DIR...`: the regression gate (nfs_ros/bag/check.py).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from nfs_ros.core.types import BUDGET_KEYS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `nfs replay`."""
    parser.add_argument(
        "bags",
        type=Path,
        nargs="+",
        metavar="BAG",
        help="rosbag2 bag directory (or a bare .mcap file); with --check: bags or folders of bags",
    )
    parser.add_argument(
        "--params",
        type=Path,
        help="orchestrator parameter YAML: its keys override the parameters recorded in the bag",
    )
    parser.add_argument(
        "--latitude", type=float, metavar="DEG", help="latitude override, deg (over the bag's)"
    )
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object (--check: one line per bag)"
    )
    parser.add_argument(
        "--strict", action="store_true", help="unknown keys in --params are errors"
    )
    parser.add_argument(
        "--allow-truncated",
        action="store_true",
        help="replay a killed recording (no MCAP footer) up to its last complete chunk",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="compare each bag's replay with its recorded NorthFix; exit 1 on any mismatch "
        "or unreadable bag",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="--check: worker processes sharing the bags (default 1: all in this process)",
    )
    parser.add_argument(
        "--tolerance",
        type=float,
        default=None,
        metavar="REL",
        help="--check: relative tolerance of azimuth and variance terms (default 1e-9)",
    )


def _overrides(path: Path | None, strict: bool) -> dict[str, Any]:
    """The orchestrator keys a parameter file sets, checked (nfs_ros/params/files.py)."""
    from nfs_ros.params.files import orchestrator_values

    return orchestrator_values(path, strict=strict)


def run(args: argparse.Namespace) -> int:
    """Replay and print; NfsError subclasses end as one stderr line (nfs_ros/cli/main.py)."""
    from nfs_ros.errors import ConfigError

    overrides = _overrides(args.params, args.strict)
    name = f"--params {args.params}"
    if args.check:
        return _check(args, overrides, name)
    if args.tolerance is not None:
        raise ConfigError("--tolerance is an option of --check")
    if len(args.bags) != 1:
        raise ConfigError(f"one bag to replay, got {len(args.bags)} (several: use --check)")
    from nfs_ros.bag.replay import replay

    result = replay(
        args.bags[0],
        overrides=overrides,
        overrides_name=name,
        latitude_override_deg=args.latitude,
        allow_truncated=args.allow_truncated,
    )
    if result.warning:
        print(f"nfs replay: warning: {result.warning}", file=sys.stderr)
    if not result.fix.reliable:
        print(f"nfs replay: warning: unreliable fix: {result.fix.warning}", file=sys.stderr)
    elif result.fix.warning:
        print(f"nfs replay: caution: {result.fix.warning}", file=sys.stderr)
    if overrides or args.latitude is not None:
        print(f"nfs replay: note: parameters {result.params_source}; latitude from "
              f"{result.latitude_source}", file=sys.stderr)  # fmt: skip
    data = result.to_json()
    if args.json:
        print(json.dumps(data, allow_nan=False))
        return 0
    print(format_table(data))
    return 0


def _check(args: argparse.Namespace, overrides: dict[str, Any], name: str) -> int:
    from nfs_ros.bag.check import (
        DEFAULT_TOLERANCE,
        TABLE_HEADER,
        check_bags,
        find_bags,
        format_row,
        summary_line,
    )
    from nfs_ros.errors import ConfigError

    tolerance = DEFAULT_TOLERANCE if args.tolerance is None else args.tolerance
    if not (math.isfinite(tolerance) and tolerance >= 0.0):
        raise ConfigError(f"--tolerance must be finite and >= 0, got {tolerance}")
    if args.allow_truncated:
        raise ConfigError("--check compares whole bags: --allow-truncated is refused")
    bags = find_bags(args.bags)
    if not bags:
        raise ConfigError(f"no bags in {', '.join(map(str, args.bags))}")
    start = time.perf_counter()
    if not args.json:
        print(TABLE_HEADER, flush=True)
    if args.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {args.jobs}")
    results = []
    for result in check_bags(
        bags,
        jobs=args.jobs,
        overrides=overrides,
        overrides_name=name,
        latitude_override_deg=args.latitude,
        tolerance=tolerance,
    ):
        results.append(result)
        if args.json:
            print(json.dumps(result.to_json(), allow_nan=False), flush=True)
        else:
            print(format_row(result, tolerance), flush=True)
    if not args.json:
        print(summary_line(results, tolerance, time.perf_counter() - start))
    if overrides or args.latitude is not None:
        what = " and ".join(
            x for x, on in ((name, overrides), ("--latitude", args.latitude is not None)) if on
        )
        print(f"nfs replay: note: {what} override what the bags recorded", file=sys.stderr)
    return 0 if all(r.ok for r in results) else 1


def format_table(data: dict[str, Any]) -> str:
    """The human-readable report of a replay."""
    lines = [
        f"bag        {data['topics'].get('gyro', '')} + {data['topics'].get('joints', '')}"
        + (f" + {data['topics']['tilt']}" if "tilt" in data["topics"] else ""),
        f"azimuth    {data['azimuth_deg']:10.4f} deg  ± {data['sigma_deg']:.4f} deg (1σ)"
        f"   yaw_enu {data['yaw_enu_deg']:.4f} deg",
        f"scheme     {data['scheme']} ({data['scheme_source']}), {data['dwell_count']} dwells, "
        f"{data['measuring_time_s']:.1f} s measuring",
        "positions  " + ", ".join(f"{p:.3f}" for p in data["positions_deg"]) + " deg",
        f"latitude   {data['latitude_deg']:.6f} deg from {data['latitude_source']}",
        f"parameters {data['params_source']}",
    ]
    if data["ambiguous"]:
        lines.append(f"AMBIGUOUS  mirror solution {data['azimuth_alternative_deg']:.4f} deg")
    if not data["reliable"]:
        lines.append(f"UNRELIABLE {data['warning']}")
    elif data["warning"]:
        lines.append(f"CAUTION    {data['warning']}")
    lines.append("budget (1σ, deg):")
    for key in BUDGET_KEYS:
        lines.append(f"  {key:<13} {data['budget_deg'][key]:.5f}")
    recorded = data.get("recorded")
    if recorded:
        delta = math.remainder(data["azimuth_deg"] - recorded["azimuth_deg"], 360.0)
        lines.append(
            f"recorded   {recorded['azimuth_deg']:.4f} deg ± {recorded['sigma_deg']:.4f} "
            f"({recorded['scheme']}); replay - recorded = {delta:.3g} deg"
        )
    return "\n".join(lines)
