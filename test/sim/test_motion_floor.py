"""The overhead bench's motion floor: the least time a stage needs for the moves of a fix,
checked against the simulated stage's own motion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nfs_ros.bench.system import motion_floor
from nfs_ros.sim.stage import TurntableStage
from nfs_ros.sim.world import SimParams


def stage_time(params: SimParams, targets_deg: list[float]) -> float:
    """Seconds the simulated stage takes to make the moves (stepped at 1 ms)."""
    stage = TurntableStage(params.turntable_config(), np.random.default_rng(0))
    total = 0.0
    for target in targets_deg:
        stage.command(math.radians(target))
        stage.update(1e-3)
        total += 1e-3
        while stage.since_arrival < 0.0:
            stage.update(1e-3)
            total += 1e-3
    return total


def test_the_floor_is_what_the_simulated_stage_takes() -> None:
    params = SimParams()  # 90 deg/s, 180 deg/s^2
    floor = motion_floor([90.0, 180.0, 0.0], params)
    assert floor == pytest.approx(stage_time(params, [90.0, 180.0, 0.0]), abs=0.02)
    short = motion_floor([10.0], params)  # a triangle, short of the rate limit
    assert short == pytest.approx(stage_time(params, [10.0]), abs=0.01)
    assert motion_floor([0.0, 0.0], params) == 0.0  # where the table stands: no move
