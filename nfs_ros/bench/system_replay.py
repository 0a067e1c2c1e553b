"""Replay throughput: ``replay`` against a plain rosbags read + deserialize loop, same bag.

Called by ``./nfs bench system`` (nfs_ros/bench/system.py prints it); runnable alone with
``./nfs exec python -m nfs_ros.bench.system_replay``.
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any


def bench_replay(duration_s: float = 600.0, rate_hz: float = 1000.0) -> dict[str, Any]:
    """Write a simulated ``duration_s`` bag at ``rate_hz`` and time both readers over it.

    Returns:
        Figures: message counts, bag size, seconds and messages/s of ``replay`` (read, decode,
        segment, solve) and of the rosbags loop (AnyReader.messages + deserialize, nothing
        else), their ratio (target ≥ 3), and the fix found against the truth.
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
        t3 = time.perf_counter()
        count_plain = 0
        with AnyReader([path], default_typestore=typestore) as reader:
            for connection, _, raw in reader.messages():
                reader.deserialize(raw, connection.msgtype)
                count_plain += 1
        t4 = time.perf_counter()
        result = replay(path)
        t5 = time.perf_counter()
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
        "target_ratio": 3.0,
        "azimuth_error_deg": error,
        "sigma_deg": math.degrees(math.sqrt(result.fix.variance)),
    }


if __name__ == "__main__":
    print(json.dumps(bench_replay(), indent=2))
