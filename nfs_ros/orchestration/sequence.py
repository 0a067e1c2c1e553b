"""The fix as plain async code: move, settle, dwell, solve, go home (and passive observation).

Runs over the ports (ports.py) and nothing else: the ROS node awaits it on its executor, with the
turntable behind `turntable/rotate` and the streams behind subscriptions; the same code runs
wherever something implements the ports. Data reach the run (FixRun) from the streams' side; the
sequence looks at it once per tick, under ``run.lock``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import Protocol

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.demand import SCHEME as DEMAND_SCHEME
from nfs_ros.core.demand import (
    STOP_MAX_TIME,
    STOP_PLAN,
    STOP_TARGET,
    DemandPlanner,
    describe_stop,
)
from nfs_ros.core.estimators import coarse_azimuth, solve, solve_positions
from nfs_ros.core.schemes import PlannedPosition, plan_adaptive_fine
from nfs_ros.core.types import Dwell, Fix
from nfs_ros.errors import FixAbortedError, NfsError
from nfs_ros.orchestration.guards import (
    check_disturbances,
    check_run,
    never_received,
    over_time,
)
from nfs_ros.orchestration.ports import Feedback, Phase, StatusPort, StreamsPort, TurntablePort
from nfs_ros.orchestration.requests import NAVSAT_SOURCE, NO_LATITUDE, request_plan
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.vehicle import VehicleFix, to_vehicle

#: s, the shortest wait for a dwell's last samples: the intake hands them over in batches this
#: far apart (orchestration/intake.py GATHER_PERIOD)
LOOK_STEP = 0.02
#: The adaptive fine pair this far (rad) off east-west of the fix is logged (σ costs at least
#: 1/cos: 3.5 % at 15°); the DSP-1760's 0.5 °/h bias moves it by < 4° at 45° latitude.
PAIR_OFF_REPORTED = math.radians(15.0)
#: s before a dwell's end at which ``before_end`` plans what follows it (the adaptive fine
#: stage: a coarse solve, 5-15 ms, more on a loaded host), so the move needs no wait for it
PLAN_AHEAD = 0.25
FINALIZE_TIMEOUT = 2.0  # s to wait for the samples of the last dwell still in flight
WAITING_FEEDBACK_PERIOD = 1.0  # s between feedback messages while a request waits for streams
#: s after the orchestrator's start during which a request also waits for a first NavSatFix
#: (a 1 Hz GNSS topic is discovered and delivers within it); later, no NavSatFix: no latitude
NAVSAT_GRACE = 3.0
HOME_TOLERANCE = 1e-9  # rad: already home, no move
FRESH_JOINT_WAIT = 1.0  # s at most for fresh joint states before believing the table is home
#: s of samples before a dwell followed by a move holds its plan at which the move is asked
#: for, with the stamp where it holds it (Rotate hold_until): the request's way through the
#: executors and DDS (15-60 ms here, more on a loaded host) is then spent while the table still
#: measures. The samples lag the clock (30-150 ms here), so the request leaves that much less
#: ahead; one that arrives late moves at once: the dwell is only longer.
HOLD_AHEAD = 0.25
MIN_DWELL_MARGIN = 0.5  # s beyond min_dwell a dwell holds before a fix on demand may end it


class Log(Protocol):
    """The logger the sequence writes to (rclpy's node logger, or logging.Logger)."""

    def info(self, message: str) -> object: ...

    def error(self, message: str) -> object: ...


@dataclass(frozen=True)
class FixOutcome:
    """How a fix ended: the answer's success and message, and the fix when there is one."""

    success: bool
    message: str
    vehicle: VehicleFix | None = None
    stop_reason: str = ""  # what ended the measuring (core.demand.STOP_*), '' on failure


def never() -> bool:
    return False


class FixSequence:
    """Runs one FixRun to its outcome over the turntable, streams and status ports."""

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

    async def run(
        self,
        run: FixRun,
        *,
        publish: Callable[[VehicleFix], None],
        finish: Callable[[], None],
        feedback: Feedback | None = None,
        cancelled: Callable[[], bool] = never,
    ) -> FixOutcome:
        """Measure and solve, ``publish`` the fix, ``finish`` (every path), go home, report.

        ``finish`` runs once the measurement is over and before the move home (the node closes
        the bag there, so the bag holds no homing move).
        """
        config, request = run.config, run.request
        vehicle: VehicleFix | None = None
        try:
            if config.passive:
                vehicle = await self.observe(run, cancelled)
            else:
                vehicle = await self.measure(run, feedback, cancelled)
            publish(vehicle)
            message = describe(vehicle, run.request.scheme, run.request.latitude_source)
            if request.demand is not None:
                message += "; " + describe_stop(
                    run.stop_reason, request.demand, math.sqrt(vehicle.fix.variance),
                    vehicle.duration,
                )  # fmt: skip
            success = True
        except (FixAbortedError, NfsError) as exc:
            message, success, vehicle = str(exc), False, None
        finally:
            finish()
        home_error = "" if config.passive else await self.go_home(config.rotate_timeout)
        if success:
            self.status.report(Phase.DONE, progress=1.0, scheme=request.scheme)
            self.log.info(message)
            if home_error:
                message += f"; warning: {home_error}"
        else:
            if home_error:
                message += f"; and {home_error}"
            self.fail(message, scheme=request.scheme)
        return FixOutcome(success, message, vehicle, run.stop_reason if success else "")

    async def wait_ready(
        self,
        config: OrchestratorConfig,
        *,
        needs_navsat: bool,
        started: float = -math.inf,
        feedback: Feedback | None = None,
        cancelled: Callable[[], bool] = never,
    ) -> None:
        """A request that arrives while the device streams are still starting (a required
        stream never received yet) waits for them, ``startup_wait`` at most, reported as WAITING
        in status and feedback. While they start, or within NAVSAT_GRACE of ``started`` (the
        orchestrator's start, monotonic s), it also waits for the NavSatFix its latitude comes
        from. A stream that was seen and fell silent is a fault for check_streams, never waited
        for; a GNSS that never delivers is "no latitude", not a wait on every request.

        Raises:
            FixAbortedError: cancelled, or still missing after ``startup_wait``.
        """
        deadline = time.monotonic() + config.startup_wait
        last_feedback = -math.inf
        while True:
            missing = [] if config.passive else never_received(self.streams, config)
            starting = bool(missing) or time.monotonic() < started + NAVSAT_GRACE
            if needs_navsat and starting and self.streams.navsat_latitude() is None:
                missing.append("NavSatFix 'fix'")
            if not missing:
                return
            if cancelled():
                raise FixAbortedError("cancelled while waiting for the device streams")
            if time.monotonic() >= deadline:
                raise FixAbortedError(
                    f"{', '.join(missing)} never received (waited startup_wait "
                    f"{config.startup_wait:g} s)"
                )
            self.status.report(Phase.WAITING)
            now = time.monotonic()
            if feedback is not None and now - last_feedback >= WAITING_FEEDBACK_PERIOD:
                feedback(f"waiting for {', '.join(missing)}", 0, 0, 0.0)
                last_feedback = now
            await self.streams.tick()

    def fail(self, reason: str, *, scheme: str | None = None) -> None:
        """A fix failed (or was refused): log it and report it."""
        self.log.error(f"fix failed: {reason}")
        self.status.report(Phase.FAILED, failure=reason, scheme=scheme)

    # -- active: the planned positions --------------------------------------------------------

    async def measure(
        self,
        run: FixRun,
        feedback: Feedback | None,
        cancelled: Callable[[], bool],
    ) -> VehicleFix:
        config, request = run.config, run.request
        if request.demand is not None:
            return await self._measure_on_demand(run, feedback, cancelled)
        positions = order_for_travel(
            request.scheme,
            request_plan(request.scheme, request.dwell_time, request.latitude, config),
        )
        fine_pending = request.scheme == "adaptive"
        # adaptive: the fine stage (two positions of dwell_time) is planned after the coarse one
        planned_total = sum(p.dwell for p in positions) + (2 * request.dwell_time * fine_pending)
        done_time = 0.0
        first_move = time.monotonic()
        index = 0
        fine: list[PlannedPosition] = []

        def plan_fine() -> None:  # on the last coarse dwell, a moment before it ends
            fine.extend(self._plan_fine_stage(run, len(positions)))

        while index < len(positions):
            position = positions[index]
            last = index == len(positions) - 1 and not fine_pending
            ahead = plan_fine if fine_pending and index == len(positions) - 1 else None
            await self._dwell_at(
                run, position, index, len(positions),
                partial(_plan_progress, done_time, planned_total), feedback, cancelled, last=last,
                before_end=ahead,
            )  # fmt: skip
            done_time += position.dwell
            index += 1
            if index == len(positions) and fine_pending:
                fine_pending = False
                if not fine:  # the dwell ended before its look ahead (a reason to stop)
                    plan_fine()
                positions = positions + fine
        self.status.report(
            Phase.SOLVING, progress=1.0, index=index, count=len(positions), scheme=request.scheme
        )
        dwells = await self._wait_dwells(run, len(positions))
        run.stop_reason = STOP_PLAN
        result = self._solve(run, request.scheme, dwells, first_move)
        if request.scheme == "adaptive" and fine:
            self._report_pair_placement(result.fix, fine[0].angle)
        return result

    def _report_pair_placement(self, fix: Fix, fine_angle: float) -> None:
        """Log how far the fine pair was from east-west of the fix, when that cost accuracy:
        two coarse stops take the gyro bias as zero, and a bias not small against the horizontal
        Earth rate moves the pair (the fix solved the bias: its σ is honest, that of the
        positions measured, at least 1/cos of the misplacement above an east-west pair's)."""
        off = abs(math.remainder(fine_angle - (fix.azimuth - math.pi / 2), math.pi))
        if off > PAIR_OFF_REPORTED:
            self.log.info(
                f"adaptive: the fine pair was {math.degrees(off):.1f} deg off east-west of the "
                f"fix (the fix's gyro bias {math.degrees(fix.gyro_bias) * 3600.0:.2f} deg/h): "
                f"sigma at least {1.0 / math.cos(off):.2f}x that of a pair east-west; for a gyro "
                "whose constant bias is this large, set gyro.bias_sigma_deg_per_h to it (the "
                "coarse stage then makes three stops and solves it)"
            )

    def _solve(
        self, run: FixRun, scheme: str, dwells: list[Dwell], first_move: float
    ) -> VehicleFix:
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

    # -- on demand: until the predicted sigma reaches the target --------------------------------

    async def _measure_on_demand(
        self, run: FixRun, feedback: Feedback | None, cancelled: Callable[[], bool]
    ) -> VehicleFix:
        """The coarse stops, then fine legs as core.demand.DemandPlanner decides them, until it
        says stop; then the dwells are closed and solved as a plan's are (the bag replays to the
        same fix: every dwell counts, whatever ended it)."""
        config, request = run.config, run.request
        demand = request.demand
        assert demand is not None
        planner = DemandPlanner(
            demand, latitude=request.latitude, errors=config.error_model(),
            min_dwell=config.min_dwell,
        )  # fmt: skip
        start, first_move = self.clock(), time.monotonic()

        def remaining() -> float:
            return demand.budget - (self.clock() - start)

        def dwells_so_far() -> list[Dwell]:
            with run.lock:
                dwells = run.segmenter.dwells
                snapshot = run.segmenter.snapshot_open_dwell()
            return [*dwells, snapshot] if snapshot is not None else dwells

        def sigma_deg() -> float:
            p = planner.prediction
            return math.degrees(p.sigma) if p is not None else math.nan

        measured = 0.0  # s of the completed dwells and legs
        standing = 0.0  # s the open dwell held when the leg under way began

        def progress(extra: float) -> float:
            if demand.target > 0.0:
                return planner.progress(measured + max(extra - standing, 0.0))
            return min(1.0, (self.clock() - start) / demand.budget)

        coarse = planner.coarse_plan()
        stops, move_cost, reason = 0, 0.0, ""
        for position in coarse:
            began = self.clock()
            await self._dwell_at(
                run, position, stops, stops + 1, progress, feedback, cancelled, sigma=sigma_deg
            )
            if stops:  # the first position is where the table stands: no move
                move_cost = max(move_cost, self.clock() - began - position.dwell)
            stops += 1
            measured += position.dwell
        # a stop only once the dwell under way holds min_dwell (else the segmenter drops it)
        least = config.min_dwell + MIN_DWELL_MARGIN

        def look() -> str:  # a stop's confirmation: on what the dwell will hold (_confirm_stop)
            return planner.stop(dwells_so_far(), remaining(), force=True)

        def until() -> str:
            with run.lock:
                fresh = run.segmenter.open_dwell_duration - standing < least
            return "" if fresh and not leg.extend else planner.stop(dwells_so_far(), remaining())

        while not reason:
            here = self.turntable.angle()
            here = coarse[-1].angle if here is None else here
            with run.lock:
                standing = run.segmenter.open_dwell_duration
            reason = planner.stop(dwells_so_far(), remaining(), force=True)  # before a move
            if reason == STOP_TARGET:
                reason = await self._confirm_stop(run, cancelled, look)
            if reason:
                break
            leg = planner.next_leg(dwells_so_far(), here, remaining(), move_cost)
            if leg.dwell <= 0.0:
                reason = STOP_MAX_TIME
                break
            if leg.extend:  # the dwell the table stands at goes on: its cumulative length
                position = PlannedPosition(here, standing + leg.dwell, "fine")
            else:
                position, standing = PlannedPosition(leg.angle, leg.dwell, "fine"), 0.0
                stops += 1
            began = self.clock()
            reason = await self._dwell_at(
                run, position, stops - 1, stops, progress, feedback, cancelled,
                sigma=sigma_deg, until=until, extend=leg.extend,
            )  # fmt: skip
            if reason == STOP_TARGET:
                reason = await self._confirm_stop(run, cancelled, look)
            with run.lock:
                got = run.segmenter.open_dwell_duration - standing
            if not leg.extend:
                move_cost = max(move_cost, self.clock() - began - got)
            measured += got
        run.stop_reason = reason
        with run.lock:  # as a plan's last dwell: it ends here, and so does the bag
            run.freeze_stamp = run.segmenter.latest_joint_stamp
            run.segmenter.close(wait_for_streams=True)
        self.status.report(
            Phase.SOLVING, progress=1.0, index=stops, count=stops, scheme=DEMAND_SCHEME
        )
        if feedback is not None:  # the sigma the stop was decided on
            feedback(Phase.SOLVING.label, stops - 1, stops, 1.0, sigma_deg())
        dwells = await self._wait_dwells(run, stops)
        return self._solve(run, DEMAND_SCHEME, dwells, first_move)

    async def _confirm_stop(
        self, run: FixRun, cancelled: Callable[[], bool], look: Callable[[], str]
    ) -> str:
        """A look said stop: confirm it on exactly what the last dwell will hold if it ends
        now. Joint states are held back (the open dwell counts nothing stamped past the latest
        one fed), the streams are let pass that stamp (the samples in flight come in), and the
        look is taken again: its sigma is then the fix's. Its reason, or '' to go on measuring
        (the joint states held are fed: the dwell goes on)."""
        with run.lock:
            run.hold_joints()
            upto = run.segmenter.latest_joint_stamp
        deadline = time.monotonic() + FINALIZE_TIMEOUT
        while upto is not None and time.monotonic() < deadline:
            with run.lock:
                if run.segmenter.streams_past(upto):
                    break
            check_run(run, cancelled, self.streams)
            await self.streams.tick(LOOK_STEP)
        reason = look()
        if not reason:
            with run.lock:
                run.release_joints()
        return reason

    async def _dwell_at(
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
            reached = await self._rotate_to(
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
        # The last one ends the same way, the table held where it stands (_end_in_place).
        anticipate = until is None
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
            left = position.dwell - measured - ahead  # s of samples until it holds its plan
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
                run.hold_until = run.segmenter.hold_stamp(position.dwell)
        if last:
            await self._end_in_place(run, reached, cancelled)
            # The last dwell ends here: nothing stamped later is recorded, so the bag's last
            # stationary segment ends where the live one does (nfs_ros/core/segmenter.py).
            with run.lock:
                if run.freeze_stamp is None:
                    run.freeze_stamp = run.segmenter.latest_joint_stamp
                run.segmenter.close(wait_for_streams=True)
        return reason

    async def _end_in_place(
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

    async def _wait_dwells(self, run: FixRun, expected: int) -> list[Dwell]:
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

    def _plan_fine_stage(self, run: FixRun, coarse_count: int) -> list[PlannedPosition]:
        """Adaptive: where the fine positions go, from the coarse dwells so far.

        The last coarse dwell is still open (the move to the first fine position will end it):
        its statistics so far decide the plan. The final fix uses the completed dwells, so a
        replay of the bag gets the same fix without knowing this snapshot.
        """
        request = run.request
        with run.lock:
            coarse = run.segmenter.dwells
            snapshot = run.segmenter.snapshot_open_dwell()
        if snapshot is not None:
            coarse.append(snapshot)
        if len(coarse) < coarse_count:
            raise FixAbortedError(
                f"adaptive: {len(coarse)} coarse dwells found, expected {coarse_count}"
            )
        # 0 and 90° from where the table stood, the bias taken as zero (0, 90 and 180°, the
        # bias solved, where it may be large against the Earth rate): enough to place the pair;
        # the fix solves the bias from every dwell
        errors = run.config.error_model()
        azimuth = coarse_azimuth(coarse, latitude=request.latitude, errors=errors)
        here = self.turntable.angle()
        return plan_adaptive_fine(
            azimuth, request.dwell_time, coarse[-1].angle if here is None else here
        )

    # -- passive: whatever the streams show ---------------------------------------------------

    async def observe(self, run: FixRun, cancelled: Callable[[], bool]) -> VehicleFix:
        """Passive mode: segment whatever the streams show until they fall silent, then solve.

        The turntable is never commanded (a bag player, or another process, moves it); the
        segmenter cuts disturbed spans out of the dwells, but nothing extends a dwell or counts
        retries, since nobody planned the dwells.
        """
        config, request = run.config, run.request
        started = time.monotonic()
        gyro = self.streams.stats("gyro")
        joint = self.streams.stats("joint")
        gyro_count = gyro.count
        self.status.report(Phase.MEASURING, scheme=request.scheme)
        while True:
            check_run(run, cancelled, None, tilt=False)
            now = time.monotonic()
            seen = gyro.count > gyro_count
            if not seen and now - started > config.passive_start_timeout:
                raise FixAbortedError(
                    f"passive: no gyro/rate data within {config.passive_start_timeout} s"
                )
            quiet = min(gyro.silent_for(now), joint.silent_for(now))
            if seen and quiet > config.passive_idle_time:
                break
            await self.streams.tick()
        self.status.report(Phase.SOLVING, progress=1.0, scheme=request.scheme)
        with run.lock:
            run.segmenter.close()
            dwells = run.segmenter.dwells
            skipped = run.segmenter.skipped
        if not dwells:
            detail = f": {'; '.join(skipped[:3])}" if skipped else ""
            raise FixAbortedError(f"passive: the streams showed no dwell{detail}")
        latitude = request.latitude
        if math.isnan(latitude):
            navsat = self.streams.navsat_latitude()
            if navsat is None:
                raise FixAbortedError(NO_LATITUDE)
            latitude = navsat
            run.request = replace(request, latitude=latitude, latitude_source=NAVSAT_SOURCE)
        scheme = request.scheme if request.scheme_given else None
        fix = solve_positions(
            dwells, latitude=latitude, errors=config.error_model(), scheme=scheme
        )
        with run.lock:
            fix = run.segmenter.stamps.apply(fix)
        return vehicle_fix(run, fix, dwells, dwells[-1].t_end - dwells[0].t_start)

    # -- the turntable --------------------------------------------------------------------------

    async def _rotate_to(
        self, angle: float, timeout: float, abort: Callable[[], str], hold: float | None
    ) -> float:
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


def _plan_progress(done: float, total: float, extra: float) -> float:
    """Progress of a plan: ``done`` s of its ``total`` dwelt, and ``extra`` s of the open one."""
    return min(1.0, (done + extra) / total) if total else 0.0


def order_for_travel(scheme: str, positions: list[PlannedPosition]) -> list[PlannedPosition]:
    """The positions in an order with less turntable travel, where the scheme allows it.

    The estimator does not depend on the order of the dwells (test_core_estimators permutes
    them): it tells the quadrant from the mains by their axes and takes every dwell's mid-time
    for the drift. So the short quadrant stop goes between the mains:
    - two_position: 0-90-180 (180° of travel instead of 270°);
    - symmetric_two_position: 0-90-180-0 (360° instead of 0-180-0-90's 450°). A linear drift
      still cancels: the drift column is estimated from the repeated 0 (its variance inflation
      at most 1.08 over γ, against 1.36 with the quadrant last, whose dwell then correlates
      with the drift), and where it is not estimated the drift's variance is in the error
      model (estimators.DRIFT_INFLATION_LIMIT).
    The circles are already shortest; the adaptive fine pair is ordered where it is planned
    (schemes.plan_adaptive_fine: the one nearer the last coarse position first).
    """
    if len(positions) >= 3 and positions[-1].role == "quadrant":
        if scheme == "two_position" and len(positions) == 3:
            return [positions[0], positions[2], positions[1]]
        if scheme == "symmetric_two_position" and len(positions) == 4:
            return [positions[0], positions[3], positions[1], positions[2]]
    return positions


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


def describe(vehicle: VehicleFix, scheme: str, latitude_source: str) -> str:
    """The answer's message for a fix: azimuth ± 1σ, latitude source, flags."""
    fix = vehicle.fix
    message = (
        f"{scheme}: azimuth {math.degrees(vehicle.azimuth):.3f} deg "
        f"+- {math.degrees(math.sqrt(fix.variance)):.3f} (1 sigma), "
        f"latitude from {latitude_source}"
    )
    if fix.ambiguous:
        message += (
            f"; AMBIGUOUS: mirror solution {math.degrees(vehicle.azimuth_alternative):.3f} deg"
        )
    if not fix.reliable:
        message += f"; flagged unreliable: {fix.warning}"
    elif fix.warning:  # a caution on a reliable fix (e.g. disturbed spans cut out)
        message += f"; caution: {fix.warning}"
    return message
