"""Faults during a fix end in a clear failure: turntable home, no fix published, bag intact."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from system_harness import Harness, angle_error_deg, wait_until

from nfs_ros.sim.physics import BaseTilt

pytestmark = pytest.mark.system


def call_in_background(harness: Harness, **fields: Any) -> tuple[threading.Thread, list[Any]]:
    answers: list[Any] = []

    def call() -> None:
        try:
            answers.append(harness.call_find_north(**fields))
        except BaseException as exc:  # pytest.fail in a thread: the test reports no answer
            answers.append(exc)

    thread = threading.Thread(target=call, daemon=True)
    thread.start()
    return thread, answers


def wait_measuring(harness: Harness, position: int) -> None:
    wait_until(
        lambda: any(
            s.state_name == "measuring" and s.position_index >= position
            for s in list(harness.statuses)
        ),
        30.0,
        f"measuring at position {position}",
    )


def assert_failed_cleanly(
    harness: Harness, answer: Any, reason: str, *, min_samples: int = 100
) -> None:
    from nfs_ros.bag.reader import read_bag

    assert not isinstance(answer, BaseException), f"the call itself failed: {answer!r}"
    assert not answer.success
    assert reason in answer.message, answer.message
    wait_until(lambda: abs(harness.turntable_angle()) < 1e-3, 15.0, "the turntable at home")
    assert harness.headings == []
    wait_until(
        lambda: any(s.state_name == "failed" for s in list(harness.statuses)), 5.0, "failed"
    )
    failed = [s for s in harness.statuses if s.state_name == "failed"][-1]
    assert reason in failed.last_failure
    bags = sorted(harness.bag_dir.iterdir())
    assert len(bags) == 1
    contents = read_bag(bags[0])  # closed properly: no truncation allowed
    assert contents.complete
    gyro = next(v for k, v in contents.imu.items() if k.endswith("gyro/rate"))
    assert gyro.stamp.size >= min_samples


def test_gyro_stops_mid_dwell(harness: Harness) -> None:
    thread, answers = call_in_background(harness, dwell_time=4.0)
    wait_measuring(harness, 1)
    harness.system.rig.gyro.pause()
    thread.join(timeout=30.0)
    harness.system.rig.gyro.resume()
    assert answers, "no answer"
    assert_failed_cleanly(harness, answers[0], "gyro/rate silent")


def test_turntable_stalls(harness: Harness) -> None:
    thread, answers = call_in_background(harness, dwell_time=2.0)
    wait_measuring(harness, 0)
    world = harness.system.rig.world
    world.set_stalled(True)
    thread.join(timeout=10.0)
    # While it is stalled the answer must already have come (rotate times out and says why).
    world.set_stalled(False)
    thread.join(timeout=30.0)
    assert answers, "no answer"
    assert_failed_cleanly(harness, answers[0], "turntable failed to reach")


def test_a_bump_during_a_dwell_is_cut_out_and_the_fix_recovers(harness: Harness) -> None:
    """The disturbed span is cut out, the dwell extended ("disturbed, extending"), the fix
    succeeds, and its bag replays to the same fix (the segmenter cuts the same samples)."""
    from nfs_ros.bag.check import check_bag
    from nfs_ros.bag.replay import replay

    thread, answers = call_in_background(harness, dwell_time=4.0)
    wait_measuring(harness, 1)
    time.sleep(1.5)  # inside the 4 s dwell at position 1
    harness.system.rig.world.bump(math.radians(0.2), 0.3)  # 0.2 deg/s for 0.3 s
    thread.join(timeout=60.0)
    assert answers, "no answer"
    answer = answers[0]
    assert not isinstance(answer, BaseException), f"the call itself failed: {answer!r}"
    assert answer.success, answer.message
    sigma = math.sqrt(answer.fix.variance)
    error = angle_error_deg(math.degrees(answer.fix.azimuth), harness.truth_deg)
    assert abs(error) < 5.0 * math.degrees(sigma), (error, sigma)
    assert any(s.state_name == "disturbed, extending" for s in list(harness.statuses))
    bag = answer.message.rsplit("; bag ", 1)[1]
    again = replay(bag)
    cut = [d for d in again.dwells if d.cut_time > 0.0]
    assert len(cut) == 1 and cut[0].duration >= 4.0 - 0.1, again.dwells
    assert check_bag(Path(bag)).ok
    # reliable, with the caution of a cut, live and in replay alike
    assert answer.fix.reliable and "caution: disturbed:" in answer.message
    assert again.fix.reliable and again.fix.warning == answer.fix.warning != ""


def test_busy_request_is_refused(harness: Harness) -> None:
    thread, answers = call_in_background(harness, dwell_time=2.0)
    wait_measuring(harness, 0)
    second = harness.call_find_north()
    assert not second.success and "busy" in second.message
    thread.join(timeout=60.0)
    assert answers and answers[0].success, answers


@pytest.mark.orchestrator(**{"tilt.limit_deg": 0.5})
def test_platform_tilted_beyond_the_limit_is_refused(harness: Harness) -> None:
    harness.system.rig.world.base = BaseTilt(math.radians(0.8), 0.0)
    answer = harness.call_find_north(dwell_time=2.0)
    assert_failed_cleanly(harness, answer, "beyond tilt.limit_deg", min_samples=1)


def test_shutdown_mid_fix_closes_the_bag(harness: Harness) -> None:
    """Ctrl-C in the bringup ends in system.stop(): the fix's bag is closed, not truncated."""
    from nfs_interfaces.srv import FindNorth
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from system_harness import wait_future

    from nfs_ros.bag.reader import read_bag

    # the caller spins on its own (a client process, as for a bringup's Ctrl-C): the system's
    # executor stops here, and the answer must still reach it
    caller = Node("shutdown_caller", namespace="nfs", context=harness.client.context)
    executor = SingleThreadedExecutor(context=caller.context)
    executor.add_node(caller)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        service = caller.create_client(FindNorth, "find_north")
        assert service.wait_for_service(timeout_sec=10.0)
        future = service.call_async(FindNorth.Request(dwell_time=5.0))
        wait_measuring(harness, 1)
        harness.system.stop()  # the fix ends as a cancel does, while callbacks still run
        answer = wait_future(future, 20.0)
    finally:
        executor.shutdown(timeout_sec=5.0)
        caller.destroy_node()
    assert not answer.success and "cancelled" in answer.message, answer.message
    bags = sorted(harness.bag_dir.iterdir())
    assert len(bags) == 1
    contents = read_bag(bags[0])
    assert contents.complete
    gyro = next(v for k, v in contents.imu.items() if k.endswith("gyro/rate"))
    assert gyro.stamp.size > 100
