"""The on-demand planner's decisions (nfs_ros/core/demand.py): its coarse stops and the noise
density it plans with. Data from rigid-body rotations (rigid_body.py)."""

from __future__ import annotations

import math

import pytest
from rigid_body import rigid_dwells

from nfs_ros.core import demand
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.demand import Demand, DemandPlanner, predict, white_time

LATITUDE = math.radians(45.0)
ERRORS = OrchestratorConfig.from_mapping({"gyro.arw_deg_per_sqrt_h": 0.012}).error_model()


def test_the_coarse_stage_is_three_short_stops_from_where_the_table_stands() -> None:
    target = math.radians(0.3)
    need = white_time(target, ERRORS.arw**2, LATITUDE)  # 167 s at KVH grade
    coarse = DemandPlanner(Demand(target, 3600.0), latitude=LATITUDE, errors=ERRORS).coarse_plan()
    assert [round(math.degrees(p.angle), 9) for p in coarse] == [0.0, 90.0, 180.0]
    assert {p.role for p in coarse} == {"coarse"}
    assert len({p.dwell for p in coarse}) == 1
    assert sum(p.dwell for p in coarse) < 0.05 * need  # the four 4.2 s stops were 10 %
    # never shorter than the segmenter keeps, nor than a noise estimate per dwell needs
    long = DemandPlanner(
        Demand(target, 3600.0), latitude=LATITUDE, errors=ERRORS, min_dwell=5.0
    ).coarse_plan()
    assert min(p.dwell for p in long) == 5.0
    loose = DemandPlanner(Demand(math.radians(5.0), 3600.0), latitude=LATITUDE, errors=ERRORS)
    assert min(p.dwell for p in loose.coarse_plan()) == demand.COARSE_MIN_DWELL


@pytest.mark.parametrize(("excess", "planned"), [(1.2, 1.0), (3.0, 3.0)])
def test_the_planner_plans_with_the_noise_density_the_fix_itself_uses(
    excess: float, planned: float
) -> None:
    """Dwell variances a little above the ARW's (batch means of few batches scatter so) leave
    the fix weighted by the configured ARW, and the planner's time by it too; clearly more
    noise counts in both."""
    dwell = 30.0
    dwells = rigid_dwells(
        1.0, LATITUDE, [0.0, math.pi / 2, math.pi, 1.5 * math.pi], dwell=dwell,
        rate_variance=excess * ERRORS.arw**2 / dwell,
    )  # fmt: skip
    prediction = predict(dwells, LATITUDE, ERRORS)
    assert prediction is not None
    assert prediction.density == pytest.approx(planned * ERRORS.arw**2, rel=1e-6)
