"""Cancel during a move stops the turntable at once (`turntable/stop`), then homes."""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from nfs_ros.bench.inprocess import InProcessSystem
from nfs_ros.bench.processes import wait_until

pytestmark = pytest.mark.system

SLOW_TABLE = {"sim": {"sim.turntable.max_rate_deg_per_s": 20.0}}  # a 90 deg move takes 4.5 s


def test_cancel_mid_move_stops_the_table_then_homes(ros_domain_id: int, tmp_path: Path) -> None:
    from nfs_interfaces.action import FindNorth
    from rclpy.action import ActionClient
    from rclpy.node import Node

    with InProcessSystem(ros_domain_id, tmp_path, SLOW_TABLE) as rig:
        system = rig.system
        node = Node("cancel_client", namespace="nfs", context=rig.context)
        system._executor.add_node(node)
        client = ActionClient(node, FindNorth, "find_north")
        assert client.wait_for_server(timeout_sec=10.0)
        world = system.rig.world
        goal_future = client.send_goal_async(FindNorth.Goal(dwell_time=1.0))
        assert wait_until(goal_future.done, 10.0)
        goal = goal_future.result()
        assert goal.accepted
        # mid-way through the first move (0 -> 90 deg): a third of the way
        assert wait_until(lambda: world.turntable_state()[0] > math.radians(30.0), 30.0)
        goal.cancel_goal_async()
        result_future = goal.get_result_async()
        stopped_at = math.nan

        def stopped() -> bool:
            nonlocal stopped_at
            first = world.turntable_state()[0]
            time.sleep(0.2)
            stopped_at = world.turntable_state()[0]
            return abs(stopped_at - first) < math.radians(0.05) or result_future.done()

        assert wait_until(stopped, 10.0)
        # it stopped short of the target instead of finishing the move, then went home
        assert stopped_at < math.radians(85.0) or result_future.done()
        assert wait_until(result_future.done, 30.0)
        result = result_future.result().result
        assert not result.success
        assert "cancelled during a move" in result.message and "stopped" in result.message
        assert wait_until(lambda: abs(world.turntable_state()[0]) < 1e-3, 30.0)
        node.destroy_node()
