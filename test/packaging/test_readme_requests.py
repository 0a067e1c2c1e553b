"""The README's `ros2 service call` and `ros2 action send_goal` lines, sent as written (ros2cli
is not installable here: the same names, types and YAML requests through rclpy) to a fresh
`bringup --sim` started from its installed console script: both answer with a fix, the
latitude from the simulated GNSS receiver on the default NavSatFix topic."""

from __future__ import annotations

import functools
import importlib
import os
import re
import shlex
import subprocess
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml
from ament_index_python.packages import get_package_prefix
from lifecycle_msgs.msg import State as LifecycleState
from lifecycle_msgs.srv import GetState

if TYPE_CHECKING:
    from rclpy.context import Context

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT = 120.0  # s: a start-up and a two-position fix on a loaded 2-core machine


def readme_command(verb: str) -> list[str]:
    """The README's one `ros2 <verb> ...` line, split as a shell would."""
    lines = [
        line.strip()
        for line in (ROOT / "README.md").read_text().splitlines()
        if line.strip().startswith(f"ros2 {verb} ")
    ]
    assert len(lines) == 1, lines
    return shlex.split(lines[0])


def interface(type_name: str) -> Any:
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _mark(seen: set[str], topic: str, _message: Any) -> None:
    seen.add(topic)


def filled(message: Any, fields: dict[str, Any]) -> Any:
    for key, value in fields.items():
        setattr(message, key, value)
    return message


def test_readme_service_call_and_action_goal_work_as_written(
    ros_context: Context, ros_domain_id: int, tmp_path: Path
) -> None:
    from rclpy.action import ActionClient
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import Imu, JointState

    service = readme_command("service call")[3:]
    action = [arg for arg in readme_command("action send_goal")[3:] if arg != "--feedback"]
    bringup = Path(get_package_prefix("nfs_ros")) / "lib" / "nfs_ros" / "bringup"
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain_id)}
    process = subprocess.Popen(
        [str(bringup), "--sim"], cwd=tmp_path, env=env,
        stdout=subprocess.DEVNULL, stderr=(tmp_path / "bringup.log").open("w"),
    )  # fmt: skip
    node = Node("readme_user", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        # a robot's script waits for the streams before asking (start-up readiness: issue 11)
        seen: set[str] = set()
        for topic, msg_type in (
            ("/nfs/gyro/rate", Imu),
            ("/nfs/inclinometer/tilt", Imu),
            ("/nfs/turntable/joint_states", JointState),
        ):
            node.create_subscription(msg_type, topic, functools.partial(_mark, seen, topic), 10)
        deadline = time.monotonic() + TIMEOUT
        while len(seen) < 3 and time.monotonic() < deadline and process.poll() is None:
            executor.spin_once(timeout_sec=0.2)
        assert len(seen) == 3, (seen, (tmp_path / "bringup.log").read_text()[-2000:])

        # the service appears on configure, requests are served once active (lifecycle): wait
        get_state = node.create_client(GetState, "/nfs/orchestrator/get_state")
        assert get_state.wait_for_service(timeout_sec=TIMEOUT)
        state = None
        while state != LifecycleState.PRIMARY_STATE_ACTIVE and time.monotonic() < deadline:
            asked = get_state.call_async(GetState.Request())
            executor.spin_until_future_complete(asked, timeout_sec=2.0)
            state = asked.result().current_state.id if asked.result() is not None else None
        assert state == LifecycleState.PRIMARY_STATE_ACTIVE, state

        name, type_name, request = service
        assert re.fullmatch(r"/nfs/find_north", name) and type_name.endswith("srv/FindNorth")
        srv_type = interface(type_name)
        client = node.create_client(srv_type, name)
        assert client.wait_for_service(timeout_sec=TIMEOUT)
        future = client.call_async(filled(srv_type.Request(), yaml.safe_load(request)))
        executor.spin_until_future_complete(future, timeout_sec=TIMEOUT)
        response = future.result()
        assert response is not None and response.success, response
        assert response.fix.scheme == "two_position" and response.fix.latitude != 0.0

        name, type_name, goal = action
        action_type = interface(type_name)
        action_client = ActionClient(node, action_type, name)
        assert action_client.wait_for_server(timeout_sec=TIMEOUT)
        feedback: list[Any] = []
        sent = action_client.send_goal_async(
            filled(action_type.Goal(), yaml.safe_load(goal)), feedback_callback=feedback.append
        )
        executor.spin_until_future_complete(sent, timeout_sec=TIMEOUT)
        handle = sent.result()
        assert handle is not None and handle.accepted
        result_future = handle.get_result_async()
        executor.spin_until_future_complete(result_future, timeout_sec=TIMEOUT)
        result = result_future.result()
        assert result is not None and result.result.success, result
        assert feedback, "no feedback"
        action_client.destroy()
    finally:
        executor.shutdown()
        node.destroy_node()
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
