"""`./nfs bench NAME ...`: one benchmark per module of this package, imported only when run."""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS: dict[str, tuple[str, str]] = {
    "accuracy": ("nfs_ros.bench.accuracy", "Monte Carlo accuracy of every scheme vs the bounds"),
    "drivers": ("nfs_ros.bench.drivers", "parser throughput and 1 kHz end-to-end driver test"),
    "stamps": ("nfs_ros.bench.stamps", "gyro sample stamps: spacing jitter, gaps, anchoring"),
    "system": ("nfs_ros.bench.system", "ingestion, replay throughput, fix overhead"),
    "replay": ("nfs_ros.bench.system_replay", "replay vs rosbags; replay --check over 100 bags"),
    "allan": ("nfs_ros.bench.allan", "Allan deviation speed and memory vs allantools"),
    "faults": ("nfs_ros.bench.faults", "bad requests, files, bags, signals, devices: handled?"),
    "demand": ("nfs_ros.bench.demand", "accuracy on demand: time to a sigma target vs T_min"),
    "bumps": ("nfs_ros.bench.bumps", "fixes with bumps: disturbed spans cut out, NEES, replay"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("benchmark", choices=sorted(BENCHMARKS), help="which benchmark")
    parser.add_argument("bench_args", nargs=argparse.REMAINDER, help="the benchmark's options")


def run(args: argparse.Namespace) -> int:
    module_name, help_text = BENCHMARKS[args.benchmark]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"nfs bench {args.benchmark}", description=help_text)
    module.add_arguments(parser)
    return int(module.run(parser.parse_args(args.bench_args)))
