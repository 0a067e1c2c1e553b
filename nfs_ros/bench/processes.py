"""A simulated bringup and `./nfs` clients as real processes, for fault injection.

`./nfs bench faults` and test/faults/ signal, freeze and kill these processes as a robot's
operator or its supervisor would; an observer node in this process watches the orchestrator's
``status`` the way any other ROS node would.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

PACKAGE_ROOT = Path(__file__).resolve().parents[2]

#: Fast physics and short dwells: a fix in a few seconds, a 250 Hz gyro to spare the CPU.
FAST_SIM: dict[str, dict[str, Any]] = {
    "orchestrator": {
        "dwell_time": 2.0,
        "settle_time": 0.3,
        "rotate_timeout": 5.0,
        "scheme": "four_position",
    },
    "gyro_driver": {"data_rate_hz": 250},
    "/**": {
        "sim.azimuth_deg": 123.4,
        "sim.latitude_deg": 40.0,
        "sim.turntable.max_rate_deg_per_s": 360.0,
        "sim.turntable.acceleration_deg_per_s2": 1440.0,
        "sim.turntable.settle_time": 0.05,
    },
}


def nfs_command(*args: str) -> list[str]:
    """`./nfs ARGS` as this interpreter runs it (the environment is already the project's)."""
    return [sys.executable, "-m", "nfs_ros.cli.main", *args]


def write_params(path: Path, nodes: dict[str, dict[str, Any]]) -> Path:
    """A ROS parameter file: one ``/**/node: ros__parameters:`` section per entry (a key that
    starts with ``/`` as given): rcl applies ``/**/node`` to the node in any namespace."""
    document = {
        name if name.startswith("/") else f"/**/{name}": {"ros__parameters": nested(values)}
        for name, values in nodes.items()
    }
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


def nested(values: dict[str, Any]) -> dict[str, Any]:
    """Dotted names as the nested mappings of a ROS parameter file."""
    tree: dict[str, Any] = {}
    for name, value in values.items():
        *groups, leaf = name.split(".")
        node = tree
        for group in groups:
            node = node.setdefault(group, {})
        node[leaf] = value
    return tree


@dataclass
class Finished:
    """How a process ended: exit code, output, and seconds from ``since`` to its end."""

    returncode: int
    stdout: str
    stderr: str
    waited: float

    @property
    def one_clear_line(self) -> bool:
        """A refusal users can read: exactly one non-empty stderr line, no traceback."""
        lines = [line for line in self.stderr.replace("\r", "\n").splitlines() if line.strip()]
        lines = [line for line in lines if not line.lstrip().startswith("[")]  # progress bar
        return len(lines) == 1 and "Traceback" not in self.stderr


class Process:
    """A child process in its own session (signals reach it alone), output to files."""

    def __init__(self, argv: Sequence[str], workdir: Path, name: str) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.name = name
        self.out_path = workdir / f"{name}.out"
        self.err_path = workdir / f"{name}.err"
        with self.out_path.open("w") as out, self.err_path.open("w") as err:
            self.popen = subprocess.Popen(
                list(argv),
                cwd=PACKAGE_ROOT,
                stdout=out,
                stderr=err,
                stdin=subprocess.DEVNULL,
                env=dict(os.environ),
                start_new_session=True,
            )

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")

    def signal(self, signum: int) -> None:
        if self.alive():
            os.kill(self.pid, signum)

    def wait(self, timeout: float, since: float | None = None) -> Finished | None:
        """Wait up to ``timeout`` s; None when it is still running."""
        start = time.monotonic() if since is None else since
        try:
            code = self.popen.wait(timeout=max(0.0, timeout - (time.monotonic() - start)))
        except subprocess.TimeoutExpired:
            return None
        return Finished(code, self.stdout(), self.stderr(), time.monotonic() - start)

    def end(self, timeout: float = 10.0) -> None:
        """Ctrl-C, then SIGKILL if it lingers; waits for it."""
        if not self.alive():
            return
        self.signal(signal.SIGINT)
        if self.wait(timeout) is None:
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGKILL)
            self.popen.wait(timeout=10.0)


def run_nfs(args: Sequence[str], workdir: Path, name: str, timeout: float = 120.0) -> Finished:
    """Run an `./nfs` command to its end (killed after ``timeout``; then returncode -9)."""
    process = Process(nfs_command(*args), workdir, name)
    finished = process.wait(timeout)
    if finished is None:
        process.end(1.0)
        return Finished(-9, process.stdout(), process.stderr(), timeout)
    return finished


class Observer:
    """A node in this process, on the system's domain: the orchestrator's status, and the
    first message of each device stream (for readiness)."""

    def __init__(self, domain_id: int, namespace: str = "nfs") -> None:
        import rclpy
        from nfs_interfaces.msg import NorthFinderStatus
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node("nfs_fault_observer", namespace=namespace, context=self.context)
        self.statuses: list[Any] = []
        self.node.create_subscription(NorthFinderStatus, "status", self.statuses.append, 50)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True, name="observer")
        self._thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        with contextlib.suppress(ExternalShutdownException):
            self.executor.spin()

    def state_seen(self, names: Sequence[str], after: int = 0, position: int = 0) -> bool:
        return any(
            s.state_name in names and s.position_index >= position for s in self.statuses[after:]
        )

    def last_state(self) -> str:
        return self.statuses[-1].state_name if self.statuses else ""

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


def wait_until(predicate: Callable[[], bool], timeout: float) -> bool:
    """Poll ``predicate`` every 20 ms for up to ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


class Bringup:
    """`./nfs bringup --sim` in a child process, with fast physics and short dwells."""

    def __init__(
        self,
        workdir: Path,
        domain_id: int,
        overrides: dict[str, dict[str, Any]] | None = None,
        name: str = "bringup",
    ) -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        nodes = {key: dict(values) for key, values in FAST_SIM.items()}
        nodes["orchestrator"]["bag_dir"] = str(workdir / "bags")
        for key, values in (overrides or {}).items():
            nodes.setdefault(key, {}).update(values)
        self.workdir = workdir
        self.domain_id = domain_id
        self.bag_dir = Path(nodes["orchestrator"]["bag_dir"])
        params = write_params(workdir / f"{name}_params.yaml", nodes)
        self.process = Process(
            nfs_command(
                "bringup", "--sim", "--domain-id", str(domain_id), "--params", str(params)
            ),
            workdir,
            name,
        )

    def wait_running(self, timeout: float = 60.0) -> None:
        """Until the bringup says it runs.

        Raises:
            RuntimeError: it ended or did not say so in time.
        """
        ok = wait_until(
            lambda: "running in" in self.process.stdout() or not self.process.alive(), timeout
        )
        if not ok or not self.process.alive():
            raise RuntimeError(f"bringup did not start: {self.process.stderr()[-2000:]}")

    def client(self, *args: str, name: str = "client") -> Process:
        """`./nfs find-north ARGS` against this system, started now."""
        argv = nfs_command("find-north", "--domain-id", str(self.domain_id), *args)
        return Process(argv, self.workdir, name)

    def find_north(self, *args: str, timeout: float = 90.0, name: str = "call") -> Finished:
        process = self.client(*args, name=name)
        finished = process.wait(timeout)
        if finished is None:
            process.end(1.0)
            return Finished(-9, process.stdout(), process.stderr(), timeout)
        return finished

    def stop(self) -> None:
        self.process.end()
