"""What colcon installed: every console script, and config/launch found in the install share."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from ament_index_python.packages import get_package_prefix

ROOT = Path(__file__).resolve().parents[2]
PROBE = "from nfs_ros.resources import config_dir as c, launch_dir as l; print(c()); print(l())"


def test_every_entry_point_is_installed_and_answers_help() -> None:
    prefix = Path(get_package_prefix("nfs_ros"))
    scripts = re.findall(r'f"(\w+) = \{PACKAGE\}\.', (ROOT / "setup.py").read_text())
    assert {"replay", "allan", "find_north", "play", "bringup", "orchestrator"} <= set(scripts)
    for name in scripts:
        assert (prefix / "lib" / "nfs_ros" / name).is_file(), name
    tools = ("replay", "allan", "find_north", "play", "bringup")
    running = {  # side by side: each is a whole ROS-environment interpreter start
        tool: subprocess.Popen(
            [sys.executable, str(prefix / "lib" / "nfs_ros" / tool), "--help"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for tool in tools
    }
    for tool, process in running.items():
        out, err = process.communicate(timeout=60)
        assert process.returncode == 0, (tool, err)
        assert f"usage: nfs {tool.replace('_', '-')}" in out, tool


def test_config_and_launch_come_from_the_install_share() -> None:
    share = Path(get_package_prefix("nfs_ros")) / "share" / "nfs_ros"
    env = dict(os.environ)
    result = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        env=env,
        cwd="/",
        timeout=60,
        check=True,
    )
    config, launch = (Path(line) for line in result.stdout.split())
    assert config == share / "config" and launch == share / "launch"
    for name in ("gyro_driver", "inclinometer_driver", "turntable", "orchestrator", "sim"):
        assert (config / f"{name}.yaml").is_file(), name
    assert (launch / "bringup.launch.py").is_file()
    # no ament index (pure-Python use of a checkout): the source tree
    bare = {**env, "AMENT_PREFIX_PATH": ""}
    result = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        env=bare,
        cwd="/",
        timeout=60,
        check=True,
    )
    assert Path(result.stdout.split()[0]) == ROOT / "config"
