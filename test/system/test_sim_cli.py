"""`./nfs sim`: the simulated devices in a process of their own, a bringup talking to them as
to hardware (the drivers' ports and the site's latitude from the file the command writes)."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from system_harness import angle_error_deg, wait_until

from nfs_ros.bench.processes import FAST_SIM, write_params

pytestmark = pytest.mark.system


def test_a_bringup_in_another_process_finds_north_on_the_simulated_devices(
    ros_context: Any, tmp_path: Path
) -> None:
    from nfs_interfaces.srv import FindNorth
    from rclpy.node import Node

    from nfs_ros.nodes.system import NorthFinderSystem, SystemOptions, default_params_files

    sim_file = write_params(tmp_path / "sim.yaml", {"/**": FAST_SIM["/**"]})
    ports_file = tmp_path / "ports.yaml"
    sim = subprocess.Popen(
        [sys.executable, "-m", "nfs_ros.cli.main", "sim", "--json", "--params", str(sim_file),
         "--write-params", str(ports_file)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert sim.stdout is not None
        up = json.loads(sim.stdout.readline())
        assert ports_file.exists() and all(Path(p).exists() for p in up["ports"].values())
        overrides = {
            "orchestrator": {**FAST_SIM["orchestrator"], "bag_dir": str(tmp_path / "bags")},
            "gyro_driver": FAST_SIM["gyro_driver"],
        }
        options = SystemOptions(
            params_files=[*default_params_files(sim=False), ports_file], overrides=overrides
        )
        with NorthFinderSystem(options, context=ros_context) as system:
            client = Node("sim_cli_client", namespace="nfs", context=ros_context)
            assert system._executor is not None
            system._executor.add_node(client)
            find = client.create_client(FindNorth, "find_north")
            assert find.wait_for_service(timeout_sec=10.0)
            future = find.call_async(FindNorth.Request())
            wait_until(future.done, 60.0, "the fix")
            answer = future.result()
            assert answer is not None and answer.success, answer
            assert answer.fix.latitude == pytest.approx(math.radians(up["latitude_deg"]))
            error = angle_error_deg(math.degrees(answer.fix.azimuth), up["truth_azimuth_deg"])
            assert abs(error) < 5.0 * math.degrees(math.sqrt(answer.fix.variance))
            client.destroy_node()
    finally:
        sim.send_signal(signal.SIGINT)
        _, err = sim.communicate(timeout=10.0)
    assert sim.returncode == 0 and "Traceback" not in err, err[-2000:]
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline and any(Path(p).exists() for p in up["ports"].values()):
        time.sleep(0.05)
    assert not any(Path(p).exists() for p in up["ports"].values())  # the ports are gone
