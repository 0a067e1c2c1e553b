"""A fix on demand: the coarse stops, then fine legs as core.demand.DemandPlanner decides them,
until the predicted σ reaches the target or the time is spent."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from nfs_ros.core.demand import SCHEME as DEMAND_SCHEME
from nfs_ros.core.demand import STOP_MAX_TIME, STOP_TARGET, DemandPlanner
from nfs_ros.core.schemes import PlannedPosition
from nfs_ros.core.types import Dwell
from nfs_ros.orchestration.guards import check_run
from nfs_ros.orchestration.ports import Feedback, Phase
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.steps import FINALIZE_TIMEOUT, LOOK_STEP, FixSteps
from nfs_ros.orchestration.vehicle import VehicleFix

MIN_DWELL_MARGIN = 0.5  # s beyond min_dwell a dwell holds before a fix on demand may end it


async def measure_on_demand(
    steps: FixSteps, run: FixRun, feedback: Feedback | None, cancelled: Callable[[], bool]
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
    start, first_move = steps.clock(), time.monotonic()

    def remaining() -> float:
        return demand.budget - (steps.clock() - start)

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
        return min(1.0, (steps.clock() - start) / demand.budget)

    coarse = planner.coarse_plan()
    stops, move_cost, reason = 0, 0.0, ""
    for position in coarse:
        began = steps.clock()
        await steps.dwell_at(
            run, position, stops, stops + 1, progress, feedback, cancelled, sigma=sigma_deg
        )
        if stops:  # the first position is where the table stands: no move
            move_cost = max(move_cost, steps.clock() - began - position.dwell)
        stops += 1
        measured += position.dwell
    # a stop only once the dwell under way holds min_dwell (else the segmenter drops it)
    least = config.min_dwell + MIN_DWELL_MARGIN

    def look() -> str:  # a stop's confirmation: on what the dwell will hold (confirm_stop)
        return planner.stop(dwells_so_far(), remaining(), force=True)

    def until() -> str:
        with run.lock:
            fresh = run.segmenter.open_dwell_duration - standing < least
        return "" if fresh and not leg.extend else planner.stop(dwells_so_far(), remaining())

    while not reason:
        here = steps.turntable.angle()
        here = coarse[-1].angle if here is None else here
        with run.lock:
            standing = run.segmenter.open_dwell_duration
        reason = planner.stop(dwells_so_far(), remaining(), force=True)  # before a move
        if reason == STOP_TARGET:
            reason = await confirm_stop(steps, run, cancelled, look)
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
        began = steps.clock()
        reason = await steps.dwell_at(
            run, position, stops - 1, stops, progress, feedback, cancelled,
            sigma=sigma_deg, until=until, extend=leg.extend,
        )  # fmt: skip
        if reason == STOP_TARGET:
            reason = await confirm_stop(steps, run, cancelled, look)
        with run.lock:
            got = run.segmenter.open_dwell_duration - standing
        if not leg.extend:
            move_cost = max(move_cost, steps.clock() - began - got)
        measured += got
    run.stop_reason = reason
    with run.lock:  # as a plan's last dwell: it ends here, and so does the bag
        run.freeze_stamp = run.segmenter.latest_joint_stamp
        run.segmenter.close(wait_for_streams=True)
    steps.status.report(
        Phase.SOLVING, progress=1.0, index=stops, count=stops, scheme=DEMAND_SCHEME
    )
    if feedback is not None:  # the sigma the stop was decided on
        feedback(Phase.SOLVING.label, stops - 1, stops, 1.0, sigma_deg())
    dwells = await steps.wait_dwells(run, stops)
    return steps.solve_dwells(run, DEMAND_SCHEME, dwells, first_move)


async def confirm_stop(
    steps: FixSteps, run: FixRun, cancelled: Callable[[], bool], look: Callable[[], str]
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
        check_run(run, cancelled, steps.streams)
        await steps.streams.tick(LOOK_STEP)
    reason = look()
    if not reason:
        with run.lock:
            run.release_joints()
    return reason
