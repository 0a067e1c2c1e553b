"""``./nfs bench drivers``: KVH parser throughput and the 1 kHz end-to-end driver test.

1. Parser: frames/s of KvhDecoder over a long stream, next to the 921600-baud line's frame rate
   (921600 / 10 bits / 36 bytes = 2560 frames/s).
2. End to end: a simulated KVH on a pty (this process) -> gyro_driver (its own process) -> a
   subscriber (another process). The simulated device sends the frame index as the rate, so every
   received message is matched to its write time: frames sent and received, lost samples, latency
   p50/p99 from the device's write to the subscriber's callback (CLOCK_MONOTONIC is shared by the
   processes), and the driver's CPU (utime+stime of its process tree over the window). Lost
   samples are told apart: bytes the simulated device could not write into the full pty
   (device side: the driver did not drain it) against frames sent but never received.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nfs_ros.protocols import kvh

LINE_BAUD = 921600
LINE_FRAMES_PER_S = LINE_BAUD / 10 / kvh.FRAME_LEN


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``./nfs bench drivers``."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--duration", type=float, default=60.0, help="s of end-to-end streaming")
    parser.add_argument("--rate", type=int, default=1000, help="gyro data rate, Hz")
    parser.add_argument("--skip-e2e", action="store_true", help="parser throughput only")
    parser.add_argument("--subscriber", metavar="OUT", help=argparse.SUPPRESS)


def parser_throughput(n: int = 300_000) -> dict[str, float]:
    """Frames per second through KvhDecoder (4 kB chunks, as the transport hands them over)."""
    stream = b"".join(kvh.encode_frame((0.0, 0.0, i * 1e-6), sequence=i % 128) for i in range(n))
    dec = kvh.KvhDecoder()
    t0 = time.perf_counter()
    got = 0
    for i in range(0, len(stream), 4096):
        got += len(dec.feed(stream[i : i + 4096]))
    dt = time.perf_counter() - t0
    if got != n:
        raise RuntimeError(f"parser returned {got} of {n} frames")
    fps = n / dt
    return {
        "parser_frames_per_s": fps,
        "line_frames_per_s": LINE_FRAMES_PER_S,
        "parser_x_line_rate": fps / LINE_FRAMES_PER_S,
    }


def _tree_cpu_seconds(pid: int) -> float:
    """utime+stime of ``pid`` and its descendants (the wheels' bootstrapper may re-spawn)."""
    tick = os.sysconf("SC_CLK_TCK")
    children: dict[int, list[int]] = {}
    stats: dict[int, float] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        ppid = int(fields[1])
        children.setdefault(ppid, []).append(int(entry.name))
        stats[int(entry.name)] = (int(fields[11]) + int(fields[12])) / tick
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        total += stats.get(p, 0.0)
        todo.extend(children.get(p, []))
    return total


def _run_subscriber(out: str) -> int:
    """Child process: subscribe to gyro/rate, record (index, receive time, stamp), save on SIGINT.

    ``out`` gets an .npz: ``index`` and ``received`` (monotonic s) as float64, ``stamp_ns`` as
    int64 (a float64 holds a ROS stamp to only 256 ns).
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import Imu

    from nfs_ros.nodes.qos import STREAM_QOS

    # SIGINT ends the spin loop here, not by shutting the context down under a take in
    # progress (rclpy's own handler: a take_message traceback at every end of the bench)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = Node("bench_subscriber", namespace="/bench")
    idx: list[float] = []
    rec: list[float] = []
    stamps: list[int] = []
    mono = time.monotonic

    def cb(msg: Imu) -> None:
        rec.append(mono())
        idx.append(msg.angular_velocity.x)
        stamps.append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)

    # the orchestrator's QoS: reliable, deep history (a best-effort reader loses samples)
    node.create_subscription(Imu, "gyro/rate", cb, STREAM_QOS)
    print("ready", flush=True)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
    finally:
        np.savez(
            out,
            index=np.array(idx, dtype=np.float64),
            received=np.array(rec, dtype=np.float64),
            stamp_ns=np.array(stamps, dtype=np.int64),
        )
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


@dataclass
class ChainRecord:
    """What one run of the device -> driver -> subscriber chain recorded."""

    first_index: int  # first frame index of the measuring window
    last_index: int  # one past the last
    window_s: float
    driver_cpu_s: float
    device_dropped_bytes: int
    device_blocked_writes: int
    device_max_block_s: float
    index: np.ndarray  # frame index of every received message
    received: np.ndarray  # monotonic s of its callback
    stamp_ns: np.ndarray  # its header stamp, int64 ns
    write_log: dict[int, float]  # frame index -> monotonic s of its write
    schedule_log: list[tuple[int, float, float]]  # (first index, sample time, period) per burst
    wall_minus_monotonic_ns: int


def stream_through_driver(
    duration: float,
    rate: int,
    *,
    clock_ppm: float = 0.0,
    during: Callable[[Any, float], None] | None = None,
) -> ChainRecord:
    """Run a simulated KVH on a pty -> gyro_driver process -> subscriber process.

    Args:
        duration: s of the measuring window (after 5 s of start-up).
        rate: data rate, Hz.
        clock_ppm: the simulated device crystal's rate error.
        during: called as ``during(gyro, duration)`` in the window instead of sleeping (it must
            return after ``duration`` s), to inject faults into the simulated device.
    """
    from nfs_ros.sim.devices import SimKvhGyro
    from nfs_ros.sim.world import SimParams, SimWorld

    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(100 + os.getpid() % 100)
    with tempfile.TemporaryDirectory(prefix="nfs_bench_") as tmp:
        world = SimWorld(SimParams(gyro__grade="ideal"))
        gyro = SimKvhGyro(
            world,
            f"{tmp}/gyro",
            data_rate_hz=rate,
            rate_source=float,
            log_writes=True,
            clock_ppm=clock_ppm,
        )
        gyro.start()
        out = f"{tmp}/received.npz"
        sub = subprocess.Popen(
            [sys.executable, "-m", "nfs_ros.bench.drivers", "--subscriber", out],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert sub.stdout is not None
        if sub.stdout.readline().strip() != "ready":
            raise RuntimeError("benchmark subscriber did not start")
        driver = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "nfs_ros.nodes.gyro_driver",
                "--ros-args",
                "-r",
                "__ns:=/bench",
                "-p",
                f"port:={gyro.path}",
                "-p",
                f"data_rate_hz:={rate}",
                "--log-level",
                "warn",
            ],
            env=env,
        )
        try:
            time.sleep(5.0)  # discovery and the configuration commands
            t_start = time.monotonic()
            first_index = gyro.frames_sent
            port = gyro.port
            dropped0, blocked0 = port.dropped_bytes, port.blocked_writes
            port.max_block_s = 0.0  # before the window: the pty filled while nobody read it
            cpu0 = _tree_cpu_seconds(driver.pid)
            if during is None:
                time.sleep(duration)
            else:
                during(gyro, duration)
            cpu1 = _tree_cpu_seconds(driver.pid)
            t_end = time.monotonic()
            last_index = gyro.frames_sent
            dropped, blocked = port.dropped_bytes - dropped0, port.blocked_writes - blocked0
            max_block = port.max_block_s
            time.sleep(1.0)  # let the last frames through
        finally:
            sub.send_signal(signal.SIGINT)
            sub.wait(timeout=30)
            driver.send_signal(signal.SIGINT)
            try:
                driver.wait(timeout=10)
            except subprocess.TimeoutExpired:
                driver.kill()
            gyro.close()
        with np.load(out) as received:
            return ChainRecord(
                first_index=first_index,
                last_index=last_index,
                window_s=t_end - t_start,
                driver_cpu_s=cpu1 - cpu0,
                device_dropped_bytes=dropped,
                device_blocked_writes=blocked,
                device_max_block_s=max_block,
                index=np.rint(received["index"]).astype(np.int64),
                received=received["received"],
                stamp_ns=received["stamp_ns"],
                write_log=dict(gyro.write_log or []),
                schedule_log=list(gyro.schedule_log or []),
                wall_minus_monotonic_ns=time.time_ns() - time.monotonic_ns(),
            )


def end_to_end(duration: float, rate: int) -> dict[str, Any]:
    """Run the three-process chain for ``duration`` s and measure it."""
    r = stream_through_driver(duration, rate)
    idx, rec, write_log = r.index, r.received, r.write_log
    first_index, last_index = r.first_index, r.last_index
    window = (idx >= first_index) & (idx < last_index)
    got = np.unique(idx[window])
    sent = last_index - first_index
    lat = np.array([t - write_log[i] for i, t in zip(idx[window], rec[window], strict=True)])
    return {
        "rate_hz": rate,
        "duration_s": r.window_s,
        "frames_sent": int(sent),
        "frames_received": int(got.size),
        "lost_samples": int(sent - got.size),
        "lost_device_side_approx": int(-(-r.device_dropped_bytes // kvh.FRAME_LEN)),
        "duplicates": int(window.sum() - got.size),
        "latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat.size else float("nan"),
        "latency_p99_ms": float(np.percentile(lat, 99) * 1e3) if lat.size else float("nan"),
        "latency_max_ms": float(lat.max() * 1e3) if lat.size else float("nan"),
        "driver_cpu_percent": 100.0 * r.driver_cpu_s / r.window_s,
        "device_dropped_bytes": r.device_dropped_bytes,
        "device_blocked_writes": r.device_blocked_writes,
        "device_max_block_ms": r.device_max_block_s * 1e3,
        "load_average_1min": os.getloadavg()[0],
    }


def run(args: argparse.Namespace) -> int:
    """``./nfs bench drivers``."""
    if args.subscriber:
        return _run_subscriber(args.subscriber)
    result: dict[str, Any] = {"parser": parser_throughput()}
    if not args.skip_e2e:
        result["end_to_end"] = end_to_end(args.duration, args.rate)
    targets = {
        "parser_x_line_rate >= 50": result["parser"]["parser_x_line_rate"] >= 50,
    }
    if "end_to_end" in result:
        e = result["end_to_end"]
        targets["lost_samples == 0"] = e["lost_samples"] == 0
        targets["driver_cpu_percent <= 20"] = e["driver_cpu_percent"] <= 20.0
    result["targets_met"] = targets
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    p = result["parser"]
    print("KVH parser")
    print(f"  parser           {p['parser_frames_per_s']:>12,.0f} frames/s")
    print(f"  921600-baud line {p['line_frames_per_s']:>12,.0f} frames/s")
    print(f"  ratio            {p['parser_x_line_rate']:>12.1f} x   (target >= 50 x)")
    if "end_to_end" in result:
        e = result["end_to_end"]
        print(f"End to end at {e['rate_hz']} Hz for {e['duration_s']:.1f} s")
        print(f"  frames sent      {e['frames_sent']:>12,}")
        print(f"  frames received  {e['frames_received']:>12,}")
        print(f"  lost samples     {e['lost_samples']:>12,}   (target 0)")
        print(f"    in the full pty{e['lost_device_side_approx']:>12,}   (about; rest: DDS side)")
        print(f"  latency p50      {e['latency_p50_ms']:>12.3f} ms")
        print(f"  latency p99      {e['latency_p99_ms']:>12.3f} ms")
        print(f"  latency max      {e['latency_max_ms']:>12.3f} ms")
        print(
            f"  driver CPU       {e['driver_cpu_percent']:>12.1f} % of one core (target <= 20 %)"
        )
        print(
            f"  pty bytes dropped{e['device_dropped_bytes']:>12,}   (device side, driver too slow)"
        )
        print(
            f"  pty full writes  {e['device_blocked_writes']:>12,}   "
            f"(longest wait {e['device_max_block_ms']:.1f} ms; dropped after 10 ms)"
        )
        print(f"  load average     {e['load_average_1min']:>12.2f}   (1 min, 2 cores)")
    print("targets: " + ", ".join(f"{k}: {'met' if v else 'MISSED'}" for k, v in targets.items()))
    return 0


if __name__ == "__main__":
    _parser = argparse.ArgumentParser(prog="python -m nfs_ros.bench.drivers")
    add_arguments(_parser)
    raise SystemExit(run(_parser.parse_args()))
