"""`nfs allan` end to end: real MCAP/SQLite bags written with rosbags, CSV/NPY, params YAML."""

import json
import subprocess
import sys
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from nfs_ros.bag.reader import read_imu
from nfs_ros.cli.main import main
from nfs_ros.errors import BagError
from nfs_ros.params.files import orchestrator_values

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
RATE_HZ = 100.0
ROOT = Path(__file__).resolve().parents[2]


def _imu(stamp_ns: int, rate: float, frame: str) -> Any:
    vec = T["geometry_msgs/msg/Vector3"]
    return T["sensor_msgs/msg/Imu"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](
                sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9
            ),
            frame_id=frame,
        ),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.array([-1.0] + [0.0] * 8),
        angular_velocity=vec(x=rate, y=0.0, z=0.0),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vec(x=0.0, y=0.0, z=0.0),
        linear_acceleration_covariance=np.array([-1.0] + [0.0] * 8),
    )


def write_bag(
    path: Path,
    rate: np.ndarray,
    *,
    storage: StoragePlugin = StoragePlugin.MCAP,
    topic: str = "/nfs/gyro/rate",
    skip: Collection[int] = (),
) -> None:
    with Writer(path, version=9, storage_plugin=storage) as writer:
        conn = writer.add_connection(topic, "sensor_msgs/msg/Imu", typestore=TS)
        other = writer.add_connection("/nfs/status", "std_msgs/msg/String", typestore=TS)
        for i, value in enumerate(rate):
            if i in skip:
                continue
            t = 1_700_000_000 * 10**9 + i * 10_000_000
            frame = "gyro_link" if i % 2 else "g"  # varying string length moves the payload
            writer.write(conn, t, TS.serialize_cdr(_imu(t, float(value), frame), conn.msgtype))
        msg = T["std_msgs/msg/String"](data="done")
        writer.write(other, t, TS.serialize_cdr(msg, other.msgtype))


@pytest.fixture(scope="module")
def rate() -> np.ndarray:
    rng = np.random.default_rng(3)
    return 2e-5 + 1e-4 * rng.standard_normal(3000)  # white: ARW 1e-5 rad/√s


def run_cli(args: Sequence[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(["allan", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_reader_round_trip(tmp_path: Path, rate: np.ndarray, storage: StoragePlugin) -> None:
    write_bag(tmp_path / "bag", rate, storage=storage)
    series = read_imu(tmp_path / "bag")
    assert series.topic == "/nfs/gyro/rate"
    np.testing.assert_array_equal(series.angular_velocity_x, rate)
    np.testing.assert_allclose(np.diff(series.stamp), 0.01, atol=1e-6)


def test_cli_json_from_mcap_bag(
    tmp_path: Path, rate: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    write_bag(tmp_path / "bag", rate, skip={1000, 1001})
    code, out, err = run_cli([tmp_path / "bag", "--json"], capsys)
    assert code == 0, err
    report = json.loads(out)
    assert report["topic"] == "/nfs/gyro/rate" and report["n_samples"] == 2998
    assert report["rate_hz"] == pytest.approx(RATE_HZ)
    assert report["sampling"]["gaps"] == 1 and report["sampling"]["missing_samples"] == 2
    assert "gap" in err and err.count("\n") == 1
    arw = report["noise"]["arw_deg_per_sqrt_h"]
    expected = 1e-4 / RATE_HZ**0.5 * 60 * 180 / np.pi  # per-sample std / √f, in °/√h
    assert arw["value"] == pytest.approx(expected, rel=0.10) and arw["observed"]
    assert report["allan"]["tau_s"][0] == pytest.approx(0.01)
    assert set(report["prediction"]["best"]) >= {"two_position", "four_position"}


def test_subprocess_bad_bags_give_one_line(tmp_path: Path, rate: np.ndarray) -> None:
    write_bag(tmp_path / "bag", rate)
    truncated = tmp_path / "cut"
    truncated.mkdir()
    data = (tmp_path / "bag" / "bag.mcap").read_bytes()
    (truncated / "cut.mcap").write_bytes(data[: len(data) // 2])
    (truncated / "metadata.yaml").write_text(
        (tmp_path / "bag" / "metadata.yaml").read_text().replace("bag.mcap", "cut.mcap")
    )
    cases: dict[str, list[object]] = {
        "truncated": [truncated],
        "missing topic": [tmp_path / "bag", "--topic", "/nfs/gyro/nope"],
        "wrong type": [tmp_path / "bag", "--topic", "/nfs/status"],
        "missing file": [tmp_path / "absent"],
    }
    for name, args in cases.items():
        proc = subprocess.run(
            [sys.executable, "-m", "nfs_ros.cli.main", "allan", *map(str, args)],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=60,
        )
        assert proc.returncode != 0, name
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("nfs allan: error:"), (name, proc.stderr)
        assert proc.stdout == "", name


def test_reader_errors_are_typed(tmp_path: Path, rate: np.ndarray) -> None:
    write_bag(tmp_path / "bag", rate)
    with pytest.raises(BagError, match="no topic /x"):
        read_imu(tmp_path / "bag", "/x")
    with pytest.raises(BagError, match="not sensor_msgs/msg/Imu"):
        read_imu(tmp_path / "bag", "/nfs/status")


def test_csv_and_npy_inputs(
    tmp_path: Path, rate: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    np.save(tmp_path / "r.npy", rate)
    code, out, _ = run_cli([tmp_path / "r.npy", "--rate", RATE_HZ, "--json"], capsys)
    assert code == 0
    from_npy = json.loads(out)
    t = np.arange(rate.size) / RATE_HZ
    lines = ["time,rate"] + [f"{float(a)!r},{float(b)!r}" for a, b in zip(t, rate, strict=True)]
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    code, out, _ = run_cli([tmp_path / "r.csv", "--json"], capsys)
    assert code == 0
    from_csv = json.loads(out)
    np.testing.assert_allclose(
        from_csv["allan"]["adev_deg_per_h"], from_npy["allan"]["adev_deg_per_h"], rtol=1e-12
    )
    code, _, err = run_cli([tmp_path / "r.npy"], capsys)
    assert code == 1 and "--rate" in err


def test_write_params_keeps_other_keys_and_comments(
    tmp_path: Path, rate: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    params = tmp_path / "orchestrator.yaml"
    params.write_text(
        "# orchestrator parameters\n"
        "/**/orchestrator:\n"
        "  ros__parameters:\n"
        "    latitude_deg: 47.5  # site latitude\n"
        "    gyro:\n"
        "      arw_deg_per_sqrt_h: 0.5  # old value\n"
        "      scale_factor_error_ppm: 100.0  # datasheet\n"
        "    scheme: four_position\n"
        "other_node:\n"
        "  ros__parameters:\n"
        "    x: 1\n"
    )
    np.save(tmp_path / "r.npy", rate)
    code, out, err = run_cli(
        [tmp_path / "r.npy", "--rate", RATE_HZ, "--json", "--write-params", params], capsys
    )
    assert code == 0, err
    written = json.loads(out)["written_params"]
    text = params.read_text()
    assert "# site latitude" in text and "# datasheet" in text  # the written line: the fit
    data = yaml.safe_load(text)
    ros = data["/**/orchestrator"]["ros__parameters"]
    assert ros["latitude_deg"] == 47.5 and ros["scheme"] == "four_position"
    assert data["other_node"] == {"ros__parameters": {"x": 1}}
    assert ros["gyro"]["scale_factor_error_ppm"] == 100.0
    for key in ("arw_deg_per_sqrt_h", "bias_instability_deg_per_h"):
        assert ros["gyro"][key] == pytest.approx(written[f"gyro.{key}"], rel=1e-5)
    assert "rate_random_walk_deg_per_h_per_sqrt_h" in ros["gyro"]
    # a new file gets the ROS layout
    fresh = tmp_path / "new.yaml"
    assert (
        run_cli([tmp_path / "r.npy", "--rate", RATE_HZ, "--write-params", fresh], capsys)[0] == 0
    )
    assert orchestrator_values(fresh)["gyro.arw_deg_per_sqrt_h"] > 0.0


def test_plot_is_written(
    tmp_path: Path, rate: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("matplotlib")
    np.save(tmp_path / "r.npy", rate)
    png = tmp_path / "allan.png"
    code, out, _ = run_cli([tmp_path / "r.npy", "--rate", RATE_HZ, "--plot", png], capsys)
    assert code == 0 and "angle random walk" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _write_rig_bag(
    path: Path, rate: np.ndarray, *, gyro: bool = True, turn_deg: float = 0.0,
    tilt_change_deg: float = 0.0,
) -> None:  # fmt: skip
    """A bag like a bringup's: gyro rate, inclinometer tilt (Imu orientation), joint states."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        g = (
            writer.add_connection("/nfs/gyro/rate", "sensor_msgs/msg/Imu", typestore=TS)
            if gyro
            else None
        )
        tilt = writer.add_connection("/nfs/inclinometer/tilt", "sensor_msgs/msg/Imu", typestore=TS)
        joints = writer.add_connection(
            "/nfs/turntable/joint_states", "sensor_msgs/msg/JointState", typestore=TS
        )
        n = rate.size
        for i, value in enumerate(rate):
            t = 1_700_000_000 * 10**9 + i * 10_000_000
            if g is not None:
                writer.write(g, t, TS.serialize_cdr(_imu(t, float(value), "gyro"), g.msgtype))
            if i % 10 == 0:
                roll = np.radians(0.5 + tilt_change_deg * (i > n // 2)) / 2.0
                msg = _imu(t, float(value), "tilt")
                msg.orientation = T["geometry_msgs/msg/Quaternion"](
                    x=float(np.sin(roll)), y=0.0, z=0.0, w=float(np.cos(roll))
                )
                writer.write(tilt, t, TS.serialize_cdr(msg, tilt.msgtype))
                angle = np.radians(turn_deg) * (i > n // 2)
                js = T["sensor_msgs/msg/JointState"](
                    header=msg.header, name=["turntable"], position=np.array([angle]),
                    velocity=np.zeros(1), effort=np.zeros(1),
                )  # fmt: skip
                writer.write(joints, t, TS.serialize_cdr(js, joints.msgtype))


def test_no_gyro_topic_is_refused_unless_named(
    tmp_path: Path, rate: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    _write_rig_bag(tmp_path / "bag", rate, gyro=False)
    code, out, err = run_cli([tmp_path / "bag", "--json"], capsys)
    assert code == 1 and out == ""
    assert "no gyro/rate Imu topic" in err and "/nfs/inclinometer/tilt" in err
    code, out, err = run_cli(
        [tmp_path / "bag", "--json", "--topic", "/nfs/inclinometer/tilt"], capsys
    )
    assert code == 0 and "not a gyro/rate topic" in err
    assert json.loads(out)["topic"] == "/nfs/inclinometer/tilt"


@pytest.mark.parametrize(
    ("motion", "expected"),
    [({"turn_deg": 90.0}, "turntable moved 90"), ({"tilt_change_deg": 0.3}, "tilt changed")],
)
def test_a_record_that_is_not_static_is_refused(
    tmp_path: Path,
    rate: np.ndarray,
    capsys: pytest.CaptureFixture[str],
    motion: dict[str, float],
    expected: str,
) -> None:
    _write_rig_bag(
        tmp_path / "bag",
        rate,
        turn_deg=motion.get("turn_deg", 0.0),
        tilt_change_deg=motion.get("tilt_change_deg", 0.0),
    )
    params = tmp_path / "p.yaml"
    code, out, err = run_cli([tmp_path / "bag", "--write-params", params], capsys)
    assert code == 1 and out == "" and "not a static record" in err and expected in err
    assert not params.exists()
    code, out, err = run_cli([tmp_path / "bag", "--json", "--allow-motion"], capsys)
    assert code == 0 and "NOT STATIC" in err and expected in err
    assert json.loads(out)["static"]["static"] is False
    code, _, err = run_cli([tmp_path / "bag", "--allow-motion", "--write-params", params], capsys)
    assert code == 1 and "refusing --write-params" in err and not params.exists()
    # the same bag, still: analysed without a word about motion
    _write_rig_bag(tmp_path / "still", rate)
    code, out, err = run_cli([tmp_path / "still", "--json"], capsys)
    assert code == 0 and err == "" and json.loads(out)["static"] == {"static": True, "reasons": []}


def test_a_rate_record_whose_mean_jumps_is_refused(
    tmp_path: Path, rate: np.ndarray, capsys: pytest.CaptureFixture[str]
) -> None:
    quiet = 2e-5 + 1e-5 * np.random.default_rng(4).standard_normal(3000)
    jumped = quiet.copy()
    jumped[1700:] += 1e-4  # the axis turned: 20 °/h more Earth rate
    np.save(tmp_path / "j.npy", jumped)
    code, _, err = run_cli([tmp_path / "j.npy", "--rate", RATE_HZ], capsys)
    assert code == 1 and "mean rate jumps" in err and "t = 17" in err
    np.save(tmp_path / "r.npy", quiet)
    assert run_cli([tmp_path / "r.npy", "--rate", RATE_HZ], capsys)[0] == 0


def test_written_params_are_the_fit_and_say_what_is_a_bound(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """ARW + RRW only: bias instability written as 0, flagged as a bound in file, JSON, plot."""
    from nfs_ros.bench.allan_records import record, truth
    from nfs_ros.cli.allan import term_labels
    from nfs_ros.core import allan

    y = record("arw+rrw", 1 << 17, 10.0, 1)
    np.save(tmp_path / "r.npy", y)
    params = tmp_path / "orchestrator.yaml"
    params.write_text(
        "/**/orchestrator:\n  ros__parameters:\n    gyro:\n"
        "      bias_instability_deg_per_h: 0.05\n"
    )
    code, out, err = run_cli(
        [tmp_path / "r.npy", "--rate", 10, "--json", "--write-params", params], capsys
    )
    assert code == 0, err
    report = json.loads(out)
    terms = report["fit"]["terms"]
    assert terms["bias_instability_deg_per_h"]["kind"] == "upper bound"
    assert terms["rate_random_walk_deg_per_h_per_sqrt_h"]["kind"] == "measured"
    assert report["noise"]["bias_instability_deg_per_h"]["kind"] == "upper bound"
    written = report["written_params"]
    assert written["gyro.bias_instability_deg_per_h"] == 0.0
    true = truth("arw+rrw", 10.0)
    k = written["gyro.rate_random_walk_deg_per_h_per_sqrt_h"] * np.radians(1) / 3600 / 60
    assert k == pytest.approx(true["rate_random_walk"], rel=0.35)
    text = params.read_text()
    bi_line = next(line for line in text.splitlines() if "bias_instability" in line)
    assert "bias_instability_deg_per_h: 0.0  #" in bi_line and "a bound" in bi_line
    assert "measured" in next(line for line in text.splitlines() if "rate_random" in line)
    curve = allan.allan_deviation(y, 10.0)
    labels = term_labels(allan.read_noise_terms(curve))
    assert "bound" in labels["bias_instability"] and "measured" not in labels["bias_instability"]
    assert "upper bound" in labels["reading_bias_instability"]
    assert "measured" in labels["rate_random_walk"] and "measured" in labels["arw"]
