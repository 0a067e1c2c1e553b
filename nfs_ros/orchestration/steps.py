"""The steps a fix is made of, over the ports (ports.py) and nothing else: move to a position,
settle, dwell until the dwell holds its plan (extended past disturbed spans, the next move asked
for ahead with the stamp where the dwell ends), end the last dwell in place, wait for the dwells,
solve, go home. The ways to measure (planned.py, on_demand.py, passive.py) are made of them; the
ROS node awaits them on its executor, with the turntable behind `turntable/rotate` and the streams
behind subscriptions. Data reach the run (FixRun) from the streams' side; the steps look at it
between ticks, under ``run.lock``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

from nfs_ros.core.estimators import solve
from nfs_ros.core.schemes import PlannedPosition
from nfs_ros.core.types import Dwell, Fix
from nfs_ros.errors import FixAbortedError
from nfs_ros.orchestration.guards import check_disturbances, check_run, over_time
from nfs_ros.orchestration.ports import Feedback, Phase, StatusPort, StreamsPort, TurntablePort
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.vehicle import VehicleFix, to_vehicle

#: s, the shortest wait for a dwell's last samples: the intake hands them over in batches this
#: far apart (orchestration/intake.py GATHER_PERIOD)
LOOK_STEP = 0.02
#: s before a dwell's end at which ``before_end`` plans what follows it (the adaptive fine
#: stage: a coarse solve, 5-15 ms, more on a loaded host), so the move needs no wait for it
PLAN_AHEAD = 0.25
FINALIZE_TIMEOUT = 2.0  # s to wait for the samples of the last dwell still in flight
HOME_TOLERANCE = 1e-9  # rad: already home, no move
FRESH_JOINT_WAIT = 1.0  # s at most for fresh joint states before believing the table is home
#: s of samples before a dwell followed by a move holds its plan at which the move is asked
#: for, with the stamp where it holds it (Rotate hold_until): the request's way through the
#: executors and DDS (15-60 ms here, more on a loaded host) is then spent while the table still
#: measures. The samples lag the clock (30-150 ms here), so the request leaves that much less
#: ahead; one that arrives late moves at once: the dwell is only longer.
HOLD_AHEAD = 0.25
#: s beyond min_dwell a dwell is held at least: the hold ends a dwell on its plan only to a
#: sample (the device clock's spacing runs a little under nominal: a quadrant dwell planned at
#: min_dwell came out 37 us short and the segmenter dropped it, failing the fix)
MIN_DWELL_SLACK = 0.05


class Log(Protocol):
    """The logger the sequence writes to (rclpy's node logger, or logging.Logger)."""

    def info(self, message: str) -> object: ...

    def error(self, message: str) -> object: ...


def never() -> bool:
    """The default ``cancelled``: a run nobody cancels."""
    return False


def held_dwell(position: PlannedPosition, min_dwell: float) -> float:
    """Seconds of samples a planned dwell is held for: its plan, but MIN_DWELL_SLACK beyond
    ``min_dwell`` at least, so the segmenter never drops it for a sample's rounding."""
    return max(position.dwell, min_dwell + MIN_DWELL_SLACK)


class FixSteps:
    """The steps of a fix over the turntable, streams and status ports."""

    def __init__(
        self,
        turntable: TurntablePort,
        streams: StreamsPort,
        status: StatusPort,
        log: Log,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """``clock`` (s) times a fix on demand against its budget: the data's clock in a
        simulation, monotonic time live."""
        self.turntable = turntable
        self.streams = streams
        self.status = status
        self.log = log
        self.clock = clock

    def solve_dwells(
        self, run: FixRun, scheme: str, dwells: list[Dwell], first_move: float
    ) -> VehicleFix:
        """The fix from ``dwells`` (logged, one line), the stamps' verdict applied as replay
        applies it; its duration counted from ``first_move`` (monotonic s)."""
        request = run.request
        self.log.info(
            "dwells: "
            + ", ".join(
                f"{math.degrees(d.angle):.2f} deg {d.duration:.2f} s "
                f"({d.sample_count} samples, sigma_mean "
                f"{math.degrees(math.sqrt(d.mean_rate_variance)) * 3600:.4f} deg/h)"
                for d in dwells
            )
        )
        fix = solve(scheme, dwells, latitude=request.latitude, errors=run.config.error_model())
        with run.lock:  # the stamps' verdict (nfs_ros/core/stamps.py), as replay applies it
            fix = run.segmenter.stamps.apply(fix)
        return vehicle_fix(run, fix, dwells, time.monotonic() - first_move)

    async def dwell_at(
        self,
        run: FixRun,
        position: PlannedPosition,
        index: int,
        count: int,
        progress_of: Callable[[float], float],
        feedback: Feedback | None,
        cancelled: Callable[[], bool],
        *,
        last: bool = False,
        sigma: Callable[[], float] = lambda: math.nan,
        until: Callable[[], str] | None = None,
        extend: bool = False,
        before_end: Callable[[], None] | None = None,
    ) -> str:
        """Move to the position (unless there), settle, measure until the open dwell holds
        ``position.dwell`` s, or until ``until`` gives a reason to stop (returned; '' else).

        ``progress_of`` maps the seconds measured in the open dwell to the progress 0..1;
        ``sigma`` is the predicted 1σ (deg) the feedback reports; ``extend``: the dwell the
        table stands at goes on (no rotating, no settling reported); ``before_end`` is called
        once, PLAN_AHEAD s of samples before the dwell holds its plan, or when the move after it
        is asked for if that is sooner (the adaptive fine stage is planned there: solving at the
        end would keep the table idle as long)."""
        config = run.config

        def report(phase: Phase, extra: float = 0.0) -> None:
            progress = progress_of(extra)
            self.status.report(
                phase, progress=progress, index=index, count=count, scheme=run.request.scheme
            )
            if feedback is not None:
                feedback(phase.label, index, count, progress, sigma())

        here = self.turntable.angle()
        tolerance = max(math.radians(config.stationary_tolerance_deg), 1e-9)
        stay = here is not None and abs(math.remainder(here - position.angle, 2 * math.pi)) < (
            tolerance
        )
        if not extend:
            report(Phase.ROTATING)
        with run.lock:  # the dwell under way, once the segmenter sees it at the angle reached
            run.measuring_from = None
        with run.lock:  # where the dwell before this move holds its plan
            hold, run.hold_until = run.hold_until, None
        if stay and here is not None:
            reached = here  # already there (the first position, usually): no move, no settling
            await self.streams.tick()
        else:
            reached = await self.move_to(
                position.angle,
                config.rotate_timeout,
                lambda: "cancelled" if cancelled() else over_time(run),
                hold,
            )
        if not extend:  # wait for the segmenter to see the stationary segment at the angle reached
            report(Phase.SETTLING)
        reason = ""
        # A planned dwell followed by a move asks for the move HOLD_AHEAD s of samples before it
        # holds its plan, with the stamp where it holds it (run.hold_until, for the next move):
        # the turntable keeps the table still until then and ends the dwell there, so the dwell
        # holds its plan to a poll's round trip, however long the request takes to get there.
        # The last one ends the same way, the table held where it stands (end_in_place).
        anticipate = until is None
        hold_for = held_dwell(position, config.min_dwell)
        while True:
            check_run(run, cancelled, self.streams)
            with run.lock:
                angle = run.segmenter.open_angle
                start = run.segmenter.open_dwell_start
                measured = run.segmenter.open_dwell_duration
                # a dwell left for a move is judged on the gyro samples received, not on the
                # ones a joint state covered yet: the table stands still until we move it
                ahead = run.segmenter.open_dwell_uncovered if anticipate else 0.0
                at_target = angle is not None and abs(angle - reached) <= 10 * tolerance
                if at_target and start is not None and run.measuring_from is None:
                    run.measuring_from = start
                # disturbed spans are cut out of the dwell (core/guards.py): `measured` counts
                # without them, so the dwell goes on until it holds its planned time again
                disturbed = (
                    run.segmenter.open_disturbances if run.measuring_from is not None else []
                )
            check_disturbances(config, disturbed, reached, position.dwell)
            counting = run.measuring_from is not None and measured > 0.0
            if counting:
                phase = Phase.DISTURBED if disturbed else Phase.MEASURING
                report(phase, min(measured, position.dwell))
                reason = until() if until is not None else ""
            left = hold_for - measured - ahead  # s of samples until it holds its plan
            early = HOLD_AHEAD if anticipate else 0.0
            if before_end is not None and counting and left <= max(PLAN_AHEAD, early):
                before_end()
                before_end = None
            if reason or (counting and left <= early):
                break
            # the samples that end the wait are due in (left - early) s: look then, not up to a
            # tick later (each tick late is a tick of idle measuring)
            due = left - early if before_end is None else min(left - early, left - PLAN_AHEAD)
            waiting = run.measuring_from is not None
            await self.streams.tick(max(due, LOOK_STEP) if waiting else None)
        if anticipate and not reason:
            with run.lock:
                run.hold_until = run.segmenter.hold_stamp(hold_for)
        if last:
            await self.end_in_place(run, reached, cancelled)
            # The last dwell ends here: nothing stamped later is recorded, so the bag's last
            # stationary segment ends where the live one does (nfs_ros/core/segmenter.py).
            with run.lock:
                if run.freeze_stamp is None:
                    run.freeze_stamp = run.segmenter.latest_joint_stamp
                run.segmenter.close(wait_for_streams=True)
        return reason

    async def end_in_place(
        self, run: FixRun, reached: float, cancelled: Callable[[], bool]
    ) -> None:
        """The last planned dwell ends where it holds its plan (run.hold_until): the turntable
        is asked to hold the table where it stands until then (hold_in_place: no move, a still
        state stamped at the hold; its answer is not waited for, it came 30-80 ms after that
        state here), and the dwell ends on the first joint state at or after it (run.end_at:
        the run freezes there), the turntable's own poll if that comes first or it cannot be
        asked. Without a hold, or with a joint state past it already, the caller ends it on the
        latest joint state.

        Raises:
            FixAbortedError: cancelled, over time, or a stream fell silent meanwhile.
        """
        with run.lock:
            hold, run.hold_until = run.hold_until, None
            latest = run.segmenter.latest_joint_stamp
            if hold is None or (latest is not None and latest >= hold):
                return
            run.end_at = hold
        here = self.turntable.angle()  # the driver's own counts: a target it is exactly at
        if self.turntable.available():
            self.turntable.hold_in_place(reached if here is None else here, hold)
        while True:
            with run.lock:
                if run.freeze_stamp is not None:
                    return
            check_run(run, cancelled, self.streams)
            await self.streams.tick(LOOK_STEP)

    async def wait_dwells(self, run: FixRun, expected: int) -> list[Dwell]:
        """The ``expected`` dwells once final: the last one's samples still in flight arrive
        (FINALIZE_TIMEOUT at most) before the segmenter is told to finish."""
        deadline = time.monotonic() + FINALIZE_TIMEOUT
        while True:
            with run.lock:
                dwells = run.segmenter.dwells
                waiting = run.segmenter.waiting_segments
            if len(dwells) >= expected:
                return dwells[:expected]
            if time.monotonic() > deadline or not waiting:
                with run.lock:
                    run.segmenter.finalize()
                    dwells = run.segmenter.dwells
                    skipped = run.segmenter.skipped
                if len(dwells) >= expected:
                    return dwells[:expected]
                detail = f" ({'; '.join(skipped)})" if skipped else ""
                raise FixAbortedError(f"expected {expected} dwells, found {len(dwells)}{detail}")
            check_run(run, never, None)
            # what is missing arrives in the intake's next batches: look then, not a tick
            # (100 ms) later, the answer's wait for the 5 Hz tilt stream was up to two ticks
            await self.streams.tick(LOOK_STEP)

    async def move_to(
        self, angle: float, timeout: float, abort: Callable[[], str], hold: float | None
    ) -> float:
        """The table to ``angle`` (rad) through the turntable port, after holding it still until
        ``hold`` (the dwell before ends there); the angle reached.

        Raises:
            FixAbortedError: no turntable service, or the move failed or was aborted.
        """
        if not self.turntable.available():
            raise FixAbortedError("turntable/rotate service not available")
        return await self.turntable.rotate_to(angle, timeout, abort, hold)

    async def go_home(self, timeout: float) -> str:
        """Back to θ = 0 at the end of every run; returns a problem, or ''."""
        if not self.turntable.available():
            return "turntable/rotate not available to return home"
        angle = self.turntable.angle()
        if angle is not None and abs(angle) < HOME_TOLERANCE:
            # home by the latest joint state seen, but a move stopped just after it began (a
            # cancel) may not have shown yet: believe it once two more have come (1 s at most)
            joints = self.streams.stats("joint")
            since, deadline = joints.count, time.monotonic() + FRESH_JOINT_WAIT
            while joints.count < since + 2 and time.monotonic() < deadline:
                await self.streams.tick(LOOK_STEP)
            angle = self.turntable.angle()
        if angle is not None and abs(angle) < HOME_TOLERANCE:
            return ""
        try:
            await self.turntable.rotate_to(0.0, timeout)
        except FixAbortedError as exc:
            self.log.error(f"return home failed: {exc}")
            return f"return home failed: {exc}"
        return ""


def vehicle_fix(run: FixRun, fix: Fix, dwells: list[Dwell], duration: float) -> VehicleFix:
    """The fix for the vehicle axis; roll and pitch from the dwell nearest θ = 0."""
    config = run.config
    tilt_dwell = min(dwells, key=lambda d: abs(math.remainder(d.angle, 2 * math.pi)))
    return to_vehicle(
        fix,
        boresight_offset=math.radians(config.boresight_offset_deg),
        roll=tilt_dwell.roll,
        pitch=tilt_dwell.pitch,
        tilt_angle=tilt_dwell.angle,
        tilt_variance=tilt_dwell.tilt_variance + config.error_model().tilt_sigma ** 2,
        stamp=dwells[-1].t_end,
        duration=duration,
        dwell_times=tuple(d.duration for d in dwells),
    )
