"""The checks that end a fix with its reason (each raises FixAbortedError; nothing is published).

The disturbance test itself is core (nfs_ros/core/guards.py), run by the segmenter: it cuts the
disturbed spans out of a dwell, the sequence extends the dwell, and :func:`check_disturbances`
ends the fix once a dwell was disturbed more often than ``disturbance.retries`` allows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.guards import Disturbance
from nfs_ros.errors import FixAbortedError
from nfs_ros.orchestration.ports import StreamsPort
from nfs_ros.orchestration.run import FixRun


def required_streams(config: OrchestratorConfig) -> list[tuple[str, str]]:
    """(stream name, topic) of the streams a fix needs."""
    required = [("gyro", "gyro/rate"), ("joint", "turntable/joint_states")]
    if config.tilt_required:
        required.append(("tilt", "inclinometer/tilt"))
    return required


def never_received(streams: StreamsPort, config: OrchestratorConfig) -> list[str]:
    """Topics of the required streams that never delivered a message (still starting)."""
    now = time.monotonic()
    return [
        topic
        for key, topic in required_streams(config)
        if math.isinf(streams.stats(key).silent_for(now))
    ]


def check_streams(streams: StreamsPort, config: OrchestratorConfig) -> None:
    """Every required stream alive within ``stream_timeout``; the gyro near its expected rate."""
    now = time.monotonic()
    for key, topic in required_streams(config):
        silent = streams.stats(key).silent_for(now)
        if silent > config.stream_timeout:
            what = "never received" if math.isinf(silent) else f"silent for {silent:.2f} s"
            raise FixAbortedError(f"{topic} {what} (stream_timeout {config.stream_timeout} s)")
    expected = config.expected_rate_hz
    gyro_rate = streams.stats("gyro").rate_hz
    if expected > 0 and gyro_rate and gyro_rate < 0.9 * expected:
        raise FixAbortedError(f"gyro/rate at {gyro_rate:.1f} Hz, expected {expected:.1f} Hz")


def over_time(run: FixRun) -> str:
    """Why the run must end now because it took longer than ``max_fix_time``, or ''."""
    elapsed = time.monotonic() - run.started
    if elapsed <= run.config.max_fix_time:
        return ""
    return f"the fix took {elapsed:.0f} s, beyond max_fix_time {run.config.max_fix_time:g} s"


def check_run(
    run: FixRun,
    cancelled: Callable[[], bool],
    streams: StreamsPort | None,
    *,
    tilt: bool = True,
) -> None:
    """Cancel, a failure seen by the data callbacks, the streams (unless None), the tilt limit
    (unless ``tilt`` is false: passive mode observes whatever the platform does)."""
    if cancelled():
        raise FixAbortedError("cancelled")
    if run.failure is not None:
        raise FixAbortedError(run.failure)
    overdue = over_time(run)
    if overdue:
        raise FixAbortedError(overdue)
    stamps = run.segmenter.stamps.refusal()
    if stamps:
        raise FixAbortedError(stamps)
    if streams is not None:
        check_streams(streams, run.config)
    limit = math.radians(run.config.tilt_limit_deg)
    if tilt and run.max_tilt > limit:
        raise FixAbortedError(
            f"platform tilted {math.degrees(run.max_tilt):.3f} deg, beyond tilt.limit_deg "
            f"{run.config.tilt_limit_deg}"
        )


def check_disturbances(
    config: OrchestratorConfig, disturbances: list[Disturbance], angle: float, planned: float
) -> None:
    """The disturbed spans cut out of the dwell under way (at ``angle`` rad, ``planned`` s):
    more than ``disturbance.retries`` of them, or one still going on for longer than the
    planned dwell (the platform does not come back), end the fix."""
    if not disturbances:
        return
    last = disturbances[-1]
    where = f"the dwell at {math.degrees(angle):.1f} deg"
    if len(disturbances) > config.disturbance_retries:
        raise FixAbortedError(
            f"{where} was disturbed {len(disturbances)} times, beyond disturbance.retries "
            f"{config.disturbance_retries} (last: {last.reason}): the vehicle moved"
        )
    if last.ongoing and last.disturbed > max(planned, config.disturbance_chunk_time):
        raise FixAbortedError(
            f"{where} has been disturbed for {last.disturbed:.1f} s, longer than its "
            f"planned {planned:g} s ({last.reason}): the vehicle moved"
        )
