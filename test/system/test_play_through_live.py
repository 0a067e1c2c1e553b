"""A recorded fix replayed through the live graph: the player feeds a passive orchestrator."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from system_harness import angle_error_deg, wait_future

pytestmark = pytest.mark.system

BAGS = Path(__file__).resolve().parents[1] / "data" / "bags"
TRUTH = json.loads((BAGS / "truth.json").read_text())


SECOND = 1_000_000_000


def _fix_from_played_bag(
    bag: Path, truth: dict[str, Any], namespace: str, ros_context: Any, spinning_executor: Any
) -> Any:
    """The answer of a passive live orchestrator to one request while ``bag`` plays at 10x."""
    from nfs_interfaces.srv import FindNorth
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from nfs_ros.bag.player import play
    from nfs_ros.bag.reader import read_raw
    from nfs_ros.nodes.orchestrator import Orchestrator

    overrides = {
        "passive": True,
        "passive_idle_time": 1.0,
        "record": False,
        "settle_time": float(truth["settle_time"]),
        # the committed bags carry their NavSatFix as `fix` in the recorder's namespace
        # (/nfs/fix, /fix), from before navsat_topic's default became the absolute /fix
        "navsat_topic": "fix",
    }
    orchestrator = Orchestrator(
        namespace=namespace or "/",
        context=ros_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )
    client_node = Node("play_client", namespace=namespace or "/", context=ros_context)
    spinning_executor.add(orchestrator, client_node)
    assert orchestrator.start()
    client = client_node.create_client(FindNorth, "find_north")
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(FindNorth.Request())
    time.sleep(0.5)  # the request is in: observation has begun

    info, _ = read_raw(bag)
    raw_topics = [t for t in info if not t.endswith("heading")]  # the orchestrator makes those
    player = threading.Thread(
        target=lambda: play(bag, context=ros_context, rate=10.0, topics=raw_topics), daemon=True
    )
    player.start()
    answer = wait_future(future, 60.0)
    player.join(timeout=30.0)
    orchestrator.destroy_node()
    client_node.destroy_node()
    return answer


@pytest.mark.parametrize(
    ("name", "namespace"),
    [("four_position_az037_lat48", "nfs"), ("foreign_multi_position_az310_lat10", "")],
)
def test_played_bag_gives_the_fix_within_its_uncertainty(
    ros_context: Any, spinning_executor: Any, name: str, namespace: str
) -> None:
    truth = TRUTH[name]
    answer = _fix_from_played_bag(BAGS / name, truth, namespace, ros_context, spinning_executor)
    assert answer.success, answer.message
    fix = answer.fix
    sigma = math.degrees(math.sqrt(fix.variance))
    error = angle_error_deg(math.degrees(fix.azimuth), float(truth["azimuth_deg"]))
    assert abs(error) < 3.0 * sigma, f"{error:.3f} deg vs sigma {sigma:.3f}"
    assert fix.latitude == pytest.approx(math.radians(truth["latitude_deg"]), abs=1e-6)
    assert "NavSatFix" in answer.message
    assert fix.reliable, fix.warning


def test_gyro_stamped_back_is_flagged_live_as_in_replay(
    ros_context: Any, spinning_executor: Any, tmp_path: Path
) -> None:
    """The live stamp check (core/stamps.py in the orchestrator's segmenter), not replay's:
    a gyro block stamped 5 s back, played over DDS, makes the live fix unreliable with the
    reason replay gives for the same bag."""
    from nfs_ros.bag.replay import replay
    from nfs_ros.bench.bag_damage import copy_bag

    name = "four_position_az037_lat48"
    bag = tmp_path / "gyro_back"

    def back(topic: str, index: int, log: int, stamp: int) -> tuple[int, int]:
        return log, stamp - 5 * SECOND if 300 <= index < 320 else stamp

    copy_bag(BAGS / name, bag, back, ("gyro/rate",))
    replayed = replay(bag).fix
    assert not replayed.reliable and "gyro/rate: 20 samples" in replayed.warning
    answer = _fix_from_played_bag(bag, TRUTH[name], "nfs", ros_context, spinning_executor)
    assert answer.success, answer.message
    assert not answer.fix.reliable
    assert "gyro/rate:" in answer.fix.warning and "out of order" in answer.fix.warning
