"""The fix sequence over plain-Python ports: asyncio instead of an rclpy executor, no ROS at all.

A level turntable and a gyro with white noise advance in simulated time at each tick, so a
four-position fix takes a fraction of a second of wall time.
"""

from __future__ import annotations

import asyncio
import math
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.schemes import PlannedPosition
from nfs_ros.errors import ConfigError
from nfs_ros.orchestration import planned
from nfs_ros.orchestration.ports import Phase
from nfs_ros.orchestration.requests import validate_request
from nfs_ros.orchestration.run import FixRun, StreamStats
from nfs_ros.orchestration.sequence import FixOutcome, FixSequence
from nfs_ros.orchestration.steps import (
    HOLD_AHEAD,
    LOOK_STEP,
    MIN_DWELL_SLACK,
    PLAN_AHEAD,
    FixSteps,
)
from nfs_ros.orchestration.vehicle import VehicleFix

EARTH_RATE = 7.2921150e-5  # rad/s
GYRO_HZ = 200.0
TICK = 0.05  # s of simulated time per tick
MOVE_TIME = 0.4  # s of simulated time per move


class Rig:
    """TurntablePort, StreamsPort and StatusPort over a simulated level rig."""

    spacing = 1.0 / GYRO_HZ  # s between gyro stamps

    def __init__(self, azimuth: float, latitude: float, arw_deg_per_sqrt_h: float) -> None:
        self.azimuth, self.latitude = azimuth, latitude
        self.sigma = math.radians(arw_deg_per_sqrt_h) / 60.0 * math.sqrt(GYRO_HZ)
        self.rng = np.random.default_rng(7)
        self.t = 1000.0
        self.theta = 0.0
        self.run: FixRun | None = None
        self.moves: list[float] = []
        self.holds: list[float | None] = []  # each rotate_to's and hold_in_place's hold_until
        self.held_in_place: list[float] = []  # hold_in_place: the last dwell's end
        self.move_delay = 0.0  # s from rotate_to to the table moving
        self.phases: list[Phase] = []
        self.bumps: list[tuple[float, float, float]] = []  # (from, to, rad/s) on the rig clock
        self.tilt_step = (math.inf, 0.0)  # (from, rad): the platform tilts for good
        self._stats = {name: StreamStats() for name in ("gyro", "tilt", "joint")}
        self._log: list[str] = []

    # TurntablePort
    def available(self) -> bool:
        return True

    def angle(self) -> float | None:
        return self.theta

    async def rotate_to(
        self, angle: float, timeout: float, abort: object = None, hold_until: float | None = None
    ) -> float:
        self.moves.append(angle)
        self.holds.append(hold_until)
        for _ in range(round(self.move_delay / TICK)):  # the command's way to the turntable
            self.advance(TICK)
            await asyncio.sleep(0)
        while hold_until is not None and self.t < hold_until:  # the table still until then
            self.advance(max(math.ceil((hold_until - self.t) * GYRO_HZ - 1e-6), 1) / GYRO_HZ)
        self.last_still()
        start = self.theta
        steps = int(MOVE_TIME / TICK)
        for k in range(1, steps + 1):
            self.theta = start + (angle - start) * k / steps
            self.advance(TICK)
            await asyncio.sleep(0)
        return angle

    def hold_in_place(self, angle: float, hold_until: float) -> None:
        self.held_in_place.append(angle)
        self.holds.append(hold_until)
        while self.t < hold_until:  # the turntable's still state at the hold ends the dwell
            self.advance(max(math.ceil((hold_until - self.t) * GYRO_HZ - 1e-6), 1) / GYRO_HZ)
        self.last_still()

    # StreamsPort
    def stats(self, name: str) -> StreamStats:
        return self._stats[name]

    def navsat_latitude(self) -> float | None:
        return None

    async def tick(self, within: float | None = None) -> None:
        # a tick's worth of samples, or fewer when the sequence says what it waits for is due
        self.advance(TICK if within is None else min(TICK, max(within, 1.0 / GYRO_HZ)))
        await asyncio.sleep(0)

    # StatusPort
    def report(self, phase: Phase, **_: object) -> None:
        if not self.phases or self.phases[-1] is not phase:
            self.phases.append(phase)

    # Log
    def info(self, message: str) -> None:
        self._log.append(message)

    def error(self, message: str) -> None:
        self._log.append(message)

    def advance(self, span: float) -> None:
        """Samples of ``span`` s at the current angle into the run, as the streams would."""
        n = round(span * GYRO_HZ)
        start = self.t
        t = start + self.offsets(n)
        rate = self._rates(t)
        self.t = float(t[-1])
        now = time.monotonic()
        for name, count in (("gyro", n), ("tilt", 1), ("joint", 1)):
            self._stats[name].arrived(now, count)
        run = self.run
        if run is None:
            return
        with run.lock:
            for stamp in self.joint_stamps(start, self.t):
                run.on_joint(stamp, self.theta)
            run.on_rates(t, rate, np.full(n, self.sigma**2))
            tilted = self.t >= self.tilt_step[0]
            self.deliver_tilt(run, self.t, self.tilt_step[1] if tilted else 0.0)

    def offsets(self, n: int) -> np.ndarray:
        """The next ``n`` gyro stamps after the latest one, s."""
        return np.arange(1, n + 1) * self.spacing

    def deliver_tilt(self, run: FixRun, t: float, roll: float) -> None:
        """A tilt sample into the run (under its lock), as the intake would."""
        run.on_tilt(t, roll, 0.0)

    def _rates(self, t: np.ndarray) -> np.ndarray:
        truth = EARTH_RATE * math.cos(self.latitude) * math.cos(self.azimuth - self.theta)
        rate = truth + self.sigma * self.rng.standard_normal(t.size)
        for start, end, extra in self.bumps:
            rate = rate + np.where((t >= start) & (t < end), extra, 0.0)
        return np.asarray(rate)

    def joint_stamps(self, start: float, end: float) -> list[float]:
        """The turntable's joint states over a span of samples: both its ends."""
        return [start, end]

    def last_still(self) -> None:
        """The driver's poll right before ``move abs`` (the joint states cover it here)."""


LATITUDE = math.radians(40.0)


def planned_fix(
    scheme: str, dwell_time: float, rig_type: type[Rig] = Rig, **parameters: object
) -> tuple[Rig, FixRun]:
    """A rig (azimuth 123.4 deg, 40 deg latitude, KVH-grade ARW) and the run of a fix by
    ``scheme`` over it, fed by the rig (``parameters``: more orchestrator parameters)."""
    config = OrchestratorConfig.from_mapping(
        {"scheme": scheme, "dwell_time": dwell_time, "settle_time": 0.2, "record": False,
         **parameters}
    )  # fmt: skip
    rig = rig_type(azimuth=math.radians(123.4), latitude=LATITUDE, arw_deg_per_sqrt_h=0.012)
    run = FixRun(config, validate_request("", 0.0, True, LATITUDE, config, None))
    rig.run = run
    return rig, run


def run_fix(rig: Rig, run: FixRun) -> FixOutcome:
    """The fix of ``run`` over ``rig`` to its outcome, which must be a success."""
    outcome = asyncio.run(
        FixSequence(rig, rig, rig, rig).run(run, publish=lambda _: None, finish=lambda: None)
    )
    assert outcome.success, outcome.message
    return outcome


def test_a_four_position_fix_runs_without_ros() -> None:
    config = OrchestratorConfig.from_mapping(
        {"scheme": "four_position", "dwell_time": 3.0, "settle_time": 0.2, "record": False}
    )
    latitude = math.radians(40.0)
    rig = Rig(azimuth=math.radians(123.4), latitude=latitude, arw_deg_per_sqrt_h=0.012)
    request = validate_request("", 0.0, True, latitude, config, None)
    run = FixRun(config, request)
    rig.run = run
    published: list[VehicleFix] = []
    sequence = FixSequence(rig, rig, rig, rig)

    def finish() -> None:
        rig.run = None

    outcome = asyncio.run(sequence.run(run, publish=published.append, finish=finish))

    assert outcome.success, outcome.message
    assert published and outcome.vehicle is published[0]
    fix = published[0].fix
    # no move to the first position (the table is there), then back home at the end
    assert [round(math.degrees(a)) for a in rig.moves] == [90, 180, 270, 0]
    assert rig.theta == 0.0
    assert rig.phases[:4] == [Phase.ROTATING, Phase.SETTLING, Phase.MEASURING, Phase.ROTATING]
    assert rig.phases[-2:] == [Phase.SOLVING, Phase.DONE]
    error = math.remainder(published[0].azimuth - rig.azimuth, 2 * math.pi)
    assert abs(error) < 5.0 * math.sqrt(fix.variance), (math.degrees(error), fix.variance)


@pytest.mark.parametrize("scheme", ["symmetric_two_position", "adaptive"])
def test_the_short_way_round_keeps_the_fix(scheme: str) -> None:
    """symmetric visits 0-90-180-0 (the quadrant between the mains); adaptive's coarse stage is
    0-90 and it goes to the nearer of its fine pair first. Either way the fix stays within
    its sigma."""
    rig, run = planned_fix(scheme, 4.0)
    published: list[VehicleFix] = []
    outcome = asyncio.run(
        FixSequence(rig, rig, rig, rig).run(run, publish=published.append, finish=lambda: None)
    )
    assert outcome.success, outcome.message
    moves = [round(math.degrees(a)) % 360 for a in rig.moves]
    if scheme == "symmetric_two_position":
        assert moves == [90, 180, 0]  # and the table ends at home: no move back
    else:  # coarse 0 (no move), 90; then the fine pair, the nearer one within 90 deg; home
        assert moves[0] == 90 and len(moves) >= 3
        fine = moves[1:3]
        assert abs(math.remainder(math.radians(fine[1] - fine[0]), 2 * math.pi)) == (
            pytest.approx(math.pi, abs=0.02)
        )
        travel = [abs(math.remainder(math.radians(f - 90), 2 * math.pi)) for f in fine]
        assert travel[0] <= travel[1] and travel[0] <= math.pi / 2 + 0.02
    error = math.remainder(published[0].azimuth - rig.azimuth, 2 * math.pi)
    assert abs(error) < 5.0 * math.sqrt(published[0].fix.variance)


@pytest.mark.parametrize(("bias_deg_per_h", "configured_deg_per_h"), [(0.0, 0.5), (4.0, 0.5),
                                                                      (4.0, 4.0)])
def test_an_adaptive_pair_misplaced_by_the_gyro_bias_is_logged_and_the_fix_holds(
    bias_deg_per_h: float, configured_deg_per_h: float
) -> None:
    """Two coarse stops place the pair with the bias taken as zero: 4 deg/h (a third of the
    horizontal Earth rate at 40 deg) moves it by ~20 deg at this heading; the fix solves the
    bias from all four dwells and stays within its sigma, and the log says what it cost. With
    the gyro's bias configured that large, the coarse stage makes three stops and solves it."""
    configured: dict[str, object] = {"gyro.bias_sigma_deg_per_h": configured_deg_per_h}
    rig, run = planned_fix("adaptive", 8.0, Rig, **configured)
    bias = math.radians(bias_deg_per_h) / 3600.0
    rig.bumps = [(0.0, math.inf, bias)]
    published: list[VehicleFix] = []
    outcome = asyncio.run(
        FixSequence(rig, rig, rig, rig).run(run, publish=published.append, finish=lambda: None)
    )
    assert outcome.success, outcome.message
    fix = published[0].fix
    three = configured_deg_per_h > 1.0
    assert len(fix.positions) == (5 if three else 4)
    error = math.remainder(fix.azimuth - rig.azimuth, 2 * math.pi)
    assert abs(error) < 5 * math.sqrt(fix.variance)
    assert fix.gyro_bias == pytest.approx(bias, abs=0.2 * abs(bias) + 4e-6)
    said = [m for m in rig._log if "fine pair was" in m]
    assert bool(said) == (bias_deg_per_h > 0.0 and not three), rig._log


def test_a_dwell_before_a_move_ends_where_the_turntable_holds_it_whatever_the_latency() -> None:
    """The move is asked for HOLD_AHEAD before the dwell holds its plan, with the stamp where it
    does (hold_until); the turntable keeps the table still until then. So every dwell holds its
    plan to a sample, the first one of a node's first fix too (the old code learnt the least
    latency at a first move: that dwell ran 0.3 s long), and a slow command costs no dwell."""
    for delay in (0.1, 0.3):  # the command's way to the turntable, shorter and longer than ahead
        rig, run = planned_fix("four_position", 3.0)
        rig.move_delay = delay
        run_fix(rig, run)
        durations = [d.duration for d in run.segmenter.dwells]
        assert len(durations) == 4
        # three moves and the last dwell's hold where the table stands end a dwell each
        assert all(h is not None for h in rig.holds[:4]), rig.holds
        assert [round(math.degrees(a)) for a in rig.held_in_place] == [270]
        assert rig.holds[4:] == [None]  # home: nothing to hold
        # asked for within a tick (the rig's look) of HOLD_AHEAD: a longer way arrives late
        late = delay - HOLD_AHEAD + TICK if delay > HOLD_AHEAD - TICK else 0.0
        for d in durations:
            assert 3.0 <= d <= 3.0 + late + 2.0 / GYRO_HZ, (delay, durations)


class LateTiltRig(Rig):
    """The tilt samples arrive ``lag`` s of rig time late (a slow inclinometer link); the
    ``within`` of every look taken while the last dwell waits for them is kept."""

    lag = 0.3

    def __init__(self, *args: float, **kwargs: float) -> None:
        super().__init__(*args, **kwargs)
        self.in_flight: list[tuple[float, float]] = []
        self.final_looks: list[float | None] = []

    async def tick(self, within: float | None = None) -> None:
        if self.run is not None and self.run.segmenter.waiting_segments:
            self.final_looks.append(within)
        await super().tick(within)

    def deliver_tilt(self, run: FixRun, t: float, roll: float) -> None:
        self.in_flight.append((t, roll))
        while self.in_flight and self.in_flight[0][0] <= t - self.lag:
            run.on_tilt(*self.in_flight.pop(0), 0.0)


def test_the_answer_looks_for_the_last_samples_in_flight_at_the_intake_pace() -> None:
    rig, run = planned_fix("two_position", 2.0, LateTiltRig)
    assert isinstance(rig, LateTiltRig)
    run_fix(rig, run)
    # the last dwell waited for its tilt: every look then came within the intake's batches
    # (a plain tick is 100 ms: the answer waited up to two of them for a 5 Hz tilt report)
    assert rig.final_looks, "the last dwell never waited for its tilt"
    assert all(w is not None and w <= LOOK_STEP for w in rig.final_looks), rig.final_looks


def test_the_adaptive_fine_stage_is_planned_before_the_last_coarse_dwell_ends(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Solving the coarse stage at its end would keep the table idle while it runs."""
    rig, run = planned_fix("adaptive", 12.0)
    planned_at: list[tuple[int, float]] = []  # (dwells done, s of the open one) when planned
    plan_fine = planned.plan_fine_stage

    def spy(steps: FixSteps, run: FixRun, coarse_count: int) -> list[PlannedPosition]:
        planned_at.append((len(run.segmenter.dwells), run.segmenter.open_dwell_duration))
        return plan_fine(steps, run, coarse_count)

    monkeypatch.setattr(planned, "plan_fine_stage", spy)
    run_fix(rig, run)
    ((done, open_for),) = planned_at
    coarse = 12.0 / 4
    assert done == 1  # during the second coarse dwell, PLAN_AHEAD before its end
    assert coarse - PLAN_AHEAD - TICK <= open_for < coarse, planned_at
    durations = [d.duration for d in run.segmenter.dwells]
    assert len(durations) == 4 and coarse <= durations[1] <= coarse + LOOK_STEP + 1.0 / GYRO_HZ


class SlowJointRig(Rig):
    """Joint states only every ``joint_period`` s (a turntable polled slowly while idle), and
    one when a move is commanded (the driver polls right before ``move abs``)."""

    joint_period = 0.25

    def last_still(self) -> None:
        if self.run is not None:
            with self.run.lock:
                self.run.on_joint(self.t, self.theta)

    def joint_stamps(self, start: float, end: float) -> list[float]:
        first, last = math.ceil(start / self.joint_period), math.floor(end / self.joint_period)
        return [k * self.joint_period for k in range(first, last + 1)]


def test_a_dwell_left_for_a_move_ends_on_the_gyro_samples_not_the_slower_joint_states() -> None:
    rig, run = planned_fix("four_position", 3.0, SlowJointRig)
    assert isinstance(rig, SlowJointRig)
    run_fix(rig, run)
    durations = [d.duration for d in run.segmenter.dwells]
    assert len(durations) == 4
    # each its plan and at most a look later, though the joint states that cover its samples
    # come a quarter of a second apart: the turntable's still state at the hold ends it, the
    # last one's too (it had ended on the next idle poll, up to 0.25 s late)
    for d in durations:
        assert 3.0 <= d <= 3.0 + LOOK_STEP + 1.0 / GYRO_HZ, durations


class SlowFirstMoveRig(Rig):
    """The first move's command takes ``first_delay`` s to reach the motor, later ones 0.05 s."""

    first_delay = 0.4

    async def rotate_to(
        self, angle: float, timeout: float, abort: object = None, hold_until: float | None = None
    ) -> float:
        self.move_delay = self.first_delay if not self.moves else 0.05
        return await super().rotate_to(angle, timeout, abort, hold_until)


def test_a_short_quadrant_dwell_is_not_cut_by_a_long_first_latency() -> None:
    """two_position at 2 s: 0, then the 0.5 s quadrant at 90, then 180. The 0.4 s latency of
    the first move must not end the quadrant dwell 0.4 s early (a CI run lost it that way)."""
    config = OrchestratorConfig.from_mapping(
        {"scheme": "two_position", "dwell_time": 2.0, "settle_time": 0.2, "record": False}
    )
    latitude = math.radians(40.0)
    rig = SlowFirstMoveRig(math.radians(123.4), latitude, arw_deg_per_sqrt_h=0.012)
    run = FixRun(config, validate_request("", 0.0, True, latitude, config, None))
    rig.run = run
    run_fix(rig, run)
    assert [round(math.degrees(a)) % 360 for a in rig.moves][:2] == [90, 180]
    # the first request arrived after its hold: that dwell ran long by the difference
    first = run.segmenter.dwells[0].duration
    assert first == pytest.approx(2.0 + 0.4 - HOLD_AHEAD, abs=2 * TICK)
    quadrant = [d for d in run.segmenter.dwells if abs(d.angle - math.pi / 2) < 0.01]
    held = config.min_dwell + MIN_DWELL_SLACK  # the quadrant's plan, 0.5 s, is min_dwell
    assert len(quadrant) == 1 and held <= quadrant[0].duration <= held + 2.0 / GYRO_HZ


class DeviceClockRig(Rig):
    """Gyro stamps as the driver's device clock gives them, and the turntable's hold as the
    node keeps it: stamps 1e-4 closer than nominal (the host clock they are anchored to runs
    slow), one step of 0.2 spacings at the start (a re-anchoring), and a hold that ends on a
    still state stamped at the hold, after the last sample before it (not on a later poll)."""

    spacing = (1.0 - 1e-4) / GYRO_HZ
    _stepped = False

    def offsets(self, n: int) -> np.ndarray:
        steps = super().offsets(n)
        if not self._stepped and n > 1:
            self._stepped = True
            steps[1:] -= 0.8 * self.spacing
        return steps

    async def rotate_to(
        self, angle: float, timeout: float, abort: object = None, hold_until: float | None = None
    ) -> float:
        if hold_until is not None and self.run is not None:
            n = math.floor((hold_until - self.t) / self.spacing + 1e-9)
            if n > 0:
                self.advance(n * self.spacing)
            with self.run.lock:
                self.run.on_joint(max(hold_until, self.t), self.theta)
        return await super().rotate_to(angle, timeout, abort, None)


def test_a_dwell_planned_at_min_dwell_is_kept_whatever_the_clock() -> None:
    """two_position at 2 s plans its quadrant at 0.5 s, min_dwell itself. A CI run's came out
    37 us short (0.49996 s) and the segmenter dropped it ("expected 3 dwells, found 2"): the
    hold was reckoned with the least stamp step seen (3.3 ms among 4 ms ones), and a dwell held
    to its plan can only hold it to a sample. Held by its own mean spacing and beyond
    min_dwell by MIN_DWELL_SLACK, it stays."""
    rig, run = planned_fix("two_position", 2.0, DeviceClockRig)
    run_fix(rig, run)
    quadrant = [d for d in run.segmenter.dwells if abs(d.angle - math.pi / 2) < 0.01]
    assert len(quadrant) == 1
    assert quadrant[0].duration >= run.config.min_dwell + MIN_DWELL_SLACK


def bumped_fix(retries: int) -> tuple[Rig, FixRun, FixOutcome, list[VehicleFix]]:
    """four_position, 6 s dwells, chunks of 0.5 s; bumps of 0.2 deg/s for 0.3 s at 1.5 s and
    4.5 s into the first dwell (the table stands there: it starts at once)."""
    config = OrchestratorConfig.from_mapping(
        {"scheme": "four_position", "dwell_time": 6.0, "settle_time": 0.2, "record": False,
         "disturbance.chunk_time": 0.5, "disturbance.retries": retries}
    )  # fmt: skip
    latitude = math.radians(40.0)
    rig = Rig(azimuth=math.radians(123.4), latitude=latitude, arw_deg_per_sqrt_h=0.012)
    bump = math.radians(0.2)
    rig.bumps = [(1001.5, 1001.8, bump), (1004.5, 1004.8, -bump)]
    run = FixRun(config, validate_request("", 0.0, True, latitude, config, None))
    rig.run = run
    published: list[VehicleFix] = []
    outcome = asyncio.run(
        FixSequence(rig, rig, rig, rig).run(run, publish=published.append, finish=lambda: None)
    )
    return rig, run, outcome, published


def test_a_bumped_dwell_is_cut_extended_and_the_fix_recovers() -> None:
    rig, run, outcome, published = bumped_fix(retries=3)
    assert outcome.success, outcome.message
    assert Phase.DISTURBED in rig.phases
    first = run.segmenter.dwells[0]
    assert first.parts == 3 and first.cut_time >= 2 * 3 * 0.5  # 2 bumps, 3 chunks each
    assert first.duration >= 6.0 - TICK  # extended: its planned counted time
    assert all(d.parts == 1 for d in run.segmenter.dwells[1:])
    error = math.remainder(published[0].azimuth - rig.azimuth, 2 * math.pi)
    assert abs(error) < 5.0 * math.sqrt(published[0].fix.variance)
    fix = published[0].fix  # reliable, with the caution a cut carries
    assert fix.reliable and f"disturbed: {first.cut_time:.1f} s cut out of 1 dwell" in fix.warning


def test_disturbances_beyond_the_retries_fail_the_fix_with_the_reason() -> None:
    rig, _, outcome, published = bumped_fix(retries=1)
    assert not outcome.success and not published
    assert "disturbed 2 times, beyond disturbance.retries 1" in outcome.message
    assert "gyro rate jumped" in outcome.message and "the vehicle moved" in outcome.message
    assert rig.phases[-1] is Phase.FAILED


def test_a_tilt_that_does_not_come_back_fails_the_fix_with_the_reason() -> None:
    rig, run = planned_fix("four_position", 4.0)
    rig.tilt_step = (1002.0, math.radians(0.05))  # 2 s into the first dwell, beyond 0.02 deg
    outcome = asyncio.run(
        FixSequence(rig, rig, rig, rig).run(run, publish=lambda _: None, finish=lambda: None)
    )
    assert not outcome.success
    assert "has been disturbed for" in outcome.message, outcome.message
    assert "platform tilt changed by 0.05" in outcome.message


def test_the_sequence_modules_import_no_ros() -> None:
    code = (
        "import sys; import nfs_ros.orchestration.sequence; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'nfs_interfaces', 'sensor_msgs', 'geometry_msgs')))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def on_demand(
    target_sigma_deg: float, max_time: float, ended: str, says: str
) -> tuple[Rig, VehicleFix]:
    """A fix on demand over the rig, timed by the rig's own clock: it succeeds, ``ended`` is its
    stop_reason and its message ``says`` so."""
    config = OrchestratorConfig.from_mapping(
        {"gyro.arw_deg_per_sqrt_h": 0.012, "settle_time": 0.2, "record": False}
    )
    latitude = math.radians(40.0)
    rig = Rig(azimuth=math.radians(211.0), latitude=latitude, arw_deg_per_sqrt_h=0.012)
    request = validate_request("", 0.0, True, latitude, config, None, target_sigma_deg, max_time)
    run = FixRun(config, request)
    rig.run = run
    start = rig.t
    sequence = FixSequence(rig, rig, rig, rig, clock=lambda: rig.t - start)

    def finish() -> None:
        rig.run = None

    outcome = asyncio.run(sequence.run(run, publish=lambda _v: None, finish=finish))
    assert outcome.success, outcome.message
    assert outcome.vehicle is not None
    assert outcome.stop_reason == ended
    assert says in outcome.message
    return rig, outcome.vehicle


def test_a_target_sigma_stops_the_fix_once_reached() -> None:
    rig, vehicle = on_demand(1.0, 0.0, "target", "target 1.000 deg reached")
    fix = vehicle.fix
    sigma = math.degrees(math.sqrt(fix.variance))
    assert sigma <= 1.0
    assert sigma > 0.9  # it stopped near the target, not after a long plan
    assert fix.scheme == "adaptive"
    # the Cramér–Rao minimum for 1 deg is 13 s: measuring stopped well before a 30 s plan
    assert fix.measuring_time < 2.0 * 12.8 + 8.0, fix.measuring_time
    error = math.remainder(vehicle.azimuth - rig.azimuth, 2 * math.pi)
    assert abs(error) < 5.0 * math.sqrt(fix.variance)


def test_max_time_ends_the_fix_and_says_so() -> None:
    _rig, vehicle = on_demand(0.3, 40.0, "max_time", "max_time 40 s spent before target 0.300")
    fix = vehicle.fix
    assert math.degrees(math.sqrt(fix.variance)) > 0.3  # not reached, and honest about it
    assert fix.measuring_time < 40.0


@pytest.mark.parametrize(
    ("target", "max_time", "reason"),
    [
        (math.nan, 0.0, "target_sigma_deg must be a number in [0, 10] deg"),
        (-0.5, 0.0, "target_sigma_deg must be a number in [0, 10] deg"),
        (0.3, math.inf, "max_time must be a number in [0, 86400] s"),
        (0.3, -1.0, "max_time must be a number in [0, 86400] s"),
        (0.3, 5.0, "max_time 5 s cannot hold the coarse stage and a fine pair"),
        (0.3, 7200.0, "max_time 7200 s beyond max_fix_time 3600 s"),
    ],
)
def test_a_bad_target_or_max_time_is_refused_with_its_reason(
    target: float, max_time: float, reason: str
) -> None:
    config = OrchestratorConfig.from_mapping({})
    with pytest.raises(ConfigError, match=re.escape(reason)):
        validate_request("", 0.0, True, 0.7, config, None, target, max_time)


def test_a_target_with_an_explicit_plan_scheme_is_refused() -> None:
    config = OrchestratorConfig.from_mapping({})
    with pytest.raises(ConfigError, match="re-plan the way the adaptive scheme does"):
        validate_request("four_position", 0.0, True, 0.7, config, None, 0.3, 0.0)
    # the parameter's target applies to requests of the default scheme only
    config = OrchestratorConfig.from_mapping({"target_sigma_deg": 0.3})
    assert validate_request("four_position", 0.0, True, 0.7, config, None).demand is None
    asked = validate_request("", 0.0, True, 0.7, config, None)
    assert asked.demand is not None and asked.scheme == "adaptive"
    assert asked.demand.budget == config.max_fix_time


class LaggingGyro:
    """A run fed as the rig feeds it, but with the gyro's batches ``lag`` batches late (the 1 kHz
    stream's pipeline lags the joint states on a real, loaded host)."""

    def __init__(self, run: FixRun, lag: int) -> None:
        self.run, self.lock, self.lag = run, run.lock, lag
        self.late: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def on_joint(self, t: float, angle: float) -> None:
        self.run.on_joint(t, angle)

    def on_tilt(self, t: float, roll: float, pitch: float) -> None:
        self.run.on_tilt(t, roll, pitch)

    def on_rates(self, t: np.ndarray, rate: np.ndarray, variance: np.ndarray) -> None:
        self.late.append((t, rate, variance))
        while len(self.late) > self.lag:
            self.run.on_rates(*self.late.pop(0))


def test_a_target_stop_is_confirmed_on_the_samples_the_fix_solves() -> None:
    """The look that stops a fix on demand and the fix see the same samples, however late the
    gyro's come: the answer's sigma is the one the stop was decided on."""
    config = OrchestratorConfig.from_mapping(
        {"gyro.arw_deg_per_sqrt_h": 0.012, "settle_time": 0.2, "record": False}
    )
    latitude = math.radians(40.0)
    rig = Rig(azimuth=math.radians(211.0), latitude=latitude, arw_deg_per_sqrt_h=0.012)
    request = validate_request("", 0.0, True, latitude, config, None, 1.0, 0.0)
    run = FixRun(config, request)
    rig.run = LaggingGyro(run, lag=3)  # type: ignore[assignment]
    start = rig.t
    looks: list[float] = []
    outcome = asyncio.run(
        FixSequence(rig, rig, rig, rig, clock=lambda: rig.t - start).run(
            run,
            publish=lambda _v: None,
            finish=lambda: None,
            feedback=lambda *fields: looks.append(fields[-1]),
        )
    )
    assert outcome.success and outcome.stop_reason == "target", outcome.message
    assert outcome.vehicle is not None
    sigma = math.degrees(math.sqrt(outcome.vehicle.fix.variance))
    assert sigma <= 1.0
    assert sigma == pytest.approx(looks[-1], rel=1e-12, abs=0.0)  # the stop's own look


class StaleAngleRig(Rig):
    """The table stands at 0.2 deg (a move stopped by a cancel just after it began), but the
    joint states seen so far still say 0 until the next ones come."""

    def __init__(self) -> None:
        super().__init__(azimuth=0.0, latitude=LATITUDE, arw_deg_per_sqrt_h=0.012)
        self.theta = math.radians(0.2)
        self.seen = 0.0

    def angle(self) -> float | None:
        return self.seen

    def advance(self, span: float) -> None:
        super().advance(span)
        self.seen = self.theta  # the joint states of this span show where it is


def test_going_home_does_not_trust_a_joint_state_from_before_the_last_move() -> None:
    rig = StaleAngleRig()
    assert asyncio.run(FixSequence(rig, rig, rig, rig).go_home(10.0)) == ""
    assert rig.moves == [0.0]  # it went home: the table was not there
