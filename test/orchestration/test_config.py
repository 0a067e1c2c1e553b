"""The orchestrator's parameters: one set of defaults, the YAML agrees, bad values refused."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest

from nfs_ros.core.config import ORCHESTRATOR_PARAMS, OrchestratorConfig
from nfs_ros.errors import ConfigError
from nfs_ros.params.files import load_orchestrator_config, orchestrator_values

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_yaml_lists_every_parameter_with_its_default() -> None:
    values = orchestrator_values(ROOT / "config" / "orchestrator.yaml")
    assert set(values) == {spec.name for spec in ORCHESTRATOR_PARAMS}
    for spec in ORCHESTRATOR_PARAMS:
        if isinstance(spec.default, float) and math.isnan(spec.default):
            assert math.isnan(values[spec.name])
        else:
            assert values[spec.name] == spec.default, spec.name
    loaded = load_orchestrator_config(ROOT / "config" / "orchestrator.yaml")
    default = OrchestratorConfig.from_mapping({})
    assert math.isnan(loaded.latitude_deg) and loaded.latitude is None  # NaN: "not set"
    assert replace(loaded, latitude_deg=0.0) == replace(default, latitude_deg=0.0)


def test_nested_and_namespaced_keys(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    settle_time: 5.0\n    sim:\n      azimuth_deg: 3.0\n"
        "/nfs/orchestrator:\n  ros__parameters:\n    gyro:\n      arw_deg_per_sqrt_h: 0.002\n"
        "    latitude_deg: 45.5\n"
    )
    config = load_orchestrator_config(path)
    assert config.settle_time == 5.0
    assert config.arw_deg_per_sqrt_h == 0.002
    assert config.latitude == pytest.approx(math.radians(45.5))
    assert config.error_model().arw == pytest.approx(0.002 * math.pi / 180 / 60)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"dwell_time": -1.0}, "dwell_time"),
        ({"gyro.arw_deg_per_sqrt_h": math.inf}, "finite"),
        ({"scheme": "spiral"}, "scheme 'spiral' unknown; known: two_position, "),
        ({"gyro.noise_test": "chi-2"}, "gyro.noise_test 'chi-2' unknown; known: chi2, normal"),
        ({"gyro.noise_test": 2}, "gyro.noise_test must be a string"),
        ({"record": "yes"}, "true or false"),
        ({"multi_position.count": 2.5}, "whole number"),
        ({"no_such": 1}, "unknown orchestrator parameter"),
    ],
)
def test_bad_values_are_refused(values: dict[str, object], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        OrchestratorConfig.from_mapping(values)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_orchestrator_config(tmp_path / "nope.yaml")
