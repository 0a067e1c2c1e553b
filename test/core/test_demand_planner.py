"""The on-demand planner's decisions (nfs_ros/core/demand.py): its coarse stops and the noise
density it plans with (the estimator's own, estimators.noise_level). Data from rigid-body
rotations (rigid_body.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from rigid_body import rigid_dwells

from nfs_ros.core import demand
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.demand import Demand, DemandPlanner, predict, white_time
from nfs_ros.core.estimators import batch_input, noise_level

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


def test_a_few_long_dwells_among_short_ones_pool_as_few() -> None:
    """The noise pool weights dwells by duration: two long dwells and seven short ones have
    about 2.5 dwells' worth of degrees of freedom, and 1.5x the ARW's variance in every one is
    within their scatter (with the count of 9 it passed as significant)."""
    lengths = [2.0, 2.0, 2.0, 60.0, 60.0, 2.0, 2.0, 2.0, 2.0]
    angles = [k * math.pi / 2 for k in range(len(lengths))]
    dwells = [
        replace(d, duration=t, t_end=d.t_start + t, mean_rate_variance=1.5 * ERRORS.arw**2 / t)
        for d, t in zip(rigid_dwells(1.0, LATITUDE, angles), lengths, strict=True)
    ]
    level = noise_level(batch_input(dwells, LATITUDE), ERRORS)[0]
    assert level == pytest.approx(ERRORS.arw**2, rel=1e-9)
    # the same excess in dwells of equal length (9 dwells' worth) is significant
    equal = [replace(d, mean_rate_variance=1.5 * ERRORS.arw**2 / d.duration)
             for d in rigid_dwells(1.0, LATITUDE, angles)]  # fmt: skip
    level = noise_level(batch_input(equal, LATITUDE), ERRORS)[0]
    assert level == pytest.approx(1.5 * ERRORS.arw**2, rel=1e-9)


def test_a_noisy_coarse_stage_does_not_stretch_the_first_fine_pair() -> None:
    """Short dwells just after a move scatter more (the stage's ringing left after the settle
    test); the first pair is sized by the configured ARW, not by that scatter: about as long as
    after quiet coarse dwells (a 5x density would make it 5x as long)."""
    target = math.radians(0.3)

    def first_leg(excess: float) -> float:
        planner = DemandPlanner(Demand(target, 3600.0), latitude=LATITUDE, errors=ERRORS)
        coarse = planner.coarse_plan()
        length = coarse[0].dwell
        dwells = rigid_dwells(
            1.0, LATITUDE, [p.angle for p in coarse], dwell=length,
            rate_variance=excess * ERRORS.arw**2 / length,
        )  # fmt: skip
        return planner.next_leg(dwells, coarse[-1].angle, 3600.0, 5.0).dwell

    quiet, noisy = first_leg(1.0), first_leg(5.0)
    assert quiet > 10.0 * demand.LEG_MIN
    assert noisy < 1.2 * quiet


def test_the_answer_never_says_the_target_was_reached_when_the_fix_misses_it() -> None:
    """The stop is decided on the samples seen at the look; the fix solves all of them, and the
    few in between can raise its noise estimate: the answer then says so."""
    ask = Demand(math.radians(2.0), 300.0)
    reached = demand.describe_stop(demand.STOP_TARGET, ask, math.radians(1.99), 8.0)
    assert reached == "target 2.000 deg reached in 8 s"
    missed = demand.describe_stop(demand.STOP_TARGET, ask, math.radians(2.415), 8.0)
    assert "reached" not in missed
    assert "predicted at the stop" in missed and "2.415 deg" in missed
