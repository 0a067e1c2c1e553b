"""The launch file (for full ROS installs; launch is not installable here) names only
executables and files that exist."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "launch" / "bringup.launch.py"


def launch_nodes() -> tuple[str, ...]:
    tree = ast.parse(LAUNCH.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "NODES" for t in node.targets
        ):
            value = ast.literal_eval(node.value)
            assert isinstance(value, tuple)
            return value
    raise AssertionError("NODES not found in the launch file")


def test_every_launched_executable_is_an_entry_point() -> None:
    setup = (ROOT / "setup.py").read_text()
    scripts = set(re.findall(r'f?"(\w+) = \{PACKAGE\}\.nodes\.\w+:main"', setup))
    nodes = launch_nodes()
    assert set(nodes) == {"gyro_driver", "inclinometer_driver", "turntable", "orchestrator"}
    assert set(nodes) <= scripts
    for name in nodes:
        module = re.search(rf'"{name} = {{PACKAGE}}\.nodes\.(\w+):main"', setup)
        assert module is not None
        source = (ROOT / "nfs_ros" / "nodes" / f"{module.group(1)}.py").read_text()
        assert "def main(" in source


def test_every_parameter_file_exists_and_names_its_node() -> None:
    for name in launch_nodes():
        path = ROOT / "config" / f"{name}.yaml"
        assert path.exists(), path
        document = yaml.safe_load(path.read_text())
        assert name in document or "/**" in document, f"{path} has no '{name}' section"
        section = document.get(name) or document["/**"]
        assert "ros__parameters" in section


def test_launch_file_is_valid_python() -> None:
    compile(LAUNCH.read_text(), str(LAUNCH), "exec")
