"""Replay throughput and the regression gate's speed.

- ``bench_replay``: ``replay`` of a 10-minute 1 kHz bag against a plain rosbags read +
  deserialize loop over the same bag, in the same run (target: ≥ 5× faster);
- ``bench_check``: ``./nfs replay --check`` (one process) over 100 one-minute 1 kHz bags
  (target: ≤ 30 s on 2 cores).

``./nfs bench system`` prints ``bench_replay`` (nfs_ros/bench/system.py); ``./nfs bench replay``
runs both (``--parts replay,check``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

RATIO_TARGET = 5.0
CHECK_TARGET_S = 30.0


def bench_replay(duration_s: float = 600.0, rate_hz: float = 1000.0) -> dict[str, Any]:
    """Write a simulated ``duration_s`` bag at ``rate_hz`` and time both readers over it.

    Returns:
        Figures: message counts, bag size, seconds and messages/s of ``replay`` (read, decode,
        segment, solve) and of the rosbags loop (AnyReader.messages + deserialize, nothing
        else), their ratio (target ≥ 5), and the fix found against the truth.
    """
    from rosbags.highlevel import AnyReader

    from nfs_ros.bag.replay import replay
    from nfs_ros.bag.synthetic import (
        SyntheticFix,
        simulate_streams,
        tactical_gyro,
        write_synthetic_bag,
    )
    from nfs_ros.bag.typestore import nfs_typestore
    from nfs_ros.core.schemes import plan

    # four positions whose dwells fill the duration (moves and settling take the rest)
    dwell = max(1.0, (duration_s - 4 * 8.0) / 4.0)
    truth = math.radians(37.0)
    spec = SyntheticFix(
        "four_position", truth, math.radians(48.0), dwell, tactical_gyro(rate_hz), joint_hz=50.0
    )
    assert len(plan(spec.scheme, dwell)) == 4
    with tempfile.TemporaryDirectory(prefix="nfs_bench_replay_") as tmp:
        path = Path(tmp) / "bag"
        t0 = time.perf_counter()
        streams = simulate_streams(spec)
        t1 = time.perf_counter()
        write_synthetic_bag(path, spec, streams=streams, record_fix=False)
        t2 = time.perf_counter()
        size = sum(f.stat().st_size for f in path.iterdir())
        typestore = nfs_typestore()
        t3, c3 = time.perf_counter(), time.process_time()
        count_plain = 0
        with AnyReader([path], default_typestore=typestore) as reader:
            for connection, _, raw in reader.messages():
                reader.deserialize(raw, connection.msgtype)
                count_plain += 1
        t4, c4 = time.perf_counter(), time.process_time()
        result = replay(path)
        t5, c5 = time.perf_counter(), time.process_time()
    plain_s, replay_s = t4 - t3, t5 - t4
    error = math.degrees(math.remainder(result.fix.azimuth - truth, math.tau))
    return {
        "duration_s": duration_s,
        "rate_hz": rate_hz,
        "messages": count_plain,
        "gyro_messages": int(streams.gyro_ns.size),
        "bag_mb": size / 1e6,
        "simulate_s": t1 - t0,
        "write_s": t2 - t1,
        "write_msgs_per_s": count_plain / (t2 - t1),
        "rosbags_loop_s": plain_s,
        "rosbags_loop_msgs_per_s": count_plain / plain_s,
        "replay_s": replay_s,
        "replay_msgs_per_s": count_plain / replay_s,
        "ratio": plain_s / replay_s,
        "rosbags_loop_cpu_s": c4 - c3,
        "replay_cpu_s": c5 - c4,
        "cpu_ratio": (c4 - c3) / (c5 - c4),
        "load_average_1min": os.getloadavg()[0],
        "target_ratio": RATIO_TARGET,
        "azimuth_error_deg": error,
        "sigma_deg": math.degrees(math.sqrt(result.fix.variance)),
    }


def bench_check(
    bags: int = 100,
    duration_s: float = 60.0,
    rate_hz: float = 1000.0,
    distinct: int = 5,
    jobs: int = 2,
) -> dict[str, Any]:
    """``./nfs replay --check DIR`` as a CI job runs it, over ``bags`` recorded fixes.

    ``distinct`` simulated fixes (the four fixed-position schemes, other seeds) of
    ``duration_s`` each, written as the orchestrator records them (uncompressed, with their
    NorthFix and parameters), copied to make ``bags``; the check runs in a subprocess with
    ``jobs`` workers (2 cores: 2), timed whole (interpreter start included).

    Returns:
        Figures: bags, messages and MB checked, seconds, bags/s, the exit code and the counts of
        each status (every bag must be ok), against the target.
    """
    from nfs_ros.bag.synthetic import SyntheticFix, tactical_gyro, write_synthetic_bag
    from nfs_ros.core.schemes import plan

    schemes = ("four_position", "two_position", "symmetric_two_position", "multi_position")
    with tempfile.TemporaryDirectory(prefix="nfs_bench_check_") as tmp:
        root = Path(tmp)
        t0 = time.perf_counter()
        originals = []
        for i in range(distinct):
            scheme = schemes[i % len(schemes)]
            stops = len(plan(scheme, 1.0, positions=6))  # ~6 s of move + settle each
            dwell = max(1.0, (duration_s - stops * 6.0) / stops)
            spec = SyntheticFix(
                scheme, math.radians(20.0 + 67.0 * i), math.radians(45.0), dwell,
                tactical_gyro(rate_hz), joint_hz=50.0, positions=6, seed=100 + i,
            )  # fmt: skip
            originals.append(root / f"fix_{i:03d}")
            write_synthetic_bag(originals[-1], spec)
        for i in range(distinct, bags):
            shutil.copytree(originals[i % distinct], root / f"fix_{i:03d}")
        prepared = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
        t1 = time.perf_counter()
        cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        proc = subprocess.run(
            [sys.executable, "-m", "nfs_ros.cli.main", "replay", "--check", "--json",
             "--jobs", str(jobs), str(root)],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        check_s = time.perf_counter() - t1
        cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    # CPU time: what the check costs on an idle machine whatever else shares the cores now
    cpu_s = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    statuses: dict[str, int] = {}
    for line in lines:
        statuses[line["status"]] = statuses.get(line["status"], 0) + 1
    worst = max((max((d["relative"] or 0.0) for d in x["differences"].values()) for x in lines
                 if x["differences"]), default=math.nan)  # fmt: skip
    return {
        "bags": bags,
        "jobs": jobs,
        "distinct_fixes": distinct,
        "bag_duration_s": duration_s,
        "rate_hz": rate_hz,
        "total_mb": size / 1e6,
        "prepare_s": prepared,
        "check_s": check_s,
        "check_cpu_s": cpu_s,
        "load_average_1min": os.getloadavg()[0],
        "bags_per_s": bags / check_s,
        "per_bag_s_median": statistics.median(x["seconds"] for x in lines) if lines else math.nan,
        "exit_code": proc.returncode,
        "statuses": statuses,
        "worst_relative_difference": worst,
        "target_s": CHECK_TARGET_S,
        "stderr": proc.stderr.strip()[-300:],
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `nfs bench replay`."""
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--parts", default="replay,check", help="replay, check or both")
    parser.add_argument("--replay-duration", type=float, default=600.0, help="s of bag")
    parser.add_argument("--check-bags", type=int, default=100, help="bags for --check")
    parser.add_argument("--check-duration", type=float, default=60.0, help="s per bag")
    parser.add_argument("--check-jobs", type=int, default=2, help="--check worker processes")


def run(args: argparse.Namespace) -> int:
    """Run the parts asked for and print their figures."""
    parts = {p.strip() for p in args.parts.split(",")}
    rows = []
    if "replay" in parts:
        rows.append({"part": "replay", **bench_replay(args.replay_duration)})
    if "check" in parts:
        check = bench_check(args.check_bags, args.check_duration, jobs=args.check_jobs)
        rows.append({"part": "replay --check", **check})
    for row in rows:
        if args.json:
            print(json.dumps(row), flush=True)
            continue
        print(f"== {row['part']}")
        for key, value in row.items():
            if key != "part":
                shown = f"{value:.4g}" if isinstance(value, float) else value
                print(f"  {key:<28} {shown}")
    return 0


if __name__ == "__main__":
    print(json.dumps(bench_replay(), indent=2))
