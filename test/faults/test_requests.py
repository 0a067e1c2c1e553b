"""Requests checked against the parameters' ranges and max_fix_time; a request at start-up
waits for the device streams (bounded); a run past max_fix_time ends. No ROS needed."""

from __future__ import annotations

import asyncio
import math
import time

import pytest

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.errors import ConfigError, FixAbortedError
from nfs_ros.orchestration.guards import check_run
from nfs_ros.orchestration.ports import Phase
from nfs_ros.orchestration.requests import validate_request
from nfs_ros.orchestration.run import FixRun, StreamStats
from nfs_ros.orchestration.sequence import FixSequence

CONFIG = OrchestratorConfig.from_mapping({"latitude_deg": 40.0, "max_fix_time": 600.0})


def validate(dwell: float, scheme: str = "four_position", **config: object) -> object:
    base = OrchestratorConfig.from_mapping({"latitude_deg": 40.0, **config})
    return validate_request(scheme, dwell, False, 0.0, base, None)


@pytest.mark.parametrize(
    ("dwell", "why"),
    [(1e9, "outside the parameter's range"), (3601.0, "outside"), (math.nan, "finite")],
)
def test_dwell_outside_the_parameter_range_is_refused(dwell: float, why: str) -> None:
    with pytest.raises(ConfigError, match=why):
        validate(dwell)


def test_a_plan_longer_than_max_fix_time_is_refused_with_its_numbers() -> None:
    assert validate(100.0, max_fix_time=600.0)  # 4 x (100 + 2) s fits
    with pytest.raises(ConfigError, match=r"needs 1512 s at 6 positions .* max_fix_time 600 s"):
        validate(250.0, "multi_position", max_fix_time=600.0, **{"multi_position.count": 6})


def test_a_run_past_max_fix_time_ends() -> None:
    from nfs_ros.orchestration.requests import FixRequest

    run = FixRun(CONFIG, FixRequest("four_position", 30.0, 0.7, "test"))
    check_run(run, lambda: False, None)
    run.started = time.monotonic() - 601.0
    with pytest.raises(FixAbortedError, match="beyond max_fix_time 600 s"):
        check_run(run, lambda: False, None)


class StartingStreams:
    """A StreamsPort whose streams appear after ``start_after`` ticks (None: never)."""

    def __init__(self, start_after: int | None) -> None:
        self.start_after = start_after
        self.ticks = 0
        self._stats = {name: StreamStats() for name in ("gyro", "tilt", "joint")}
        self.phases: list[Phase] = []
        self.feedback: list[str] = []

    def stats(self, name: str) -> StreamStats:
        return self._stats[name]

    def navsat_latitude(self) -> float | None:
        return None

    async def tick(self, within: float | None = None) -> None:
        self.ticks += 1
        if self.start_after is not None and self.ticks >= self.start_after:
            for stats in self._stats.values():
                stats.arrived(time.monotonic())
        await asyncio.sleep(0.01)

    def report(self, phase: Phase, **_: object) -> None:
        self.phases.append(phase)

    def info(self, message: str) -> None: ...

    def error(self, message: str) -> None: ...


def wait_ready(streams: StartingStreams, startup_wait: float) -> None:
    config = OrchestratorConfig.from_mapping({"latitude_deg": 40.0, "startup_wait": startup_wait})
    sequence = FixSequence(None, streams, streams, streams)  # type: ignore[arg-type]
    asyncio.run(
        sequence.wait_ready(
            config,
            needs_navsat=False,
            feedback=lambda phase, *_: streams.feedback.append(phase),
        )
    )


def test_a_request_at_start_up_waits_for_the_streams() -> None:
    streams = StartingStreams(start_after=5)
    wait_ready(streams, startup_wait=30.0)
    assert Phase.WAITING in streams.phases and streams.ticks >= 5
    assert streams.feedback and "waiting for gyro/rate" in streams.feedback[0]


def test_streams_that_never_come_end_the_wait_with_their_names() -> None:
    with pytest.raises(FixAbortedError, match=r"turntable/joint_states.*startup_wait 0.2 s"):
        wait_ready(StartingStreams(start_after=None), startup_wait=0.2)
