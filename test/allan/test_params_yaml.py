"""`--write-params` editing: comments kept, keys replaced in place, bad files refused."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from nfs_ros.cli.params_yaml import format_value, update_parameters
from nfs_ros.errors import ConfigError
from nfs_ros.params.files import load_orchestrator_config, orchestrator_values

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "config" / "orchestrator.yaml"
VALUES = {"arw_deg_per_sqrt_h": 0.0123456, "bias_instability_deg_per_h": 0.0}


def _changed_lines(before: str, after: str) -> tuple[list[str], list[str]]:
    old, new = before.splitlines(), after.splitlines()
    return [x for x in old if x not in new], [x for x in new if x not in old]


def test_shipped_config_keeps_every_comment_and_line(tmp_path: Path) -> None:
    params = tmp_path / "orchestrator.yaml"
    shutil.copy(SHIPPED, params)
    before = params.read_text()
    update_parameters(params, "gyro", VALUES, comments={"arw_deg_per_sqrt_h": "fit ±1 %"})
    after = params.read_text()
    comments = [line for line in before.splitlines() if line.lstrip().startswith("#")]
    assert comments and all(line in after.splitlines() for line in comments)
    removed, added = _changed_lines(before, after)
    # only the two value lines changed, in place, with the same indentation
    assert len(removed) == len(added) == 2
    assert all(a.split(":")[0] == r.split(":")[0] for a, r in zip(added, removed, strict=True))
    assert len(after.splitlines()) == len(before.splitlines())
    assert "arw_deg_per_sqrt_h: 0.0123456  # fit ±1 %" in after
    load_orchestrator_config(params)  # the node accepts it
    assert orchestrator_values(params)["gyro.arw_deg_per_sqrt_h"] == 0.0123456
    gyro = yaml.safe_load(after)["/**/orchestrator"]["ros__parameters"]["gyro"]
    assert gyro["arw_deg_per_sqrt_h"] == 0.0123456 and gyro["bias_instability_deg_per_h"] == 0.0


@pytest.mark.parametrize("section", ["/*/orchestrator", "/**/orchestrator", "/nfs/orchestrator"])
def test_namespaced_sections_are_edited_in_place(tmp_path: Path, section: str) -> None:
    params = tmp_path / "p.yaml"
    params.write_text(
        "# site file\n"
        f"{section}:\n"
        "    ros__parameters:  # four-space indent\n"
        "        latitude_deg: 47.5  # site latitude\n"
        "        gyro:\n"
        "            # old datasheet value\n"
        "            arw_deg_per_sqrt_h: 0.5  # datasheet\n"
        "            scale_factor_error_ppm: 100.0\n"
        "gyro_driver:\n"
        "    ros__parameters:\n"
        "        port: /dev/ttyUSB0\n"
    )
    before = params.read_text()
    update_parameters(params, "gyro", VALUES)
    after = params.read_text()
    removed, added = _changed_lines(before, after)
    assert removed == ["            arw_deg_per_sqrt_h: 0.5  # datasheet"]
    assert added == [
        "            arw_deg_per_sqrt_h: 0.0123456  # datasheet",
        "            bias_instability_deg_per_h: 0.0  # from ./nfs allan",
    ]
    assert after.count("arw_deg_per_sqrt_h") == 1
    seen = orchestrator_values(params)
    assert seen["gyro.arw_deg_per_sqrt_h"] == 0.0123456 and seen["latitude_deg"] == 47.5
    assert load_orchestrator_config(params).latitude_deg == 47.5  # what replay and the node get


def test_wildcard_and_node_sections(tmp_path: Path) -> None:
    """A key is replaced in every section the node reads it from; new keys go to the node's."""
    params = tmp_path / "p.yaml"
    params.write_text(
        "/**:\n"
        "  ros__parameters:\n"
        "    gyro.arw_deg_per_sqrt_h: 0.3  # shared, dotted\n"
        "    gyro.bias_instability_deg_per_h: 0.2\n"
        "/nfs/orchestrator:\n"
        "  ros__parameters:\n"
        "    gyro:\n"
        "      arw_deg_per_sqrt_h: 0.5\n"
    )
    update_parameters(params, "gyro", {**VALUES, "rate_random_walk_deg_per_h_per_sqrt_h": 0.01})
    data = yaml.safe_load(params.read_text())
    shared = data["/**"]["ros__parameters"]
    node = data["/nfs/orchestrator"]["ros__parameters"]["gyro"]
    assert shared["gyro.arw_deg_per_sqrt_h"] == 0.0123456  # no stale value left to shadow it
    assert node["arw_deg_per_sqrt_h"] == 0.0123456
    assert shared["gyro.bias_instability_deg_per_h"] == 0.0  # only '/**' sets it
    assert node["rate_random_walk_deg_per_h_per_sqrt_h"] == 0.01  # new: in the node section
    seen = orchestrator_values(params)
    assert seen["gyro.arw_deg_per_sqrt_h"] == 0.0123456
    assert seen["gyro.bias_instability_deg_per_h"] == 0.0


def test_a_bare_node_name_is_not_the_namespaced_node(tmp_path: Path) -> None:
    """rcl applies 'orchestrator:' to /orchestrator only: the node in /nfs gets its own section."""
    params = tmp_path / "p.yaml"
    params.write_text(
        "orchestrator:\n  ros__parameters:\n    gyro:\n      arw_deg_per_sqrt_h: 0.5\n"
    )
    update_parameters(params, "gyro", VALUES)
    data = yaml.safe_load(params.read_text())
    assert data["orchestrator"]["ros__parameters"]["gyro"] == {"arw_deg_per_sqrt_h": 0.5}
    assert data["/**/orchestrator"]["ros__parameters"]["gyro"] == VALUES


def test_wildcard_only_and_new_file(tmp_path: Path) -> None:
    shared = tmp_path / "shared.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    use_sim_time: false\n")
    update_parameters(shared, "gyro", VALUES)
    assert yaml.safe_load(shared.read_text())["/**"]["ros__parameters"]["gyro"] == VALUES
    other = tmp_path / "other.yaml"
    other.write_text("# drivers only\ngyro_driver:\n  ros__parameters:\n    port: /dev/ttyS0\n")
    update_parameters(other, "gyro", VALUES)
    text = other.read_text()
    assert text.startswith("# drivers only\ngyro_driver:")
    assert orchestrator_values(other)["gyro.arw_deg_per_sqrt_h"] == 0.0123456
    fresh = tmp_path / "fresh.yaml"
    update_parameters(fresh, "gyro", VALUES)
    assert yaml.safe_load(fresh.read_text()) == {
        "/**/orchestrator": {"ros__parameters": {"gyro": VALUES}}
    }


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("orchestrator:\n  ros__parameters:\n    gyro: {a: 1\n", "cannot parse"),
        ("orchestrator:\n  ros__parameters:\n    x: 1\n    x: 2\n", "duplicate key"),
        ("/**/orchestrator:\n  ros__parameters:\n    gyro: 3\n", "not a mapping"),
        ("- a\n- b\n", "not a ROS parameter file"),
        ("/nfs/orchestrator:\n  other: 1\n", "no ros__parameters"),
        ("orchestrator:\n  other: 1\n", "ros__parameters"),  # the bringup's check refuses it
    ],
)
def test_bad_files_are_refused_untouched(tmp_path: Path, text: str, message: str) -> None:
    params = tmp_path / "bad.yaml"
    params.write_text(text)
    with pytest.raises(ConfigError, match=message):
        update_parameters(params, "gyro", VALUES)
    assert params.read_text() == text
    assert not (tmp_path / "bad.yaml.tmp").exists()


def test_cli_refuses_an_unparseable_file_in_one_line(tmp_path: Path) -> None:
    np.save(tmp_path / "r.npy", np.random.default_rng(1).standard_normal(2000) * 1e-4)
    params = tmp_path / "dup.yaml"
    params.write_text("orchestrator:\n  ros__parameters:\n    gyro:\n      a: 1\n      a: 2\n")
    proc = subprocess.run(
        [sys.executable, "-m", "nfs_ros.cli.main", "allan", str(tmp_path / "r.npy"),
         "--rate", "100", "--write-params", str(params)],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "duplicate key" in lines[0] and f"{params}:5" in lines[0]


def test_floats_read_as_floats_in_yaml_1_1() -> None:
    for value in (1e-5, 3.0, 0.0, 1.5e7, 0.0123456, 2e-12):
        text = format_value(value)
        assert isinstance(yaml.safe_load(f"a: {text}")["a"], float), text
        assert float(text) == pytest.approx(value, rel=1e-5)
