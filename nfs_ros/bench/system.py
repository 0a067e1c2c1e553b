"""`./nfs bench system`: 1 kHz ingestion, replay throughput, and the overhead of a fix.

- ingestion: the simulated rig and the real drivers in one process (`./nfs bringup --sim
  --nodes ...`), the orchestrator alone in another, a long four-position fix at 1000 Hz with
  recording on. Dropped samples are counted in the fix's own bag (every sample the orchestrator
  received is recorded) as whole-period gaps of the stamps; the driver's sequence-gap counter
  says what the device -> driver link lost, the orchestrator's `lost in transport` what DDS
  lost between the driver and the orchestrator. CPU and peak RSS are the
  orchestrator process's own.
- replay: `nfs_ros.bench.system_replay.bench_replay` (replay vs a plain rosbags loop).
- overhead: each scheme in the simulated system (stage 90°/s, ringing after each stop): (duration -
  planned dwell) / planned dwell, split into motion, settling (measured from the bag: where each
  dwell starts counting after its stop) and the rest; next to it the motion floor: the least
  time the stage (rate and acceleration limits) needs for the moves of the positions visited,
  over the planned dwell, the overhead no orchestration can go below.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from nfs_ros.core.schemes import planned_stops
from nfs_ros.core.types import SCHEMES
from nfs_ros.resources import config_dir
from nfs_ros.sim.world import SimParams, sim_parameters

#: the simulated stage's default acceleration, deg/s² (the overhead part can change it)
STAGE_ACCELERATION = float(SimParams().turntable__acceleration_deg_per_s2)
#: the simulated vehicle's heading, deg (the overhead part can change it)
SIM_AZIMUTH = float(SimParams().azimuth_deg)
DEVICES = ("inprocess", "process", "both")
TARGETS = {"dropped": 0, "orchestrator_cpu_percent": 25.0, "replay_ratio": 5.0, "overhead": 0.10}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.add_argument("--ingest-duration", type=float, default=600.0, help="s of 1 kHz fix")
    parser.add_argument("--replay-duration", type=float, default=600.0, help="s of bag")
    parser.add_argument("--overhead-dwell", type=float, default=30.0, help="s per position")
    parser.add_argument("--schemes", default=",".join(SCHEMES), help="schemes for overhead")
    parser.add_argument("--parts", default="ingestion,replay,overhead", help="which parts to run")
    parser.add_argument(
        "--stage-acceleration",
        type=float,
        default=STAGE_ACCELERATION,
        help="overhead: the simulated stage's acceleration, deg/s^2 (its rate stays 90 deg/s)",
    )
    parser.add_argument(
        "--azimuth",
        type=float,
        default=SIM_AZIMUTH,
        help="overhead: the simulated heading, deg (the adaptive fine pair, so its travel, "
        "follows it)",
    )
    parser.add_argument(
        "--devices",
        choices=DEVICES,
        default="inprocess",
        help="overhead: the simulated devices in the bringup's process (as `./nfs bringup "
        "--sim`), in one of their own (`./nfs sim`, as hardware would be), or both in turn",
    )


def run(args: argparse.Namespace) -> int:
    parts = {p.strip() for p in args.parts.split(",")}
    rows: list[dict[str, Any]] = []
    if "ingestion" in parts:
        rows.append(bench_ingestion(args.ingest_duration))
        _emit(rows[-1], args.json)
    if "replay" in parts:
        from nfs_ros.bench.system_replay import bench_replay

        replay = bench_replay(duration_s=args.replay_duration, rate_hz=1000.0)
        row = {"part": "replay", **replay, "target_ratio": TARGETS["replay_ratio"]}
        rows.append(row)
        _emit(row, args.json)
    if "overhead" in parts:
        schemes = [s.strip() for s in args.schemes.split(",") if s.strip()]
        where = ["inprocess", "process"] if args.devices == "both" else [args.devices]
        for devices in where:
            for row in bench_overhead(
                schemes, args.overhead_dwell, args.stage_acceleration, args.azimuth, devices
            ):
                rows.append(row)
                _emit(row, args.json)
    return 0


def _emit(row: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(row), flush=True)
        return
    print(f"== {row['part']}")
    for key, value in row.items():
        if key != "part":
            shown = f"{value:.4g}" if isinstance(value, float) else value
            print(f"  {key:<32} {shown}")
    sys.stdout.flush()


# -- ingestion ---------------------------------------------------------------------------------


def _python() -> list[str]:
    return [sys.executable]


def bench_ingestion(duration: float, rate_hz: int = 1000) -> dict[str, Any]:
    """A fix of ``duration`` s of dwell at ``rate_hz``, orchestrator in its own process."""
    import domain_coordinator
    import psutil

    dwell = duration / 4.0
    with domain_coordinator.domain_id() as domain, tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ)
        devices = subprocess.Popen(
            [
                *_python(), "-m", "nfs_ros.cli.main", "bringup", "--sim", "--domain-id",
                str(domain), "--nodes", "gyro_driver,inclinometer_driver,turntable",
            ],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        orchestrator = subprocess.Popen(
            [
                *_python(), "-m", "nfs_ros.nodes.orchestrator", "--ros-args",
                "-r", "__ns:=/nfs", "-p", f"bag_dir:={tmp}", "-p", "settle_time:=2.0",
                "-p", "scheme:=four_position", "-p", f"gyro.expected_rate_hz:={rate_hz}.0",
                "-p", "latitude_deg:=45.0",  # the sim bringup publishes no NavSatFix
            ],
            env=dict(env, ROS_DOMAIN_ID=str(domain)),
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            answer, cpu, wall, peak_rss, start_rss, driver = _ingest_fix(
                int(domain), dwell, psutil.Process(orchestrator.pid)
            )
        finally:
            for process in (orchestrator, devices):
                process.send_signal(2)  # SIGINT: a clean shutdown
            for process in (orchestrator, devices):
                try:
                    process.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    process.kill()
        if not answer.success:
            return {"part": "ingestion", "error": answer.message}
        bag = answer.message.rsplit("; bag ", 1)[1]
        counted = _count_drops(Path(bag), answer.fix, rate_hz)
    return {
        "part": "ingestion",
        "rate_hz": rate_hz,
        "dwell_total_s": float(sum(answer.fix.dwell_times) or answer.fix.measuring_time),
        **counted,
        "driver_lost_samples": int(driver.get("lost_samples", "-1")),
        "driver_crc_errors": int(driver.get("crc_errors", "-1")),
        # driver -> orchestrator over DDS: publication sequence-number gaps seen by its intake
        "lost_in_transport": int(driver.get("orchestrator_lost_in_transport", "-1")),
        "target_dropped": TARGETS["dropped"],
        "orchestrator_cpu_percent": 100.0 * cpu / wall,
        "target_cpu_percent": TARGETS["orchestrator_cpu_percent"],
        "orchestrator_peak_rss_mb": peak_rss / 1e6,
        "orchestrator_rss_at_start_mb": start_rss / 1e6,
        "fix_azimuth_deg": math.degrees(answer.fix.azimuth),
        "fix_sigma_deg": math.degrees(math.sqrt(answer.fix.variance)),
        "load_average_1min": os.getloadavg()[0],
    }


def _ingest_fix(
    domain: int, dwell: float, process: Any
) -> tuple[Any, float, float, int, int, dict[str, str]]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from nfs_interfaces.srv import FindNorth
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from nfs_ros.nodes.context import init_context

    context = init_context(domain)
    node = Node("bench_client", namespace="nfs", context=context)

    try:
        client = node.create_client(FindNorth, "find_north")
        if not client.wait_for_service(timeout_sec=30.0):
            raise RuntimeError("orchestrator did not come up")
        driver: dict[str, str] = {}

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for status in msg.status:
                if "/gyro_driver:" in status.name:  # "/NAMESPACE/gyro_driver: ..."
                    driver.update({kv.key: kv.value for kv in status.values})
                if "/orchestrator:" in status.name:  # its intake's count, beside the driver's
                    lost = {kv.key: kv.value for kv in status.values}.get("gyro lost in transport")
                    driver["orchestrator_lost_in_transport"] = lost or "-1"

        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
        time.sleep(3.0)  # every stream flowing before the fix
        start_rss = process.memory_info().rss
        cpu0 = sum(process.cpu_times()[:2])
        t0 = time.monotonic()
        future = client.call_async(FindNorth.Request(dwell_time=dwell))
        executor = SingleThreadedExecutor(context=context)
        rclpy.spin_until_future_complete(
            node, future, executor=executor, timeout_sec=dwell * 4 + 300
        )
        wall = time.monotonic() - t0
        cpu = sum(process.cpu_times()[:2]) - cpu0
        peak = _peak_rss(process.pid)
        answer = future.result()
        if answer is None:
            raise RuntimeError("no answer from find_north")
        rclpy.spin_once(node, executor=executor, timeout_sec=1.5)  # one more diagnostics round
        return answer, cpu, wall, peak, start_rss, driver
    finally:
        node.destroy_node()
        context.try_shutdown()


def _peak_rss(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return 0


def _count_drops(bag: Path, fix: Any, rate_hz: int) -> dict[str, Any]:
    """Samples missing in the recorded gyro stream, judged from the stamps' spacing."""
    from nfs_ros.bag.reader import read_bag

    contents = read_bag(bag)
    gyro = next(v for k, v in contents.imu.items() if k.endswith("gyro/rate"))
    stamps = np.sort(gyro.stamp)
    # The driver stamps samples from the device's counter (protocols/sample_clock.py), so a lost
    # sample is a gap of whole periods; the clock's period estimate may differ from the nominal
    # 1/rate by some ppm, which a count over the span would misread as loss or gain.
    steps = np.diff(stamps)
    # float64 seconds since the epoch resolve 238 ns, so single steps are quantised (their
    # median read 72.48 ppm short of 1 ms); the mean of the regular steps is not
    regular = steps[steps < 1.5 / rate_hz]
    period = float(np.mean(regular)) if regular.size else 1.0 / rate_hz
    missing = int(np.sum(np.maximum(np.rint(steps / period) - 1.0, 0.0))) if steps.size else 0
    return {
        "samples_recorded": int(stamps.size),
        "samples_expected": int(stamps.size) + missing,
        "dropped": missing,
        "largest_stamp_gap_ms": float(steps.max() * 1e3) if steps.size else 0.0,
        "stamp_period_vs_nominal_ppm": (period * rate_hz - 1.0) * 1e6,
    }


# -- overhead ----------------------------------------------------------------------------------


@contextlib.contextmanager
def _sim_process(values: dict[str, Any], directory: Path) -> Iterator[Path]:
    """`./nfs sim` with these sim.* values in a process of its own: the parameter file with its
    ports (and the site's latitude) while it runs; stopped with SIGINT."""
    from nfs_ros.bench.processes import nfs_command, write_params

    sim_file = write_params(directory / "sim.yaml", {"/**": values})
    ports = directory / "ports.yaml"
    process = subprocess.Popen(
        nfs_command("sim", "--json", "--params", str(sim_file), "--write-params", str(ports)),
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert process.stdout is not None
        if not process.stdout.readline():
            raise RuntimeError("./nfs sim did not come up")
        yield ports
    finally:
        process.send_signal(signal.SIGINT)
        process.wait(timeout=10.0)


def bench_overhead(
    schemes: list[str],
    dwell: float,
    acceleration: float = STAGE_ACCELERATION,
    azimuth: float = SIM_AZIMUTH,
    devices: str = "inprocess",
) -> list[dict[str, Any]]:
    """Each scheme once in the simulated system (the vehicle heading ``azimuth`` deg); overhead
    against the planned dwell time. ``devices``: the simulated devices in this process (as
    `./nfs bringup --sim`, their threads sharing its interpreter with the nodes) or in one of
    their own (`./nfs sim`: the nodes alone here, as with hardware)."""
    import domain_coordinator
    from nfs_interfaces.srv import FindNorth
    from rclpy.node import Node

    from nfs_ros.nodes.context import init_context
    from nfs_ros.nodes.system import NorthFinderSystem, SystemOptions, default_params_files

    rows = []
    sim = {"sim.turntable.acceleration_deg_per_s2": acceleration, "sim.azimuth_deg": azimuth}
    stage = SimParams.from_parameters({**sim_parameters(config_dir() / "sim.yaml"), **sim})
    with contextlib.ExitStack() as stack:
        domain = stack.enter_context(domain_coordinator.domain_id())
        tmp = stack.enter_context(tempfile.TemporaryDirectory())
        context = init_context(int(domain))
        # stream_timeout 5 s: on this shared 2-core machine a stream stalls for 2 s at times
        overrides: dict[str, dict[str, Any]] = {
            "orchestrator": {"bag_dir": tmp, "stream_timeout": 5.0}
        }
        if devices == "process":
            ports = stack.enter_context(_sim_process(sim, Path(tmp)))
            files = [*default_params_files(sim=False), ports]
            options = SystemOptions(params_files=files, overrides=overrides)
        else:
            options = SystemOptions(sim=True, overrides={**overrides, "sim": sim})
        system = NorthFinderSystem(options, context=context)
        try:
            system.start()
            node = Node("bench_overhead", namespace="nfs", context=context)
            assert system._executor is not None
            system._executor.add_node(node)
            client = node.create_client(FindNorth, "find_north")
            if not client.wait_for_service(timeout_sec=10.0):
                raise RuntimeError("orchestrator did not come up")
            time.sleep(2.0)
            config = system.orchestrator.config if system.orchestrator else None
            assert config is not None
            for scheme in schemes:
                future = client.call_async(FindNorth.Request(scheme=scheme, dwell_time=dwell))
                while not future.done():
                    time.sleep(0.1)
                answer = future.result()
                planned = _planned_dwell(scheme, dwell, config)
                row: dict[str, Any] = {"part": "overhead", "scheme": scheme, "devices": devices}
                row["stage_acceleration_deg_per_s2"] = acceleration
                row["azimuth_deg"] = azimuth
                if answer is None or not answer.success:
                    row["error"] = answer.message if answer is not None else "no answer"
                else:
                    fix = answer.fix
                    bag = Path(answer.message.rsplit("; bag ", 1)[1])
                    moving = _motion_time(bag)
                    settling = _settle_time(bag, config)
                    row.update(
                        planned_dwell_s=planned,
                        measured_dwell_s=fix.measuring_time,
                        duration_s=fix.duration,
                        overhead=(fix.duration - planned) / planned,
                        target_overhead=TARGETS["overhead"],
                        positions=len(fix.positions),
                        # where the time beyond the dwells goes: turntable motion and settling
                        # (measured: the settle test decides) are physics; the rest is the
                        # orchestration itself (incl. dwells that run past their plan)
                        motion_s=moving,
                        settle_s=settling,
                        orchestration_s=fix.duration - planned - moving - settling,
                        orchestration_overhead=(fix.duration - planned - moving - settling)
                        / planned,
                    )
                    floor = motion_floor(np.degrees(fix.positions), stage)
                    row.update(motion_floor_s=floor, overhead_floor=floor / planned)
                rows.append(row)
        finally:
            system.stop()
            context.try_shutdown()
    return rows


def motion_floor(positions_deg: Any, stage: Any, start_deg: float = 0.0) -> float:
    """The least time the moves between the visited positions can take: the shortest way round,
    each a trapezoid (or triangle) at the stage's rate and acceleration limits, no settling.
    Divided by the planned dwell, the overhead no orchestration can beat."""
    rate = float(stage.turntable__max_rate_deg_per_s)
    accel = float(stage.turntable__acceleration_deg_per_s2)
    total, here = 0.0, start_deg
    for angle in positions_deg:
        d = abs(math.remainder(float(angle) - here, 360.0))
        if d >= rate * rate / accel:  # accelerate to the rate limit, cruise, brake
            total += d / rate + rate / accel
        elif d > 1e-6:  # a triangle, short of the rate limit
            total += 2 * math.sqrt(d / accel)
        here = float(angle)
    return total


def _motion_time(bag: Path) -> float:
    """Seconds the turntable spent moving, from the fix's own joint states."""
    from nfs_ros.bag.reader import read_bag

    joints = next(iter(read_bag(bag).joints.values()))
    order = np.argsort(joints.stamp)
    stamps, angles = joints.stamp[order], joints.position[order]
    moving = np.abs(np.diff(angles)) > 1e-6
    return float(np.sum(np.diff(stamps)[moving]))


def _settle_time(bag: Path, config: Any) -> float:
    """Seconds between each stop (its segment's first joint state) and where its dwell counts,
    from the fix's own bag through the segmenter (the settle test decides, as live)."""
    from nfs_ros.bag.reader import read_bag
    from nfs_ros.bag.replay import find_dwells

    contents = read_bag(bag)
    segmenter, _ = find_dwells(contents, config)
    joints = next(iter(contents.joints.values()))
    order = np.argsort(joints.stamp)
    stamps, angles = joints.stamp[order], joints.position[order]
    total = 0.0
    for dwell in segmenter.dwells:
        # the stop: the first joint state of the stationary run that holds the dwell's start
        at = int(np.searchsorted(stamps, dwell.t_start, side="right")) - 1
        start = at
        while start > 0 and abs(angles[start - 1] - angles[at]) <= 1e-5:
            start -= 1
        total += max(0.0, dwell.t_start - float(stamps[start]))
    return total


def _planned_dwell(scheme: str, dwell: float, config: Any) -> float:
    return planned_stops(
        scheme,
        dwell,
        resolve_quadrant=config.resolve_quadrant,
        positions=config.multi_position_count,
    )[1]
