"""Parameter files checked before use: one line per problem, coercion where ROS users expect
it, warnings with the closest known key, duplicates refused; the same from bringup and replay;
and the spec tables agree with what the running nodes declare."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
import yaml

from nfs_ros.params.files import ParamFileError, check_files, checked_argv, node_fqn
from nfs_ros.params.specs import NODE_PARAMS

if TYPE_CHECKING:
    from rclpy.context import Context

ROOT = Path(__file__).resolve().parents[2]
NODES = {node_fqn("nfs", name): specs for name, specs in NODE_PARAMS.items()}


def orchestrator_file(tmp_path: Path, body: str, key: str = "/**/orchestrator") -> Path:
    path = tmp_path / "p.yaml"
    path.write_text(f"{key}:\n  ros__parameters:\n" + body)
    return path


def test_shipped_files_are_clean() -> None:
    files = sorted((ROOT / "config").glob("*.yaml"))
    checked = check_files(files, NODES, accept_prefixes=("sim.",))
    assert checked.warnings == [] and checked.paths == files  # nothing coerced either
    for name in ("gyro_driver", "inclinometer_driver", "turntable", "orchestrator"):
        assert checked.values[node_fqn("nfs", name)], name  # each node gets its file


def test_int_for_double_is_handed_to_rcl_as_a_double(tmp_path: Path) -> None:
    path = orchestrator_file(
        tmp_path, "    dwell_time: 10\n    gyro:\n      arw_deg_per_sqrt_h: 0\n"
    )
    checked = check_files([path], NODES)
    (normalized,) = checked.paths
    assert normalized != path and path.read_text().count("10\n") == 1  # the user's file untouched
    params = yaml.safe_load(normalized.read_text())["/**/orchestrator"]["ros__parameters"]
    assert params["dwell_time"] == 10.0 and isinstance(params["dwell_time"], float)
    assert isinstance(params["gyro"]["arw_deg_per_sqrt_h"], float)
    assert checked.values["/nfs/orchestrator"]["dwell_time"] == 10.0


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ('    dwell_time: "10"\n', "p.yaml:3: dwell_time: '10' is not a number; expected a numb"),
        ("    record: 1\n", "p.yaml:3: record: 1 is not a boolean; expected true or false"),
        ("    record: 'yes'\n", "record: 'yes' is not a boolean"),
        ("    dwell_time: true\n", "dwell_time: True is not a number"),
        (
            "    dwell_time: 0.1\n",
            "dwell_time: 0.1 is out of range; expected a number in [0.5, 3600",
        ),
        ("    dwell_time: .nan\n", "dwell_time: nan is NaN"),
        ("    settle_time: .inf\n", "settle_time: inf is infinite"),
        (
            "    multi_position:\n      count: 6.5\n",
            "p.yaml:4: multi_position.count: 6.5 is not an",
        ),
        (
            "    scheme: eight_position\n",
            "'eight_position' is not an accepted value; expected one of",
        ),
        (
            "    dwell_time: 1.0\n    dwell_time: 2.0\n",
            "p.yaml:4: key 'dwell_time' given twice (first",
        ),
        (
            "    gyro:\n      arw_deg_per_sqrt_h: 1.0\n    gyro.arw_deg_per_sqrt_h: 2.0\n",
            "given twice",
        ),
    ],
)
def test_a_bad_value_is_one_line_naming_file_key_value_and_expectation(
    tmp_path: Path, body: str, expected: str
) -> None:
    path = orchestrator_file(tmp_path, body)
    with pytest.raises(ParamFileError) as caught:
        check_files([path], NODES)
    message = str(caught.value)
    assert expected in message and str(path) in message
    assert "\n" not in message


def test_nan_latitude_means_not_set(tmp_path: Path) -> None:
    checked = check_files([orchestrator_file(tmp_path, "    latitude_deg: .nan\n")], NODES)
    assert checked.warnings == []


def test_unknown_keys_warn_with_the_closest_and_strict_refuses(tmp_path: Path) -> None:
    path = orchestrator_file(tmp_path, "    dwel_time: 10.0\n    port: /dev/ttyUSB0\n")
    warnings = check_files([path], NODES).warnings
    assert any(
        "unknown parameter 'dwel_time'" in w and "did you mean 'dwell_time'?" in w
        for w in warnings
    )
    assert any("'port'" in w and "/nfs/gyro_driver" in w for w in warnings)  # another node's
    with pytest.raises(ParamFileError, match="did you mean 'dwell_time'"):
        check_files([path], NODES, strict=True)


def test_a_section_that_applies_to_no_node_says_which_key_would(tmp_path: Path) -> None:
    path = orchestrator_file(tmp_path, "    dwell_time: 10.0\n", key="orchestrator")
    checked = check_files([path], NODES)
    assert checked.values["/nfs/orchestrator"] == {}  # what rcl does with it, too
    (warning,) = checked.warnings
    assert "section 'orchestrator' applies to no node" in warning
    assert "write '/**/orchestrator'" in warning
    # in the root namespace the same key is the node's own
    root = check_files([path], {node_fqn("", "orchestrator"): NODE_PARAMS["orchestrator"]})
    assert root.warnings == [] and root.values["/orchestrator"] == {"dwell_time": 10.0}


def test_a_node_main_checks_the_files_of_its_ros_args(tmp_path: Path) -> None:
    path = orchestrator_file(tmp_path, "    dwell_time: 10\n", key="/robot/orchestrator")
    argv = ["orchestrator", "--ros-args", "-r", "__node:=orchestrator", "-r", "__ns:=/robot",
            "--params-file", str(path), "-p", "scheme:=adaptive"]  # fmt: skip
    out = checked_argv(argv, "orchestrator")
    assert out[:7] == argv[:7] and out[8:] == argv[8:] and out[7] != str(path)
    assert yaml.safe_load(Path(out[7]).read_text())["/robot/orchestrator"]["ros__parameters"] == {
        "dwell_time": 10.0
    }


@pytest.mark.parametrize(
    "command",
    [["bringup", "--sim"], ["replay", str(ROOT / "test/data/bags/four_position_az037_lat48")]],
)  # fmt: skip
def test_nfs_commands_end_a_bad_file_in_one_line(tmp_path: Path, command: list[str]) -> None:
    path = orchestrator_file(tmp_path, "    dwell_time: fast\n")
    result = subprocess.run(
        [sys.executable, "-m", "nfs_ros.cli.main", *command, "--params", str(path)],
        capture_output=True, text=True, timeout=120, check=False, cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 1, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"nfs {command[0]}: error: {path}:3: dwell_time: 'fast' is not a number; "
        "expected a number in [0.5, 3600]"
    ]


def test_spec_tables_match_what_the_nodes_declare(ros_context: Context) -> None:
    from rcl_interfaces.msg import ParameterType

    from nfs_ros.nodes.gyro_driver import GyroDriver
    from nfs_ros.nodes.inclinometer_driver import InclinometerDriver
    from nfs_ros.nodes.orchestrator import Orchestrator
    from nfs_ros.nodes.turntable import Turntable

    kinds = {
        bool: ParameterType.PARAMETER_BOOL,
        int: ParameterType.PARAMETER_INTEGER,
        float: ParameterType.PARAMETER_DOUBLE,
        str: ParameterType.PARAMETER_STRING,
    }
    classes = {"gyro_driver": GyroDriver, "inclinometer_driver": InclinometerDriver,
               "turntable": Turntable, "orchestrator": Orchestrator}  # fmt: skip
    for name, cls in classes.items():
        node = cls(context=ros_context, start_parameter_services=False)
        try:
            declared = {d.name: d for d in node.describe_parameters(list(node._parameters))}
            specs = {spec.name: spec for spec in NODE_PARAMS[name]}
            assert set(declared) == set(specs), name
            for spec in specs.values():
                d = declared[spec.name]
                assert d.type == kinds[type(spec.default)], (name, spec.name)
                assert d.read_only == spec.read_only, (name, spec.name)
                ranges = [*d.floating_point_range, *d.integer_range]
                if ranges:
                    assert (ranges[0].from_value, ranges[0].to_value) == (spec.low, spec.high), (
                        name,
                        spec.name,
                    )
        finally:
            node.destroy_node()


def test_replay_reads_the_orchestrators_file_as_the_node_would(tmp_path: Path) -> None:
    """An int boresight (coerced) in a /**/orchestrator file turns replay's heading by it; the
    same values under a bare 'orchestrator:' key are ignored with a warning, as rcl ignores
    them for /nfs/orchestrator."""
    import json
    import math

    bag = ROOT / "test" / "data" / "bags" / "four_position_az037_lat48"

    def replay(key: str | None) -> tuple[float, str]:
        command = [sys.executable, "-m", "nfs_ros.cli.main", "replay", str(bag), "--json"]
        if key is not None:
            path = tmp_path / f"{len(key)}.yaml"
            path.write_text(f"{key}:\n  ros__parameters:\n    boresight_offset_deg: 90\n")
            command += ["--params", str(path)]
        result = subprocess.run(command, capture_output=True, text=True, timeout=120, check=True)
        return float(json.loads(result.stdout)["azimuth_deg"]), result.stderr

    base, _ = replay(None)
    turned, quiet = replay("/**/orchestrator")
    # 90 deg about the tilted base normal: 90 deg in heading to second order in the tilt
    assert math.isclose((turned - base) % 360.0, 90.0, abs_tol=0.01) and "warning" not in quiet
    same, warned = replay("orchestrator")
    assert same == base and "write '/**/orchestrator'" in warned


def test_unreadable_or_malformed_files_are_one_line(tmp_path: Path) -> None:
    cases = {
        "missing.yaml": (None, "cannot read"),
        "broken.yaml": (
            "/**/orchestrator:\n  ros__parameters:\n    gyro: {a: 1\n",
            "not valid YAML",
        ),
        "flat.yaml": ("dwell_time: 10.0\n", "must hold exactly 'ros__parameters:'"),
        "list.yaml": ("- 1\n- 2\n", "no top-level mapping"),
    }
    for name, (text, expected) in cases.items():
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        with pytest.raises(ParamFileError) as caught:
            check_files([path], NODES)
        assert expected in str(caught.value) and "\n" not in str(caught.value), name
