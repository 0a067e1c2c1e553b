"""The accuracy bench's machinery: its batch solve is solve(), its dwells are the segmenter's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nfs_ros.bench import accuracy
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.estimators import solve
from nfs_ros.core.schemes import plan
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.types import Fix
from nfs_ros.sim.physics import BaseTilt, FixRun, GyroSimConfig, InclinometerSimConfig, Rig

KVH = GyroSimConfig(arw=math.radians(0.012) / 60, bias_instability=math.radians(0.05) / 3600,
                    rate_hz=10.0)


def test_solve_many_is_solve_fix_by_fix() -> None:
    cfg = OrchestratorConfig.from_mapping({})
    run = FixRun(Rig(np.array([0.3, 2.0, 4.0]), 0.8, BaseTilt(np.zeros(3), np.full(3, 0.02))),
                 KVH, 5, runs=3, inclinometer=InclinometerSimConfig(1e-5, 0.0, 0.0, 1.0))
    fixes = run.visit_plan(plan("four_position", 20.0))
    lat = np.array([0.8, 0.8001, 0.7999])
    res = accuracy.solve_many("four_position", fixes, lat, cfg)
    for i, dwells in enumerate(fixes):
        one = solve("four_position", dwells, latitude=float(lat[i]), errors=cfg.error_model())
        many = res[i]
        assert isinstance(many, Fix)
        assert many.azimuth == pytest.approx(one.azimuth, abs=1e-12)
        assert many.variance == pytest.approx(one.variance, rel=1e-9)


def test_the_runs_dwells_are_what_the_segmenter_finds_in_its_streams() -> None:
    run = FixRun(Rig(1.0, 0.7, BaseTilt(0.01, -0.02)), KVH, 7, record=True,
                 inclinometer=InclinometerSimConfig(1e-5, 0.0, 0.0, 2.0))
    dwells = run.visit_plan(plan("two_position", 20.0), settle=2.0)[0]
    assert run.recording is not None
    rec = run.recording.arrays()
    seg = DwellSegmenter(settle_time=2.0)
    events = sorted(
        [(t, 0, a, m) for t, a, m in zip(rec["joint_t"], rec["angle"], rec["motion"], strict=True)]
        + [(t, 1, r, 0.0) for t, r in zip(rec["gyro_t"], rec["rate"], strict=True)]
        + [(t, 2, r, p) for t, r, p in zip(rec["tilt_t"], rec["roll"], rec["pitch"], strict=True)],
        key=lambda e: (e[0], e[1]),
    )
    for t, kind, a, b in events:
        if kind == 0:
            seg.feed_joint(t, a, int(b))
        elif kind == 1:
            seg.feed_rate(t, a)
        else:
            seg.feed_tilt(t, a, b)
    seg.close()
    found = seg.dwells
    assert [d.angle for d in found] == pytest.approx([d.angle for d in dwells], abs=1e-12)
    for mine, theirs in zip(dwells, found, strict=True):
        assert abs(mine.sample_count - theirs.sample_count) <= 2  # edges: ± one sample
        assert mine.mean_rate == pytest.approx(theirs.mean_rate, abs=3 * math.sqrt(
            mine.mean_rate_variance))
        assert mine.pitch == pytest.approx(theirs.pitch, abs=1e-4)


def test_a_white_noise_cell_is_calibrated_and_near_its_bound() -> None:
    rng = np.random.default_rng(3)
    setting = accuracy.Setting("kvh", {}, 0.0, colored=False)
    d = accuracy.simulate_cell("four_position", 60.0, 30.0, 60, setting, rng, rate_hz=5.0)
    assert d["valid"].all()
    nees = float(np.mean(d["err"] ** 2 / d["var"]))
    assert 0.6 < nees < 1.5  # 60 runs: χ²₆₀/60 lies in [0.67, 1.39] 95 % of the time
    eff = math.sqrt(float(np.mean(d["bound"] ** 2)) / float(np.mean(d["err"] ** 2)))
    assert 0.75 < eff < 1.3
