"""A planned fix: the scheme's positions in an order with less travel, dwelt at one by one; the
adaptive scheme's fine pair planned from its coarse dwells while the last one still runs."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from functools import partial

from nfs_ros.core.demand import STOP_PLAN
from nfs_ros.core.estimators import coarse_azimuth
from nfs_ros.core.schemes import PlannedPosition, plan_adaptive_fine
from nfs_ros.core.types import Fix
from nfs_ros.errors import FixAbortedError
from nfs_ros.orchestration.ports import Feedback, Phase
from nfs_ros.orchestration.requests import request_plan
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.steps import FixSteps, Log
from nfs_ros.orchestration.vehicle import VehicleFix

#: The adaptive fine pair this far (rad) off east-west of the fix is logged (σ costs at least
#: 1/cos: 3.5 % at 15°); the DSP-1760's 0.5 °/h bias moves it by < 4° at 45° latitude.
PAIR_OFF_REPORTED = math.radians(15.0)


async def measure_plan(
    steps: FixSteps,
    run: FixRun,
    feedback: Feedback | None,
    cancelled: Callable[[], bool],
) -> VehicleFix:
    """The request's scheme: its positions in travel order (order_for_travel), each dwelt at
    (FixSteps.dwell_at), the adaptive fine pair planned from the coarse dwells PLAN_AHEAD before
    the last one ends; then the dwells solved."""
    config, request = run.config, run.request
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
        fine.extend(plan_fine_stage(steps, run, len(positions)))

    while index < len(positions):
        position = positions[index]
        last = index == len(positions) - 1 and not fine_pending
        ahead = plan_fine if fine_pending and index == len(positions) - 1 else None
        await steps.dwell_at(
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
    steps.status.report(
        Phase.SOLVING, progress=1.0, index=index, count=len(positions), scheme=request.scheme
    )
    dwells = await steps.wait_dwells(run, len(positions))
    run.stop_reason = STOP_PLAN
    result = steps.solve_dwells(run, request.scheme, dwells, first_move)
    if request.scheme == "adaptive" and fine:
        report_pair_placement(steps.log, result.fix, fine[0].angle)
    return result


def report_pair_placement(log: Log, fix: Fix, fine_angle: float) -> None:
    """Log how far the fine pair was from east-west of the fix, when that cost accuracy:
    two coarse stops take the gyro bias as zero, and a bias not small against the horizontal
    Earth rate moves the pair (the fix solved the bias: its σ is honest, that of the
    positions measured, at least 1/cos of the misplacement above an east-west pair's)."""
    off = abs(math.remainder(fine_angle - (fix.azimuth - math.pi / 2), math.pi))
    if off > PAIR_OFF_REPORTED:
        log.info(
            f"adaptive: the fine pair was {math.degrees(off):.1f} deg off east-west of the "
            f"fix (the fix's gyro bias {math.degrees(fix.gyro_bias) * 3600.0:.2f} deg/h): "
            f"sigma at least {1.0 / math.cos(off):.2f}x that of a pair east-west; for a gyro "
            "whose constant bias is this large, set gyro.bias_sigma_deg_per_h to it (the "
            "coarse stage then makes three stops and solves it)"
        )


def plan_fine_stage(steps: FixSteps, run: FixRun, coarse_count: int) -> list[PlannedPosition]:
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
    here = steps.turntable.angle()
    return plan_adaptive_fine(
        azimuth, request.dwell_time, coarse[-1].angle if here is None else here
    )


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
