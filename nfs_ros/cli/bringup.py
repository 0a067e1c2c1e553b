"""`./nfs bringup [--sim] [--params FILE]`: every node in this process (the robot's bringup)."""

from __future__ import annotations

import argparse
import gc
from pathlib import Path

from nfs_ros.cli.stopping import stop_on_signals, wait_until
from nfs_ros.nodes.context import DEFAULT_NAMESPACE, init_context
from nfs_ros.nodes.system import ALL_NODES, NorthFinderSystem, SystemOptions, default_params_files


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sim", action="store_true", help="simulated devices behind the drivers")
    parser.add_argument(
        "--params",
        action="append",
        type=Path,
        default=[],
        metavar="FILE",
        help="ROS parameter YAML keyed /**/NODE (repeatable; later files win; read by rcl "
        "after the package's config/<node>.yaml files)",
    )
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="namespace of every node")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID to use")
    parser.add_argument(
        "--strict",
        action="store_true",
        help="unknown keys in a parameter file are errors (default: warnings)",
    )
    parser.add_argument(
        "--nodes",
        default=",".join(ALL_NODES),
        help="comma-separated nodes to run in this process (default: all)",
    )


def run(args: argparse.Namespace) -> int:
    files = default_params_files(args.sim) + list(args.params)
    options = SystemOptions(
        sim=args.sim,
        params_files=files,
        namespace=args.namespace,
        nodes=tuple(name.strip() for name in args.nodes.split(",") if name.strip()),
        strict=args.strict,
    )
    context = init_context(args.domain_id)
    try:
        system = NorthFinderSystem(options, context=context)
    except BaseException:
        context.try_shutdown()
        raise
    stop = stop_on_signals()
    try:
        system.start()
        # as each node's own main() does (nodes/lifecycle.py): full collections walk every
        # object of rclpy, numpy, ..., stalling the streams; what start-up made is not garbage
        gc.freeze()
        where = "simulated devices" if args.sim else "the configured ports"
        print(f"nfs bringup: running in /{args.namespace} on {where}; Ctrl-C stops", flush=True)
        wait_until(stop)
    finally:
        system.stop()
        context.try_shutdown()
    return 0
