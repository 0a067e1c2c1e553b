"""A fix through the real graph: simulated devices, real drivers over ptys, DDS, the bag."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import pytest
from system_harness import Harness, angle_error_deg, wait_until

pytestmark = pytest.mark.system


def test_service_fix_is_correct_published_recorded_and_replays_exactly(harness: Harness) -> None:
    from foxglove import foxglove_read

    from nfs_ros.bag.check import check_bag
    from nfs_ros.bag.replay import replay

    answer = harness.call_find_north()
    assert answer.success, answer.message
    fix = answer.fix
    sigma_deg = math.degrees(math.sqrt(fix.variance))
    error = angle_error_deg(math.degrees(fix.azimuth), harness.truth_deg)
    assert abs(error) < 4.0 * sigma_deg, f"error {error:.3f} deg vs sigma {sigma_deg:.3f}"
    assert fix.scheme == "four_position"
    assert fix.latitude == pytest.approx(math.radians(40.0))  # from the simulated NavSatFix
    assert len(fix.positions) == 4
    budget = sum(
        getattr(fix, f"variance_{k}")
        for k in ("noise", "drift", "scale_factor", "tilt", "indexing", "latitude")
    )
    assert budget == pytest.approx(fix.variance, rel=1e-9)
    assert math.isnan(fix.azimuth_alternative) and not fix.ambiguous
    assert fix.yaw_enu == pytest.approx(math.remainder(math.pi / 2 - fix.azimuth, 2 * math.pi))

    wait_until(lambda: len(harness.headings) == 1, 5.0, "the heading message")
    assert harness.headings[0].azimuth == fix.azimuth
    wait_until(lambda: abs(harness.turntable_angle()) < 1e-3, 10.0, "the turntable at home")
    assert any(s.state_name == "measuring" for s in harness.statuses)
    assert any(s.state_name == "done" for s in harness.statuses)

    # The bag the fix recorded replays offline, by itself, to the same fix.
    bag = answer.message.rsplit("; bag ", 1)[1]
    again = replay(bag)
    assert again.params_source.startswith("recorded in the bag")
    assert repr(again.params) == repr(harness.system.orchestrator.config)  # NaN latitude
    assert again.azimuth == pytest.approx(fix.azimuth, abs=1e-9)
    assert again.fix.variance == pytest.approx(fix.variance, rel=1e-9)
    assert again.scheme_source == "recorded NorthFix"
    assert len(again.dwells) == 4
    assert check_bag(Path(bag)).ok
    counts, _ = foxglove_read(Path(bag))  # as Foxglove's tools read it, CRCs and schemas
    assert counts["/nfs/heading"] == 1 and counts["/nfs/gyro/rate"] > 1000


def test_action_gives_feedback_and_a_fix(harness: Harness) -> None:
    from nfs_interfaces.action import FindNorth
    from rclpy.action import ActionClient
    from system_harness import wait_future

    client = ActionClient(harness.client, FindNorth, "find_north")
    assert client.wait_for_server(timeout_sec=10.0)
    feedback: list[Any] = []
    goal = wait_future(
        client.send_goal_async(
            FindNorth.Goal(scheme="two_position", dwell_time=2.0),
            feedback_callback=lambda m: feedback.append(m.feedback),
        ),
        10.0,
    )
    assert goal.accepted
    result = wait_future(goal.get_result_async(), 60.0).result
    assert result.success, result.message
    error = angle_error_deg(math.degrees(result.fix.azimuth), harness.truth_deg)
    assert abs(error) < 4.0 * math.degrees(math.sqrt(result.fix.variance))
    assert not result.fix.ambiguous  # the quadrant position resolved the sign
    assert len(result.fix.positions) == 3
    phases = {f.phase for f in feedback}
    assert {"rotating", "measuring"} <= phases
    progress = [f.progress for f in feedback]
    assert progress == sorted(progress) and progress[0] >= 0.0 and progress[-1] <= 1.0
    assert max(f.position_count for f in feedback) == 3


def test_cancel_stops_returns_home_publishes_nothing(harness: Harness) -> None:
    from nfs_interfaces.action import FindNorth
    from rclpy.action import ActionClient
    from system_harness import wait_future

    client = ActionClient(harness.client, FindNorth, "find_north")
    assert client.wait_for_server(timeout_sec=10.0)
    feedback: list[Any] = []
    goal = wait_future(
        client.send_goal_async(
            FindNorth.Goal(dwell_time=5.0), feedback_callback=lambda m: feedback.append(m)
        ),
        10.0,
    )
    wait_until(lambda: any(f.feedback.position_index >= 1 for f in feedback), 30.0, "position 2")
    wait_future(goal.cancel_goal_async(), 10.0)
    result = wait_future(goal.get_result_async(), 30.0)
    assert not result.result.success
    assert "cancel" in result.result.message
    wait_until(lambda: abs(harness.turntable_angle()) < 1e-3, 10.0, "the turntable at home")
    assert harness.headings == []


def test_requests_that_cannot_be_honoured_are_refused(harness: Harness) -> None:
    nan = harness.call_find_north(use_latitude=True, latitude=math.nan)
    assert not nan.success and "latitude must be finite" in nan.message
    scheme = harness.call_find_north(scheme="three_and_a_half")
    assert not scheme.success and "unknown scheme" in scheme.message
    dwell = harness.call_find_north(dwell_time=-1.0)
    assert not dwell.success and "dwell_time" in dwell.message
    assert harness.headings == []


@pytest.mark.orchestrator(latitude_deg=math.nan)
def test_no_latitude_no_fix(harness: Harness) -> None:
    """Without the parameter and without a NavSatFix there is no fix at all."""
    harness.system.orchestrator.streams.forget_navsat()
    navsat = harness.system._navsat_node
    assert navsat is not None
    harness.system._executor.remove_node(navsat)
    streams = harness.system.orchestrator.streams
    # A NavSatFix already in flight may still arrive after the removal: forget every one until
    # none has come for longer than the publisher's 1 s period.
    quiet_since = [time.monotonic()]

    def quiet() -> bool:
        if streams.navsat_latitude() is not None:
            streams.forget_navsat()
            quiet_since[0] = time.monotonic()
        return time.monotonic() - quiet_since[0] > 1.5

    wait_until(quiet, 15.0, "the NavSatFix stream to go quiet")
    answer = harness.call_find_north()
    assert not answer.success
    assert "no latitude" in answer.message


def test_adaptive_fix_replays_exactly(harness: Harness) -> None:
    """The fine positions are planned from a snapshot of the open coarse dwell; the bag still
    replays to the same fix because the final solve uses only completed dwells."""
    from nfs_ros.bag.replay import replay

    answer = harness.call_find_north(scheme="adaptive", dwell_time=4.0, timeout=90.0)
    assert answer.success, answer.message
    fix = answer.fix
    assert len(fix.positions) == 4  # coarse 0-90, then the fine pair
    # the fine stage puts the axis east and west: θ = γ0 - 90 deg and γ0 + 90 deg (the pair in
    # the order of less travel from the last coarse position)
    fine = [math.degrees(a) for a in fix.positions[2:]]
    east = (harness.truth_deg - 90.0) % 360.0
    assert min(abs(angle_error_deg(f, east)) for f in fine) < 20.0
    # planned exactly opposite; reached within a few encoder counts (0.00023 deg each)
    assert abs(angle_error_deg(fine[1], fine[0] + 180.0)) < 0.005
    error = angle_error_deg(math.degrees(fix.azimuth), harness.truth_deg)
    assert abs(error) < 4.0 * math.degrees(math.sqrt(fix.variance))
    bag = answer.message.rsplit("; bag ", 1)[1]
    again = replay(bag)
    assert again.azimuth == pytest.approx(fix.azimuth, abs=1e-9)
    assert again.fix.variance == pytest.approx(fix.variance, rel=1e-9)


def test_a_fix_on_demand_reports_its_sigma_stops_at_the_target_and_replays(
    harness: Harness,
) -> None:
    """Through the action: feedback with the predicted sigma, the result says the target ended
    it, and its bag replays to the same fix (dwells cut where the live fix stopped)."""
    from nfs_interfaces.action import FindNorth
    from rclpy.action import ActionClient
    from system_harness import wait_future

    from nfs_ros.bag.replay import replay

    client = ActionClient(harness.client, FindNorth, "find_north")
    assert client.wait_for_server(timeout_sec=10.0)
    feedback: list[Any] = []
    goal = wait_future(
        client.send_goal_async(
            FindNorth.Goal(target_sigma_deg=2.0, max_time=300.0),
            feedback_callback=lambda m: feedback.append(m.feedback),
        ),
        10.0,
    )
    assert goal.accepted
    result = wait_future(goal.get_result_async(), 120.0).result
    assert result.success, result.message
    assert result.stop_reason == "target", result.message
    assert result.fix.scheme == "adaptive"
    # the stop is confirmed on the samples the fix solves (on_demand.confirm_stop)
    assert math.degrees(math.sqrt(result.fix.variance)) <= 2.0, result.message
    sigmas = [f.predicted_sigma_deg for f in feedback if math.isfinite(f.predicted_sigma_deg)]
    assert sigmas and sigmas[-1] <= 2.0  # the feedback's last sigma: the one the stop saw
    error = angle_error_deg(math.degrees(result.fix.azimuth), harness.truth_deg)
    assert abs(error) < 4.0 * math.degrees(math.sqrt(result.fix.variance))
    again = replay(result.message.rsplit("; bag ", 1)[1])
    assert again.azimuth == pytest.approx(result.fix.azimuth, abs=1e-9)
    assert again.fix.variance == pytest.approx(result.fix.variance, rel=1e-9)


def test_plan_shorter_than_min_dwell_is_refused(harness: Harness) -> None:
    answer = harness.call_find_north(scheme="adaptive", dwell_time=1.5)  # coarse stops of 0.375 s
    assert not answer.success
    assert "below min_dwell" in answer.message
