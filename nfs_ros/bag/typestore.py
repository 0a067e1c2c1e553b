"""The rosbags typestore nfs_ros reads and writes bags with: ROS 2 Jazzy plus nfs_interfaces.

Our own message types (NorthFix, NorthFinderStatus) are registered from their ``.msg`` text, found
in the source tree's ``msg_defs/msg`` or, on an installed system, in
``<prefix>/share/nfs_interfaces/msg`` of any prefix on ``AMENT_PREFIX_PATH``.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path
from typing import TYPE_CHECKING

from nfs_ros.errors import BagError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

INTERFACES_PACKAGE = "nfs_interfaces"
NORTH_FIX_TYPE = "nfs_interfaces/msg/NorthFix"
STATUS_TYPE = "nfs_interfaces/msg/NorthFinderStatus"
IMU_TYPE = "sensor_msgs/msg/Imu"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
NAV_SAT_FIX_TYPE = "sensor_msgs/msg/NavSatFix"


def _msg_dirs() -> list[Path]:
    """Where NorthFix.msg may live: the source tree first, then installed prefixes."""
    dirs = [Path(__file__).resolve().parents[2] / "msg_defs" / "msg"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share" / INTERFACES_PACKAGE / "msg")
    return dirs


def _find_msg_dir() -> Path:
    for directory in _msg_dirs():
        if (directory / "NorthFix.msg").is_file():
            return directory
    searched = ", ".join(str(d) for d in _msg_dirs())
    raise BagError(f"cannot find the nfs_interfaces .msg files (searched {searched})")


@functools.cache
def nfs_typestore() -> Typestore:
    """The Jazzy typestore with every nfs_interfaces message registered (built once).

    Raises:
        BagError: the .msg files cannot be found.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    directory = _find_msg_dir()
    types = {}
    for msg_file in sorted(directory.glob("*.msg")):
        name = f"{INTERFACES_PACKAGE}/msg/{msg_file.stem}"
        types.update(get_types_from_msg(msg_file.read_text(encoding="utf-8"), name))
    store.register(types)
    return store
