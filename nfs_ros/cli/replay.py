"""`./nfs replay BAG [--params FILE] [--latitude DEG] [--json]`: recompute a fix from a bag."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from nfs_ros.core.types import BUDGET_KEYS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `nfs replay`."""
    parser.add_argument("bag", type=Path, help="rosbag2 bag directory (or a bare .mcap file)")
    parser.add_argument(
        "--params", type=Path, help="orchestrator parameter YAML (the node's own file)"
    )
    parser.add_argument(
        "--strict", action="store_true", help="unknown keys in --params are errors"
    )
    parser.add_argument("--latitude", type=float, metavar="DEG", help="latitude override, deg")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--allow-truncated",
        action="store_true",
        help="replay a killed recording (no MCAP footer) up to its last complete chunk",
    )


def run(args: argparse.Namespace) -> int:
    """Replay and print; NfsError subclasses end as one stderr line (nfs_ros/cli/main.py)."""
    from nfs_ros.bag.replay import replay
    from nfs_ros.params.files import load_orchestrator_config

    params = load_orchestrator_config(args.params, strict=args.strict)
    result = replay(
        args.bag,
        params=params,
        latitude_override_deg=args.latitude,
        allow_truncated=args.allow_truncated,
    )
    if result.warning:
        print(f"nfs replay: warning: {result.warning}", file=sys.stderr)
    if not result.fix.reliable:
        print(f"nfs replay: warning: unreliable fix: {result.fix.warning}", file=sys.stderr)
    data = result.to_json()
    if args.json:
        print(json.dumps(data, allow_nan=False))
        return 0
    print(format_table(data))
    return 0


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
    ]
    if data["ambiguous"]:
        lines.append(f"AMBIGUOUS  mirror solution {data['azimuth_alternative_deg']:.4f} deg")
    if not data["reliable"]:
        lines.append(f"UNRELIABLE {data['warning']}")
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
