"""Replay: committed and simulated bags against the truth, the sources, and every refusal."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from nfs_ros.bag.reader import read_bag
from nfs_ros.bag.recorder import BagRecorder
from nfs_ros.bag.replay import replay
from nfs_ros.bag.synthetic import (
    SyntheticFix,
    simulate_streams,
    tactical_gyro,
    write_synthetic_bag,
)
from nfs_ros.cli.main import main
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.errors import BagError, EstimationError
from nfs_ros.params.files import load_orchestrator_config
from nfs_ros.sim.physics import BaseTilt

ROOT = Path(__file__).resolve().parents[2]
BAGS = ROOT / "test" / "data" / "bags"
TRUTH = json.loads((BAGS / "truth.json").read_text())
CONTRACT_KEYS = {
    "azimuth_deg", "sigma_deg", "yaw_enu_deg", "scheme", "ambiguous", "azimuth_alternative_deg",
    "latitude_deg", "positions_deg", "budget_deg",
}  # fmt: skip


def _error_deg(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 360.0))


@pytest.mark.parametrize("name", sorted(TRUTH))
def test_committed_bags_replay_within_their_uncertainty(name: str) -> None:
    truth = TRUTH[name]
    params = OrchestratorConfig.from_mapping({"settle_time": truth["settle_time"]})
    result = replay(BAGS / name, params=params)
    out = result.to_json()
    assert set(out) >= CONTRACT_KEYS
    assert out["scheme"] == truth["scheme"]
    assert _error_deg(out["azimuth_deg"], truth["azimuth_deg"]) < 3.0 * out["sigma_deg"]
    assert out["latitude_deg"] == pytest.approx(truth["latitude_deg"], abs=1e-9)
    assert math.isclose(sum(v**2 for v in out["budget_deg"].values()), out["sigma_deg"] ** 2)
    if result.recorded is not None:  # the orchestrator's own bag reproduces its live fix
        assert out["scheme_source"] == "recorded NorthFix"
        assert abs(math.remainder(result.azimuth - result.recorded.azimuth, math.tau)) < 1e-9
        assert result.fix.variance == pytest.approx(result.recorded.variance, rel=1e-9)
    else:
        assert out["scheme_source"] == "inferred from the positions"
        assert "heading" not in out["topics"]


CASES = [  # scheme, azimuth deg, latitude deg, recorder, base roll/pitch deg
    ("four_position", 5.0, 60.0, "nfs", (0.5, 0.2)),
    ("two_position", 200.0, -45.0, "rosbags", (0.0, 0.0)),
    ("multi_position", 120.0, 25.0, "nfs", (-0.3, 0.4)),
]


@pytest.mark.parametrize(("scheme", "azimuth", "latitude", "recorder", "tilt"), CASES)
def test_simulated_bags_recover_the_truth(
    tmp_path: Path,
    scheme: str,
    azimuth: float,
    latitude: float,
    recorder: str,
    tilt: tuple[float, float],
) -> None:
    spec = SyntheticFix(
        scheme,
        math.radians(azimuth),
        math.radians(latitude),
        dwell_time=30.0,
        gyro=tactical_gyro(50.0),
        base=BaseTilt(math.radians(tilt[0]), math.radians(tilt[1])),
        positions=6,
        seed=int(azimuth),
    )
    path = tmp_path / "bag"
    write_synthetic_bag(path, spec, recorder=recorder, namespace="/nfs")  # type: ignore[arg-type]
    result = replay(path)
    out = result.to_json()
    assert _error_deg(out["azimuth_deg"], azimuth) < 3.0 * out["sigma_deg"]
    assert out["sigma_deg"] < 2.0  # the fix carries information
    assert len(out["positions_deg"]) >= 3
    if result.recorded is not None:
        # the live fix (each message fed alone, in arrival order) and the replay (whole
        # arrays) go through the same code: the same fix to the last bit
        assert result.azimuth == result.recorded.azimuth
        assert result.recorded.variances["variance"] == result.fix.variance
        for term, value in result.fix.budget.items():
            assert result.recorded.variances[f"variance_{term}"] == value, term


def test_latitude_sources_in_order(tmp_path: Path) -> None:
    spec = SyntheticFix(
        "four_position", 1.0, math.radians(40.0), dwell_time=10.0, gyro=tactical_gyro(20.0)
    )
    streams = simulate_streams(spec)
    with_fix = tmp_path / "with_fix"  # NorthFix, request and NavSatFix
    write_synthetic_bag(with_fix, spec, streams=streams)
    assert replay(with_fix).latitude_source == "recorded NorthFix"  # what the live fix used
    over = replay(with_fix, latitude_override_deg=41.0)
    assert over.latitude_source == "--latitude" and over.fix.latitude == math.radians(41.0)
    file = replay(with_fix, overrides={"latitude_deg": 39.0})
    assert file.latitude_source == "--params latitude_deg"
    assert file.fix.latitude == math.radians(39.0)
    request_only = tmp_path / "request_only"  # a fix that failed: its request still says
    write_synthetic_bag(request_only, spec, streams=streams, record_fix=False)
    assert replay(request_only).latitude_source == "recorded request (simulated)"
    assert replay(request_only).scheme_source == "recorded request"
    navsat_only = tmp_path / "navsat_only"  # another recorder
    write_synthetic_bag(navsat_only, spec, streams=streams, recorder="rosbags")
    n_fix = len(read_bag(navsat_only).navsat["/nfs/fix"].latitude_deg)
    assert replay(navsat_only).latitude_source == f"/nfs/fix (mean of {n_fix})"
    bare = tmp_path / "bare"
    write_synthetic_bag(bare, spec, streams=streams, navsat=False, recorder="rosbags")
    with pytest.raises(EstimationError, match="no latitude"):
        replay(bare)
    params = OrchestratorConfig.from_mapping({"latitude_deg": 40.0})
    assert replay(bare, params=params).latitude_source == "parameter latitude_deg"


def test_params_yaml_nested_or_dotted_drive_the_segmentation(tmp_path: Path) -> None:
    bag = BAGS / "four_position_az037_lat48"
    nested = tmp_path / "nested.yaml"
    nested.write_text(
        "/**:\n  ros__parameters:\n    settle_time: 2.0\n    boresight_offset_deg: 90.0\n"
        "    gyro:\n      arw_deg_per_sqrt_h: 0.5\n"
    )
    dotted = tmp_path / "dotted.yaml"
    dotted.write_text(
        "/**/orchestrator:\n  ros__parameters:\n    settle_time: 2.0\n"
        "    boresight_offset_deg: 90.0\n    gyro.arw_deg_per_sqrt_h: 0.5\n"
    )
    base = replay(bag, params=OrchestratorConfig.from_mapping({}))
    a = replay(bag, params=load_orchestrator_config(nested))
    b = replay(bag, params=load_orchestrator_config(dotted))
    assert a.azimuth == b.azimuth
    assert a.fix.variance == b.fix.variance > base.fix.variance  # the ARW floor counts
    assert abs(math.remainder(a.azimuth - base.azimuth - math.pi / 2, math.tau)) < 0.05
    late = replay(bag, params=OrchestratorConfig.from_mapping({"settle_time": 10.0}))
    assert late.fix.measuring_time < base.fix.measuring_time - 4 * 7.0
    with pytest.raises(EstimationError, match="no dwells found"):
        replay(bag, params=OrchestratorConfig.from_mapping({"settle_time": 500.0}))


def _copy_without(
    src: Path, dst: Path, drop: set[str], retype: dict[str, str] | None = None
) -> None:
    from nfs_ros.bag.reader import read_raw

    info, messages = read_raw(src)
    with BagRecorder(dst) as bag:
        for name, topic in info.items():
            if name not in drop:
                bag.add_topic(name, topic.msgtype, qos=list(topic.qos))
        for log, topic_name, data in messages:
            if topic_name not in drop:
                bag.write(topic_name, data, log)


def test_missing_and_wrong_topics_are_one_clear_error(tmp_path: Path) -> None:
    src = BAGS / "four_position_az037_lat48"
    _copy_without(src, tmp_path / "no_joints", {"/nfs/turntable/joint_states"})
    with pytest.raises(BagError, match="no sensor_msgs/msg/JointState topic 'turntable/joint"):
        replay(tmp_path / "no_joints")
    with BagRecorder(tmp_path / "wrong") as bag:
        bag.add_topic("/nfs/gyro/rate", "sensor_msgs/msg/Temperature")
        bag.add_topic("/nfs/turntable/joint_states", "sensor_msgs/msg/JointState")
    with pytest.raises(BagError, match="/nfs/gyro/rate is sensor_msgs/msg/Temperature"):
        replay(tmp_path / "wrong")
    with BagRecorder(tmp_path / "two") as bag:
        bag.add_topic("/a/gyro/rate", "sensor_msgs/msg/Imu")
        bag.add_topic("/b/gyro/rate", "sensor_msgs/msg/Imu")
    with pytest.raises(BagError, match="several sensor_msgs/msg/Imu topics match gyro/rate"):
        replay(tmp_path / "two")
    with BagRecorder(tmp_path / "empty") as bag:
        bag.add_topic("/nfs/gyro/rate", "sensor_msgs/msg/Imu")
        bag.add_topic("/nfs/turntable/joint_states", "sensor_msgs/msg/JointState")
    with pytest.raises(BagError, match="has no messages"):
        replay(tmp_path / "empty")
    with pytest.raises(BagError, match="no such bag"):
        replay(tmp_path / "nowhere")


def _cut(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    mcap = next(dst.glob("*.mcap"))
    with mcap.open("r+b") as f:
        f.truncate(mcap.stat().st_size * 3 // 4)  # the tail lost; enough dwells remain
    return dst


def test_cli_prints_json_and_refuses_bad_bags_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    name = "symmetric_two_position_az250_lat-33"
    assert main(["replay", str(BAGS / name), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= CONTRACT_KEYS and out["azimuth_alternative_deg"] is None
    assert main(["replay", str(BAGS / name)]) == 0
    assert "budget (1σ, deg)" in capsys.readouterr().out
    cut = _cut(BAGS / name, tmp_path / "cut")
    for argv in (
        ["replay", str(cut)],
        ["replay", str(tmp_path / "missing")],
        ["replay", str(BAGS / name), "--latitude", "95"],
    ):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("nfs replay: error: "), err
    assert main(["replay", str(cut), "--allow-truncated", "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err.startswith("nfs replay: warning: ") and "truncated at byte" in captured.err
    assert json.loads(captured.out)["bag_complete"] is False


def test_cli_subprocess_exit_codes() -> None:
    name = "foreign_multi_position_az310_lat10"
    ok = subprocess.run(
        [sys.executable, "-m", "nfs_ros.cli.main", "replay", str(BAGS / name), "--json"],
        capture_output=True, text=True, cwd=ROOT, timeout=60, check=False,
    )  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["latitude_source"].startswith("/fix (mean of ")
    bad = subprocess.run(
        [sys.executable, "-m", "nfs_ros.cli.main", "replay", str(BAGS / "nope"), "--json"],
        capture_output=True, text=True, cwd=ROOT, timeout=60, check=False,
    )  # fmt: skip
    assert bad.returncode == 1 and bad.stdout == ""
    assert bad.stderr.strip().count("\n") == 0 and "no such bag" in bad.stderr
