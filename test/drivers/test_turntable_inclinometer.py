"""turntable and inclinometer_driver in-process against the simulated devices on ptys."""

from __future__ import annotations

import contextlib
import itertools
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("nfs_interfaces")

from driver_harness import Collector, wait_until
from nfs_interfaces.srv import Rotate
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState
from std_srvs.srv import Trigger

from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.nodes.convert import motion_from_joint_state, stamp_from_ns, tilt_from_imu
from nfs_ros.nodes.inclinometer_driver import InclinometerDriver
from nfs_ros.nodes.turntable import Turntable
from nfs_ros.sim.rig import SimRig
from nfs_ros.sim.world import SimParams


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[SimRig]:
    params = SimParams(
        base_roll_deg=0.4,
        base_pitch_deg=-0.3,
        turntable__max_rate_deg_per_s=90.0,
        turntable__acceleration_deg_per_s2=360.0,
        turntable__settle_time=0.05,
    )
    with SimRig(params, tmp_path) as r:
        yield r


def _params(port: str, **kw: Any) -> list[Parameter]:
    return [Parameter("port", value=port), *(Parameter(k, value=v) for k, v in kw.items())]


def _call(
    probe: Node,
    client: Any,
    angle: float,
    *,
    relative: bool = False,
    timeout: float = 0.0,
    hold_until: float = 0.0,
) -> Any:
    assert client.wait_for_service(timeout_sec=5.0)
    req = Rotate.Request(angle=angle, relative=relative, timeout=timeout)
    req.hold_until = stamp_from_ns(round(hold_until * 1e9))
    future = client.call_async(req)
    wait = timeout if math.isfinite(timeout) and timeout > 0 else 30.0
    assert wait_until(future.done, timeout=wait + 10.0)
    return future.result()


@pytest.fixture
def table(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> Iterator[tuple[Turntable, Node, Any]]:
    node = Turntable(
        context=ros_context, parameter_overrides=_params(rig.turntable.path, stall_timeout=0.5)
    )
    probe = Node("probe", context=ros_context)
    client = probe.create_client(Rotate, "turntable/rotate")
    spinning_executor.add(node, probe)
    assert node.start()
    try:
        yield node, probe, client
    finally:
        node.destroy_node()
        probe.destroy_node()


def test_rotate_reaches_the_target_and_joint_states_follow(
    table: tuple[Turntable, Node, Any],
) -> None:
    _, probe, client = table
    joints = Collector(probe, JointState, "turntable/joint_states", sensor_qos=False)
    resp = _call(probe, client, math.radians(30.0))
    assert resp.success, resp.message
    assert resp.angle == pytest.approx(math.radians(30.0), abs=math.radians(0.01))
    resp = _call(probe, client, math.radians(-45.0), relative=True)
    assert resp.success and resp.angle == pytest.approx(
        math.radians(-15.0), abs=math.radians(0.01)
    )
    assert joints.wait_for(lambda m: len(m) >= 10)
    last = joints.messages[-1]
    assert list(last.name) == ["nfs_turntable_joint"]
    assert last.position[0] == pytest.approx(math.radians(-15.0), abs=math.radians(0.01))
    positions = [m.position[0] for m in joints.messages]
    assert (
        len({round(p, 4) for p in positions}) > 3
    )  # intermediate angles: it moved at a finite rate


@pytest.mark.parametrize(
    ("angle", "relative", "timeout", "reason"),
    [
        (math.nan, False, 0.0, "finite"),
        (math.inf, True, 0.0, "finite"),
        (math.radians(400.0), False, 0.0, "outside the limits"),
        (0.1, False, math.nan, "timeout must be finite"),
    ],
)
def test_rotate_refuses_bad_requests(
    table: tuple[Turntable, Node, Any], angle: float, relative: bool, timeout: float, reason: str
) -> None:
    _, probe, client = table
    resp = _call(probe, client, angle, relative=relative, timeout=timeout)
    assert not resp.success and reason in resp.message
    assert resp.angle == pytest.approx(0.0, abs=1e-3)


def _joint_states(joints: Collector) -> list[tuple[float, float]]:
    return [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position[0])
            for m in list(joints.messages)]  # fmt: skip


def test_a_move_held_until_a_stamp_starts_after_a_still_state_stamped_there(
    table: tuple[Turntable, Node, Any],
) -> None:
    """Rotate.hold_until: the table stays still until the node's clock reads it; the still
    state polled right before the move (where a dwell before the move ends) is stamped at or
    after it, however early the request came."""
    _, probe, client = table
    joints = Collector(probe, JointState, "turntable/joint_states", sensor_qos=False)
    assert joints.wait_for(lambda m: len(m) >= 2)
    hold = probe.get_clock().now().nanoseconds * 1e-9 + 0.5
    resp = _call(probe, client, math.radians(30.0), hold_until=hold)
    assert resp.success, resp.message
    assert joints.wait_for(lambda m: abs(m[-1].position[0] - math.radians(30.0)) < 1e-3)
    states = _joint_states(joints)
    first_moving = min(t for t, p in states if abs(p) > 1e-6)
    last_still = max(t for t, p in states if abs(p) <= 1e-6 and t < first_moving)
    assert hold <= last_still < first_moving, (hold, last_still, first_moving)


def test_a_hold_where_the_table_stands_sends_no_move_and_answers_with_a_still_state(
    table: tuple[Turntable, Node, Any], rig: SimRig
) -> None:
    """A rotate to the angle the table is at, held: no `move abs` (the stage is never
    commanded), the answer comes with a still state stamped at or after the hold (where a last
    dwell ends)."""
    _, probe, client = table
    joints = Collector(probe, JointState, "turntable/joint_states", sensor_qos=False)
    assert joints.wait_for(lambda m: len(m) >= 2)
    hold = probe.get_clock().now().nanoseconds * 1e-9 + 0.3
    resp = _call(probe, client, 0.0, hold_until=hold)
    assert resp.success and resp.angle == 0.0, resp.message
    assert joints.wait_for(lambda m: _joint_states(joints)[-1][0] >= hold)
    assert all(p == 0.0 for _, p in _joint_states(joints))
    assert math.isinf(rig.world._turntable.since_arrival)  # never commanded since start-up


def test_a_held_move_is_stopped_before_it_starts_and_a_hold_beyond_the_timeout_refused(
    table: tuple[Turntable, Node, Any],
) -> None:
    _, probe, client = table
    stop = probe.create_client(Trigger, "turntable/stop")
    assert stop.wait_for_service(timeout_sec=5.0)
    now = probe.get_clock().now().nanoseconds * 1e-9
    resp = _call(probe, client, math.radians(30.0), timeout=1.0, hold_until=now + 5.0)
    assert not resp.success and "beyond the move's timeout" in resp.message
    assert client.wait_for_service(timeout_sec=5.0)
    request = Rotate.Request(angle=math.radians(30.0))
    request.hold_until = stamp_from_ns(probe.get_clock().now().nanoseconds + 20 * 10**9)
    future = client.call_async(request)  # held 20 s: a stop must end it at once
    time.sleep(0.3)
    stopped = stop.call_async(Trigger.Request())
    assert wait_until(lambda: future.done() and stopped.done(), timeout=10.0)
    resp = future.result()
    assert not resp.success and "before the move" in resp.message, resp.message
    assert resp.angle == pytest.approx(0.0, abs=1e-6)  # it never moved


def test_stalled_table_answers_false_with_the_reason_within_the_timeout(
    table: tuple[Turntable, Node, Any], rig: SimRig
) -> None:
    _, probe, client = table
    rig.world.set_stalled(True)
    t0 = time.monotonic()
    resp = _call(probe, client, math.radians(90.0), timeout=5.0)
    elapsed = time.monotonic() - t0
    assert not resp.success and "stall" in resp.message
    assert elapsed < 5.0
    assert math.isfinite(resp.angle)


def test_timeout_when_the_table_is_too_slow(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    node = Turntable(
        context=ros_context, parameter_overrides=_params(rig.turntable.path, stall_timeout=30.0)
    )
    probe = Node("probe2", context=ros_context)
    client = probe.create_client(Rotate, "turntable/rotate")
    spinning_executor.add(node, probe)
    try:
        assert node.start()
        rig.world.set_stalled(True)
        t0 = time.monotonic()
        resp = _call(probe, client, math.radians(90.0), timeout=0.6)
        assert not resp.success and "timeout after 0.60 s" in resp.message
        assert time.monotonic() - t0 < 0.6 + 1.0
    finally:
        node.destroy_node()
        probe.destroy_node()


@contextlib.contextmanager
def _inclinometer(
    ros_context: Any, spinning_executor: Any, rig: SimRig, output_code: int
) -> Iterator[tuple[InclinometerDriver, Collector]]:
    """A started inclinometer_driver at ``output_code`` and a collector of its tilt."""
    node = InclinometerDriver(
        context=ros_context,
        parameter_overrides=_params(rig.inclinometer.path, output_code=output_code),
    )
    probe = Node("probe3", context=ros_context)
    tilt = Collector(probe, Imu, "inclinometer/tilt")
    spinning_executor.add(node, probe)
    try:
        assert node.start()
        yield node, tilt
    finally:
        node.destroy_node()
        probe.destroy_node()


def test_inclinometer_publishes_the_platform_tilt(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    with _inclinometer(ros_context, spinning_executor, rig, 5) as (_, tilt):
        assert tilt.wait_for(lambda m: len(m) >= 20)
        msg = tilt.messages[-1]
        assert msg.angular_velocity_covariance[0] == -1 and msg.orientation_covariance[8] >= 1e6
        rolls = [tilt_from_imu(m)[1] for m in tilt.messages]
        pitches = [tilt_from_imu(m)[2] for m in tilt.messages]
        roll_true, pitch_true = rig.world.platform_tilt()
        assert sum(rolls) / len(rolls) == pytest.approx(roll_true, abs=math.radians(0.003))
        assert sum(pitches) / len(pitches) == pytest.approx(pitch_true, abs=math.radians(0.003))


def test_inclinometer_stamps_are_evenly_spaced_and_a_missing_report_leaves_a_gap(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    """The DMH report has no counter: the index comes from the elapsed time in whole periods
    (rounded down: a report up to a period late is late, not lost; at the default 5 Hz, since a
    loaded test process starves the simulated device's thread by ~0.1 s now and then)."""
    with _inclinometer(ros_context, spinning_executor, rig, 1) as (node, tilt):

        def published() -> int:
            return int(str(node.diagnostic_values()["samples_published"]))

        assert wait_until(lambda: node.diagnostic_values()["clock_locked"] is True)
        locked_at = published()
        assert wait_until(lambda: published() >= locked_at + 5)
        rig.inclinometer.drop_reports(1)
        dropped_at = published()
        assert tilt.wait_for(lambda m: len(m) >= dropped_at + 8)
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in tilt.messages]
        steps = [b - a for a, b in itertools.pairwise(stamps[locked_at:])]
        period = 2e8  # 5 Hz
        # whole periods to the slew's 1000 ppm (the arrivals jitter by ms), one of them two
        for step in steps:
            assert step == pytest.approx(round(step / period) * period, abs=2e-3 * step)
        assert [round(step / period) for step in steps].count(2) == 1
        assert sum(round(step / period) for step in steps) == len(steps) + 1


def _table_and_probe(
    ros_context: Any, executor: Any, port: str, **params: Any
) -> tuple[Turntable, Node, Any, Collector]:
    """A turntable node on ``port`` and a probe node with its Rotate client and a collector of
    the joint states, both spinning (destroy them in the test)."""
    node = Turntable(context=ros_context, parameter_overrides=_params(port, **params))
    probe = Node("probe_table", context=ros_context)
    client = probe.create_client(Rotate, "turntable/rotate")
    joints = Collector(probe, JointState, "turntable/joint_states", sensor_qos=False)
    executor.add(node, probe)
    return node, probe, client, joints


def test_a_move_is_polled_fast_and_bounded_by_fresh_still_states(
    ros_context: Any, spinning_executor: Any, rig: SimRig
) -> None:
    """While a move is under way the table is polled at moving_poll_rate_hz (here 100 Hz, the
    idle rate 10 Hz), and a still state is published after the request arrived, just before the
    motion: the dwells on either side end and start on these states. (A loaded host stretches
    each poll's round trip, so the spacing is compared with the idle period, not with 10 ms.)"""
    node, probe, client, joints = _table_and_probe(
        ros_context, spinning_executor, rig.turntable.path, poll_rate_hz=10.0,
        moving_poll_rate_hz=100.0,
    )  # fmt: skip
    try:
        assert node.start()
        assert joints.wait_for(lambda m: len(m) >= 3)
        sent = probe.get_clock().now().nanoseconds * 1e-9
        resp = _call(probe, client, math.radians(90.0))
        assert resp.success, resp.message
        assert joints.wait_for(lambda m: abs(m[-1].position[0] - math.radians(90.0)) < 1e-3)
    finally:
        node.destroy_node()
        probe.destroy_node()
    states = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position[0])
              for m in joints.messages]  # fmt: skip
    still = [t for t, p in states if abs(p) < 1e-6 and t >= sent]
    assert still, "no still state between the request and the motion"
    arrived = min(t for t, p in states if abs(p - math.radians(90.0)) < 1e-4)
    moving = sorted(t for t, p in states if max(still) <= t <= arrived)
    spacing = float(np.median(np.diff(moving)))
    assert spacing < 0.75 * 0.1, spacing  # at the idle 10 Hz it would be 0.1 s


def test_a_dwell_before_a_move_ends_before_the_move_began(
    ros_context: Any, spinning_executor: Any, tmp_path: Path
) -> None:
    """The segmenter over the turntable's joint states (the orchestrator's rule, live and
    replay) ends each dwell before the stage received its move, so no sample of the motion is
    counted. The stage accelerates slowly here (20 deg/s²: 0.001 deg, the tolerance, after 10
    ms): the poll right after `move abs` answers inside the tolerance, and by the angle alone
    the dwell ran to that poll's stamp, after the move began. (No index error: the simulator
    once made the encoder jump by it at the command, which hid this.)"""
    params = SimParams(
        turntable__index_sigma_deg=0.0,
        turntable__max_rate_deg_per_s=90.0,
        turntable__acceleration_deg_per_s2=20.0,
        turntable__settle_time=0.05,
    )
    with SimRig(params, tmp_path) as rig:
        world, commanded = rig.world, []
        command = world.command_turntable

        def command_and_note(target: float) -> None:  # the move begins here (node clock)
            commanded.append(time.time_ns() * 1e-9)
            command(target)

        world.command_turntable = command_and_note  # type: ignore[method-assign]
        node, probe, client, joints = _table_and_probe(
            ros_context, spinning_executor, rig.turntable.path
        )
        try:
            assert node.start()
            for target in (1.0, 2.0):
                time.sleep(0.4)  # a dwell
                assert _call(probe, client, math.radians(target)).success
        finally:
            node.destroy_node()
            probe.destroy_node()
    states = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position[0],
               motion_from_joint_state(m))
              for m in list(joints.messages)]  # fmt: skip
    t, angle, motion = (np.array(x) for x in zip(*states, strict=True))
    segmenter = DwellSegmenter(settle_time=0.1, tolerance=math.radians(1e-3), min_dwell=0.2)
    segmenter.feed_joints(t, angle, motion)
    gyro_t = np.arange(t[0], t[-1], 0.001)  # a 1 kHz gyro's stamps (the node clock)
    segmenter.feed_rates(gyro_t, np.zeros_like(gyro_t))
    segmenter.close()
    ends = [d.t_end for d in segmenter.dwells][:2]  # the dwells before the 2 moves
    assert len(ends) == len(commanded) == 2, (ends, commanded)
    for end, began in zip(ends, commanded, strict=True):
        assert end < began, f"the dwell counts {(end - began) * 1e3:.2f} ms of the move"
