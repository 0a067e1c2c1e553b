"""launch/bringup.launch.py, evaluated against stand-ins of launch/launch_ros (not installable
here), gives each node the command line the console-script tests start it with."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from launch_standins import launched_nodes, load_launch_description

from nfs_ros.params.files import name_matches

ROOT = Path(__file__).resolve().parents[2]
LAUNCH = ROOT / "launch" / "bringup.launch.py"
NODES = ("gyro_driver", "inclinometer_driver", "turntable", "orchestrator")


def test_lifecycle_nodes_own_files_respawn_and_namespace() -> None:
    description = load_launch_description(LAUNCH)
    nodes = launched_nodes(description)
    assert [node.executable for node in nodes] == list(NODES)
    setup = (ROOT / "setup.py").read_text()
    for node in nodes:
        assert re.search(rf'"{node.executable} = {{PACKAGE}}\.nodes\.\w+:main"', setup)
        assert node.name == node.executable and node.namespace == "/nfs"
        assert node.respawn == (node.name != "orchestrator")
        files = [
            node.argv_tail[i + 1] for i, a in enumerate(node.argv_tail) if a == "--params-file"
        ]
        own, extra = (Path(f) for f in files)
        assert own.name == f"{node.name}.yaml" and own.parent.name == "config"
        # its own file has a section rcl applies to this node and to no other
        sections = [k for k in yaml.safe_load((ROOT / "config" / own.name).read_text())]
        assert any(name_matches(key, node.fqn) for key in sections)
        others = [f"/nfs/{other}" for other in NODES if other != node.name]
        assert not any(name_matches(k, o) for k in sections for o in others), own
        assert yaml.safe_load(extra.read_text()) == {
            node.fqn: {"ros__parameters": {"autostart": True}}
        }
        assert node.argv_tail[:5] == [
            "--ros-args",
            "-r",
            f"__node:={node.name}",
            "-r",
            "__ns:=/nfs",
        ]


def test_arguments_override_namespace_files_and_autostart(tmp_path: Path) -> None:
    site = tmp_path / "site.yaml"
    site.write_text("/**/orchestrator:\n  ros__parameters:\n    dwell_time: 60.0\n")
    nodes = launched_nodes(
        load_launch_description(LAUNCH),
        namespace="robot2/nfs",
        autostart="false",
        orchestrator_params_file=str(site),
    )
    for node in nodes:
        assert node.namespace == "/robot2/nfs" and "__ns:=/robot2/nfs" in node.argv_tail
        files = [
            node.argv_tail[i + 1] for i, a in enumerate(node.argv_tail) if a == "--params-file"
        ]
        assert (files[0] == str(site)) == (node.name == "orchestrator")
        assert yaml.safe_load(Path(files[1]).read_text())[node.fqn]["ros__parameters"] == {
            "autostart": False
        }
    with pytest.raises(KeyError):
        launched_nodes(load_launch_description(LAUNCH), params_file="x")  # no such argument


def test_name_matching_is_rclpys() -> None:
    assert name_matches("/**/orchestrator", "/nfs/orchestrator")
    assert name_matches("/**/orchestrator", "/orchestrator")
    assert name_matches("/**", "/a/b/c")
    assert name_matches("/*/orchestrator", "/nfs/orchestrator")
    assert not name_matches("/*/orchestrator", "/a/nfs/orchestrator")
    assert not name_matches("orchestrator", "/nfs/orchestrator")  # '/orchestrator' only
    assert not name_matches("/**/orchestrator", "/nfs/orchestrator_intake")


def test_readme_lifecycle_manager_manages_only_lifecycle_nodes() -> None:
    """nav2_lifecycle_manager fails its whole start-up on a node without lifecycle services."""
    import re as regex

    from rclpy.lifecycle import LifecycleNode

    from nfs_ros.nodes.gyro_driver import GyroDriver
    from nfs_ros.nodes.inclinometer_driver import InclinometerDriver
    from nfs_ros.nodes.orchestrator import Orchestrator
    from nfs_ros.nodes.turntable import Turntable

    classes = {"gyro_driver": GyroDriver, "inclinometer_driver": InclinometerDriver,
               "turntable": Turntable, "orchestrator": Orchestrator}  # fmt: skip
    readme = (ROOT / "README.md").read_text()
    block = regex.search(r"```yaml\n(lifecycle_manager_nfs:.*?)```", readme, flags=regex.S)
    assert block is not None
    settings = yaml.safe_load(block.group(1))["lifecycle_manager_nfs"]["ros__parameters"]
    assert settings["bond_timeout"] == 0.0  # our nodes offer no nav2 bond
    assert settings["node_names"]
    for name in settings["node_names"]:
        assert issubclass(classes[name], LifecycleNode), name


def test_every_launch_argument_the_docs_use_is_declared() -> None:
    import re as regex

    from launch_standins import DeclareLaunchArgument

    declared = {
        entity.name
        for entity in load_launch_description(LAUNCH).entities
        if isinstance(entity, DeclareLaunchArgument)
    }
    used = set()
    for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        text = doc.read_text().replace("\\\n", " ")
        for line in regex.findall(r"ros2 launch nfs_ros bringup\.launch\.py[^\n`]*", text):
            used |= set(regex.findall(r"(\w+):=", line.split("#")[0]))
    assert used and used <= declared, used - declared
