"""Where the package's data files are: config/ and launch/ in its install share.

Installed (colcon, apt), they live in ``share/nfs_ros``, found through the ament index, as
``ros2 launch`` finds them; in a source checkout without an install they are next to the code.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

PACKAGE = "nfs_ros"
SOURCE_ROOT = Path(__file__).resolve().parent.parent


@cache
def share_dir() -> Path:
    """The package's share directory: the installed one, else the source tree."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:  # no ROS environment at all: pure-Python use of a checkout
        return SOURCE_ROOT
    try:
        share = Path(get_package_share_directory(PACKAGE))
    except (PackageNotFoundError, OSError):  # not installed, or no AMENT_PREFIX_PATH at all
        return SOURCE_ROOT
    return share if (share / "config").is_dir() else SOURCE_ROOT


def config_dir() -> Path:
    """The package's parameter files, one per node (``<node>.yaml``), and sim.yaml."""
    return share_dir() / "config"


def launch_dir() -> Path:
    """The package's launch files."""
    return share_dir() / "launch"
