"""Passive mode: the turntable is never commanded; whatever the streams show is segmented and
solved once they fall silent."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

from nfs_ros.core.estimators import solve_positions
from nfs_ros.errors import FixAbortedError
from nfs_ros.orchestration.guards import check_run
from nfs_ros.orchestration.ports import Phase
from nfs_ros.orchestration.requests import NAVSAT_SOURCE, NO_LATITUDE
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.steps import FixSteps, vehicle_fix
from nfs_ros.orchestration.vehicle import VehicleFix


async def observe(steps: FixSteps, run: FixRun, cancelled: Callable[[], bool]) -> VehicleFix:
    """Passive mode: segment whatever the streams show until they fall silent, then solve.

    The turntable is never commanded (a bag player, or another process, moves it); the
    segmenter cuts disturbed spans out of the dwells, but nothing extends a dwell or counts
    retries, since nobody planned the dwells.
    """
    config, request = run.config, run.request
    started = time.monotonic()
    gyro = steps.streams.stats("gyro")
    joint = steps.streams.stats("joint")
    gyro_count = gyro.count
    steps.status.report(Phase.MEASURING, scheme=request.scheme)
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
        await steps.streams.tick()
    steps.status.report(Phase.SOLVING, progress=1.0, scheme=request.scheme)
    with run.lock:
        run.segmenter.close()
        dwells = run.segmenter.dwells
        skipped = run.segmenter.skipped
    if not dwells:
        detail = f": {'; '.join(skipped[:3])}" if skipped else ""
        raise FixAbortedError(f"passive: the streams showed no dwell{detail}")
    latitude = request.latitude
    if math.isnan(latitude):
        navsat = steps.streams.navsat_latitude()
        if navsat is None:
            raise FixAbortedError(NO_LATITUDE)
        latitude = navsat
        run.request = replace(request, latitude=latitude, latitude_source=NAVSAT_SOURCE)
    scheme = request.scheme if request.scheme_given else None
    fix = solve_positions(dwells, latitude=latitude, errors=config.error_model(), scheme=scheme)
    with run.lock:
        fix = run.segmenter.stamps.apply(fix)
    return vehicle_fix(run, fix, dwells, dwells[-1].t_end - dwells[0].t_start)
