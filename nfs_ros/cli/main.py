"""The `./nfs` command line: one subcommand per module, imported only when used.

Each subcommand module exposes ``add_arguments(parser)`` and ``run(args) -> int``.
Errors that nfs_ros raises on purpose end as one line on stderr and exit code 1.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable, Sequence

from nfs_ros.errors import NfsError

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("nfs_ros.cli.demo", "simulated system, one fix, heading against the truth"),
    "bringup": ("nfs_ros.cli.bringup", "run every node (the robot's bringup)"),
    "sim": ("nfs_ros.cli.sim", "the simulated devices on ptys, for a bringup in another process"),
    "find-north": ("nfs_ros.cli.find_north", "call find_north on a running system"),
    "replay": ("nfs_ros.cli.replay", "recompute the fix offline from a bag"),
    "play": ("nfs_ros.cli.play", "publish a bag's topics into a running graph"),
    "allan": ("nfs_ros.cli.allan", "Allan deviation and noise terms of a static recording"),
    "bench": ("nfs_ros.bench.main", "the benchmarks (accuracy, drivers, system, allan)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="nfs", description="nfs_ros north finder")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, help_text) in SUBCOMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    if not args_list or args_list[0] in ("-h", "--help"):
        build_parser().print_help()
        return 0 if args_list else 2
    name = args_list[0]
    if name not in SUBCOMMANDS:
        print(
            f"nfs: unknown command '{name}' (commands: {', '.join(SUBCOMMANDS)}, exec, test)",
            file=sys.stderr,
        )
        return 2
    try:
        # inside the try: a Ctrl-C while the command's modules still import (seconds on a
        # loaded machine) ends in one line too, not a traceback
        module = importlib.import_module(SUBCOMMANDS[name][0])
        parser = argparse.ArgumentParser(prog=f"nfs {name}", description=SUBCOMMANDS[name][1])
        module.add_arguments(parser)
        args = parser.parse_args(args_list[1:])
        return int(module.run(args))
    except NfsError as exc:
        print(f"nfs {name}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `nfs replay BAG | head`: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def _console_script(command: str) -> Callable[[], int]:
    """The entry point of one subcommand as an executable of its own (setup.py)."""

    def entry() -> int:
        return main([command, *sys.argv[1:]])

    entry.__name__ = command.replace("-", "_")
    return entry


bringup = _console_script("bringup")
replay = _console_script("replay")
allan = _console_script("allan")
find_north = _console_script("find-north")
play = _console_script("play")


if __name__ == "__main__":
    sys.exit(main())
