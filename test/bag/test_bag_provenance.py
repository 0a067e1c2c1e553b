"""What a bag records about its fix, and `./nfs replay` reproducing the live fix from it alone."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from nfs_ros.bag.provenance import (
    METADATA_RECORD,
    PARAMS_KEY,
    PLAN_KEY,
    RECORDING_KEY,
    REQUEST_KEY,
    parse,
)
from nfs_ros.bag.reader import read_bag
from nfs_ros.bag.replay import replay
from nfs_ros.bag.synthetic import SyntheticFix, tactical_gyro, write_synthetic_bag
from nfs_ros.cli.main import main
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.schemes import plan
from nfs_ros.errors import ConfigError

# far from the defaults: a replay with defaults gives another fix
LIVE = {
    "settle_time": 3.0,
    "gyro.arw_deg_per_sqrt_h": 0.03,
    "boresight_offset_deg": 12.5,
    "tilt.sigma_deg": 0.02,
    "latitude_sigma_deg": 0.5,
}


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    spec = SyntheticFix(
        "four_position", math.radians(70.0), math.radians(35.0), dwell_time=8.0,
        gyro=tactical_gyro(40.0), settle_time=3.0, seed=3,
    )  # fmt: skip
    path = tmp_path_factory.mktemp("provenance") / "bag"
    write_synthetic_bag(path, spec, params=OrchestratorConfig.from_mapping(LIVE))
    return path


def test_custom_data_in_metadata_yaml_and_in_the_mcap_file(bag: Path) -> None:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = meta["custom_data"]
    assert custom[RECORDING_KEY] == "complete"
    with (bag / "bag.mcap").open("rb") as f:  # Foxglove's reader finds the same record
        records = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert records[METADATA_RECORD] == {k: v for k, v in custom.items() if k != RECORDING_KEY}
    params = json.loads(custom[PARAMS_KEY])
    assert params["settle_time"] == 3.0 and params["boresight_offset_deg"] == 12.5
    assert params["latitude_deg"] is None  # NaN: not set
    assert set(params) == set(OrchestratorConfig.from_mapping({}).to_mapping())
    request = json.loads(custom[REQUEST_KEY])
    assert request["scheme"] == "four_position" and request["dwell_time"] == 8.0
    assert request["latitude"] == pytest.approx(math.radians(35.0))
    planned = [(math.degrees(p.angle), p.dwell) for p in plan("four_position", 8.0)]
    assert [(p["angle_deg"], p["dwell_s"]) for p in json.loads(custom[PLAN_KEY])] == planned
    assert custom["nfs_ros.version"]
    assert read_bag(bag).provenance.config() == OrchestratorConfig.from_mapping(LIVE)


def test_replay_of_the_bag_alone_is_the_live_fix(bag: Path) -> None:
    result = replay(bag)
    assert result.recorded is not None
    assert result.params_source.startswith("recorded in the bag")
    assert abs(math.remainder(result.azimuth - result.recorded.azimuth, math.tau)) < 1e-9
    assert result.fix.variance == pytest.approx(result.recorded.variance, rel=1e-9)
    defaults = replay(bag, params=OrchestratorConfig.from_mapping({}))
    assert abs(math.remainder(defaults.azimuth - result.azimuth, math.tau)) > 0.1  # boresight
    assert defaults.fix.variance != pytest.approx(result.fix.variance, rel=1e-3)


def test_params_and_latitude_override_and_say_so(
    bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    file = tmp_path / "p.yaml"
    file.write_text("/**:\n  ros__parameters:\n    boresight_offset_deg: 0.0\n")
    assert main(["replay", str(bag), "--params", str(file), "--latitude", "36", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["params_source"].startswith("recorded in the bag")
    assert out["params_source"].endswith(f"--params {file} overrides boresight_offset_deg")
    assert out["latitude_source"] == "--latitude" and out["latitude_deg"] == pytest.approx(36.0)
    assert "note: parameters recorded in the bag" in captured.err
    assert "latitude from --latitude" in captured.err
    recorded = replay(bag)
    moved = math.degrees(math.remainder(math.radians(out["azimuth_deg"]) - recorded.azimuth,
                                        math.tau))  # fmt: skip
    assert moved == pytest.approx(-12.5, abs=1.0)  # the boresight override took effect
    assert main(["replay", str(bag)]) == 0
    table = capsys.readouterr()
    assert "parameters recorded in the bag" in table.out and table.err == ""


def test_recorded_values_this_version_refuses_are_one_clear_error(bag: Path) -> None:
    with pytest.raises(ConfigError, match=r"settle_time=-1\.0 outside"):
        replay(bag, overrides={"settle_time": -1.0})


def test_a_bag_recorded_before_a_parameter_replays_as_it_was_recorded() -> None:
    """settle_block_time, noise_after_settle_window, settle_variance_ratio and gyro.noise_test
    came later: a bag without them keeps the old settle test, noise estimate and noise test, one
    that records them (this version's) its own values; an override still wins."""
    old = {"settle_time": 2.0}
    new = OrchestratorConfig.from_mapping({}).to_mapping()
    names = ("settle_block_time", "noise_after_settle_window", "settle_variance_ratio")
    params = (*names, "gyro.noise_test")
    fields = (*names, "noise_test")
    assert tuple(new[name] for name in params) == (0.025, True, 3.0, "chi2")
    for custom, expected in (
        ({}, (0.05, False, 2.0, "normal")),
        ({PARAMS_KEY: json.dumps(old)}, (0.05, False, 2.0, "normal")),
        ({PARAMS_KEY: json.dumps(new)}, (0.025, True, 3.0, "chi2")),
    ):
        config = parse(custom).config()
        assert tuple(getattr(config, name) for name in fields) == expected
        assert config.error_model().noise_test == expected[-1]
    overridden = parse({PARAMS_KEY: json.dumps(old)}).config({"noise_after_settle_window": True})
    assert overridden.noise_after_settle_window is True
