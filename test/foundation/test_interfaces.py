"""The generated interfaces carry CONTRACT.md section 3's fields, and round-trip over real DDS."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest

# CONTRACT.md section 3: the minimum every interface must carry, with rosidl's type names.
NORTH_FIX_CONTRACT = {
    "header": "std_msgs/Header",
    "azimuth": "double",
    "variance": "double",
    "yaw_enu": "double",
    "latitude": "double",
    "scheme": "string",
    "ambiguous": "boolean",
    "azimuth_alternative": "double",
    "variance_noise": "double",
    "variance_drift": "double",
    "variance_scale_factor": "double",
    "variance_tilt": "double",
    "variance_indexing": "double",
    "variance_latitude": "double",
    "gyro_bias": "double",
    "duration": "double",
}
ROTATE_REQUEST = {"angle": "double", "relative": "boolean", "timeout": "double"}
ROTATE_RESPONSE = {"success": "boolean", "message": "string", "angle": "double"}
FIND_NORTH_REQUEST = {
    "scheme": "string",
    "dwell_time": "double",
    "use_latitude": "boolean",
    "latitude": "double",
}
FIND_NORTH_RESPONSE = {
    "success": "boolean",
    "message": "string",
    "fix": "nfs_interfaces/NorthFix",
}
STATUS_MINIMUM = {
    "state": "uint8",
    "position_index": "uint32",
    "position_count": "uint32",
    "progress": "double",
    "last_failure": "string",
}


def assert_carries(message_type: Any, expected: dict[str, str]) -> None:
    fields = message_type.get_fields_and_field_types()
    for name, type_name in expected.items():
        assert name in fields, f"{message_type.__name__} lacks field {name}"
        assert fields[name] == type_name, f"{message_type.__name__}.{name} is {fields[name]}"


def test_north_fix_fields() -> None:
    from nfs_interfaces.msg import NorthFix

    assert_carries(NorthFix, NORTH_FIX_CONTRACT)


def test_service_and_action_fields() -> None:
    from nfs_interfaces.action import FindNorth as FindNorthAction
    from nfs_interfaces.srv import FindNorth, Rotate

    assert_carries(Rotate.Request, ROTATE_REQUEST)
    assert_carries(Rotate.Response, ROTATE_RESPONSE)
    assert_carries(FindNorth.Request, FIND_NORTH_REQUEST)
    assert_carries(FindNorth.Response, FIND_NORTH_RESPONSE)
    assert_carries(FindNorthAction.Goal, FIND_NORTH_REQUEST)
    assert_carries(FindNorthAction.Result, FIND_NORTH_RESPONSE)
    feedback = FindNorthAction.Feedback.get_fields_and_field_types()
    assert {"phase", "position_index", "position_count", "progress"} <= set(feedback)


def test_status_states() -> None:
    from nfs_interfaces.msg import NorthFinderStatus

    assert_carries(NorthFinderStatus, STATUS_MINIMUM)
    states = [
        "IDLE", "ROTATING", "SETTLING", "MEASURING", "SOLVING", "DONE", "FAILED",
    ]  # fmt: skip
    values = [getattr(NorthFinderStatus, f"STATE_{name}") for name in states]
    assert len(set(values)) == len(states)


def test_request_defaults_are_not_silently_wrong() -> None:
    """An empty FindNorth request means 'configured defaults', never latitude 0 used as given."""
    from nfs_interfaces.srv import FindNorth

    request = FindNorth.Request()
    assert request.scheme == ""
    assert request.dwell_time == 0.0
    assert request.use_latitude is False


def wait_for(future: Any, timeout: float) -> Any:
    deadline = time.monotonic() + timeout
    while not future.done():
        if time.monotonic() > deadline:
            pytest.fail("no answer over DDS within the timeout")
        time.sleep(0.01)
    return future.result()


def test_rotate_and_find_north_round_trip_over_dds(
    ros_context: Any, spinning_executor: Any
) -> None:
    """Two nodes in one process, private context and domain: both services answer intact."""
    from nfs_interfaces.msg import NorthFix
    from nfs_interfaces.srv import FindNorth, Rotate
    from rclpy.node import Node

    server = Node("contract_server", context=ros_context)
    client_node = Node("contract_client", context=ros_context)

    def rotate(request: Rotate.Request, response: Rotate.Response) -> Rotate.Response:
        response.success = not request.relative
        response.message = f"timeout {request.timeout}"
        response.angle = request.angle + 0.25
        return response

    def find_north(request: FindNorth.Request, response: FindNorth.Response) -> FindNorth.Response:
        response.success = True
        response.message = request.scheme
        response.fix = NorthFix(
            azimuth=request.latitude * 2.0,
            variance=1e-6,
            scheme=request.scheme,
            azimuth_alternative=math.nan,
            positions=[0.0, math.pi],
        )
        return response

    server.create_service(Rotate, "turntable/rotate", rotate)
    server.create_service(FindNorth, "find_north", find_north)
    rotate_client = client_node.create_client(Rotate, "turntable/rotate")
    find_client = client_node.create_client(FindNorth, "find_north")
    spinning_executor.add(server, client_node)
    assert rotate_client.wait_for_service(timeout_sec=10.0)
    assert find_client.wait_for_service(timeout_sec=10.0)

    rotated = wait_for(
        rotate_client.call_async(Rotate.Request(angle=1.5, relative=False, timeout=3.0)), 10.0
    )
    assert rotated.success is True
    assert rotated.angle == pytest.approx(1.75)
    assert rotated.message == "timeout 3.0"

    answer = wait_for(
        find_client.call_async(
            FindNorth.Request(scheme="four_position", use_latitude=True, latitude=0.5)
        ),
        10.0,
    )
    assert answer.success is True
    assert answer.fix.scheme == "four_position"
    assert answer.fix.azimuth == pytest.approx(1.0)
    assert math.isnan(answer.fix.azimuth_alternative)
    assert list(answer.fix.positions) == pytest.approx([0.0, math.pi])
    server.destroy_node()
    client_node.destroy_node()
