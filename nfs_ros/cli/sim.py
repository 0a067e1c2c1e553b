"""`./nfs sim`: the simulated gyro, inclinometer and turntable on pseudo-terminals, alone.

The devices a bringup in another process talks to as it would to hardware: `./nfs bringup
--params FILE` (no `--sim`), or `ros2 launch nfs_ros bringup.launch.py` with FILE in each node's
params file. ``--write-params FILE`` writes the drivers' ``port`` parameters, and the
orchestrator's ``latitude_deg`` (the simulated site's: no GNSS stands in here), as a ROS parameter
file keyed ``/**/NODE``. Runs until Ctrl-C or SIGTERM; then the ports are gone.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import yaml

from nfs_ros.cli.stopping import stop_on_signals, wait_until
from nfs_ros.resources import config_dir


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--params",
        action="append",
        type=Path,
        default=[],
        metavar="FILE",
        help="ROS parameter YAML with sim.* keys (repeatable; later files win; read after the "
        "package's config/sim.yaml)",
    )
    parser.add_argument(
        "--dir", type=Path, default=None, help="where the ports appear (default: a fresh one)"
    )
    parser.add_argument(
        "--write-params",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the drivers' ports and the orchestrator's latitude_deg here",
    )
    parser.add_argument("--json", action="store_true", help="one JSON line once the ports are up")


def bringup_parameters(ports: dict[str, str], latitude_deg: float) -> dict[str, Any]:
    """The parameters a bringup needs for these devices, as a ROS parameter file's document."""
    document: dict[str, Any] = {
        f"/**/{node}": {"ros__parameters": {"port": port}} for node, port in ports.items()
    }
    document["/**/orchestrator"] = {"ros__parameters": {"latitude_deg": float(latitude_deg)}}
    return document


def run(args: argparse.Namespace) -> int:
    from nfs_ros.sim.rig import SimRig
    from nfs_ros.sim.world import SimParams, sim_parameters

    values: dict[str, Any] = {}
    for path in [config_dir() / "sim.yaml", *args.params]:
        values.update(sim_parameters(path))
    params = SimParams.from_parameters(values)
    if args.dir is not None:
        args.dir.mkdir(parents=True, exist_ok=True)
    rig = SimRig(params, args.dir)
    stop = stop_on_signals()
    try:
        rig.start()
        ports = rig.ports()
        if args.write_params is not None:
            text = yaml.safe_dump(bringup_parameters(ports, params.latitude_deg), sort_keys=False)
            args.write_params.write_text(text)
        truth = math.degrees(float(rig.world.rig.vehicle_azimuth(0.0)))
        if args.json:
            line = {"ports": ports, "truth_azimuth_deg": truth}
            print(json.dumps({**line, "latitude_deg": params.latitude_deg}), flush=True)
        else:
            where = ", ".join(f"{node} {port}" for node, port in ports.items())
            print(
                f"nfs sim: {where}; truth azimuth {truth:.3f} deg at latitude "
                f"{params.latitude_deg:.3f} deg; Ctrl-C stops",
                flush=True,
            )
        wait_until(stop)
    finally:
        rig.close()
    return 0
