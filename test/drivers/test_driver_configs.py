"""Every key of the drivers' YAML files is a parameter the node declares, and vice versa."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

pytest.importorskip("nfs_interfaces")

from nfs_ros.nodes.gyro_driver import GyroDriver
from nfs_ros.nodes.inclinometer_driver import InclinometerDriver
from nfs_ros.nodes.turntable import Turntable
from nfs_ros.sim.world import SimParams

CONFIG = Path(__file__).resolve().parents[2] / "config"


@pytest.mark.parametrize(
    ("name", "cls"),
    [
        ("gyro_driver", GyroDriver),
        ("inclinometer_driver", InclinometerDriver),
        ("turntable", Turntable),
    ],
)
def test_yaml_keys_match_declared_parameters(ros_context: Any, name: str, cls: Any) -> None:
    document = yaml.safe_load((CONFIG / f"{name}.yaml").read_text())
    params = document[f"/**/{name}"]["ros__parameters"]
    node = cls(context=ros_context)
    try:
        builtin = {"use_sim_time", "start_type_description_service"}
        declared = {n for n in node._parameters if n not in builtin}
        assert set(params) == declared
        for key, value in params.items():
            assert type(node.get_parameter(key).value) is type(value), key
            assert node.describe_parameter(key).description
    finally:
        node.destroy_node()


def test_sim_yaml_is_complete_and_loads() -> None:
    doc = yaml.safe_load((CONFIG / "sim.yaml").read_text())
    params = SimParams.from_yaml(CONFIG / "sim.yaml")
    assert repr(params) == repr(SimParams())  # the file documents the defaults (nan != nan)

    def flat(tree: dict[str, Any], prefix: str = "") -> set[str]:
        out: set[str] = set()
        for k, v in tree.items():
            out |= flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k}
        return out

    assert flat(doc["/**"]["ros__parameters"]) == set(SimParams.parameter_names())
