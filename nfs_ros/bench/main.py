"""`./nfs bench NAME ...`: one benchmark per module of this package."""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS: dict[str, tuple[str, str]] = {
    "accuracy": ("nfs_ros.bench.accuracy", "Monte Carlo accuracy of every scheme vs the bounds"),
    "drivers": ("nfs_ros.bench.drivers", "parser throughput and 1 kHz end-to-end driver test"),
    "system": ("nfs_ros.bench.system", "ingestion, replay throughput, fix overhead"),
    "allan": ("nfs_ros.bench.allan", "Allan deviation speed and memory vs allantools"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="benchmark", metavar="BENCHMARK", required=True)
    for name, (module_name, help_text) in BENCHMARKS.items():
        bench_parser = sub.add_parser(name, help=help_text)
        module = importlib.import_module(module_name)
        module.add_arguments(bench_parser)
        bench_parser.set_defaults(bench_run=module.run)


def run(args: argparse.Namespace) -> int:
    return int(args.bench_run(args))
