"""One table of declared parameters per node, what a parameter file is checked against.

Every node declares exactly its table (``nodes/lifecycle.py``: name, default, description, range,
choices): the orchestrator ``ORCHESTRATOR_PARAMS`` (core/config.py) and ``autostart``, the drivers
the tables below. The parameter-file check reads the same tables, and test/packaging compares them
with what the running nodes report (``ros2 param describe``).
"""

from __future__ import annotations

from nfs_ros.core.config import ORCHESTRATOR_PARAMS, ParamSpec
from nfs_ros.protocols.kvh import DATA_RATES_HZ

# every rclpy node declares these itself
BUILTIN_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("use_sim_time", False, "use /clock instead of the system clock"),
    ParamSpec(
        "start_type_description_service", True, "offer ~/get_type_description", read_only=True
    ),
)


AUTOSTART = ParamSpec(
    "autostart", True, "configure and activate at start-up (no lifecycle manager)", read_only=True
)


def _serial(
    baud: int, protocol: str, frame_id: str, batch_interval: float
) -> tuple[ParamSpec, ...]:
    """The parameters every serial driver declares (nodes/serial_driver.py)."""
    return (
        ParamSpec(
            "port", "", "serial device path or pyserial URL (socket://, loop://)", read_only=True
        ),
        ParamSpec("baud", baud, "line rate, baud", 50, 4_000_000, read_only=True),
        ParamSpec("protocol", protocol, "device protocol", read_only=True),
        ParamSpec("frame_id", frame_id, "frame_id of the published messages", read_only=True),
        AUTOSTART,
        ParamSpec("reconnect_max", 2.0, "s, longest wait between reopen attempts", 0.01, 60.0),
        ParamSpec(
            "port_wait_timeout",
            30.0,
            "s that configure waits for a missing port (udev at boot), retrying with backoff "
            "up to reconnect_max; 0: fail at once",
            0.0,
            600.0,
        ),
        ParamSpec("read_timeout", 0.05, "s, longest blocking read", 0.001, 5.0),
        ParamSpec(
            "batch_interval",
            batch_interval,
            "s, least time between reads: fewer, larger chunks (less CPU, that much latency)",
            0.0,
            0.05,
        ),
    )


GYRO_DRIVER_PARAMS: tuple[ParamSpec, ...] = (
    # 5 frames per read at 1 kHz: about half the CPU of one read per frame
    *_serial(921600, "kvh_dsp1760", "nfs_gyro", 0.005),
    ParamSpec("data_rate_hz", 1000, "frames per second (=dr)", 1, 1000, choices=DATA_RATES_HZ),
    ParamSpec(
        "rotation_format",
        "RATE",
        "gyro field holds RATE or incremental angle DELTA",
        choices=("RATE", "DELTA"),
    ),
    ParamSpec("rotation_units", "RAD", "gyro field unit", choices=("RAD", "DEG")),
    ParamSpec("axis", 2, "gyro field of the sensitive axis (DSP-1760: 2)", 0, 2),
    ParamSpec("scale_factor", 1.0, "nominal scale factor applied to the rate", 0.5, 2.0),
    ParamSpec(
        "configure_device", True, "send the =config/=dr/=rotfmt/=rotunits commands on configure"
    ),
    ParamSpec(
        "arw_deg_per_sqrt_h",
        0.012,
        "angle random walk, °/√h: gives the per-sample variance",
        0.0,
        100.0,
    ),
)

INCLINOMETER_DRIVER_PARAMS: tuple[ParamSpec, ...] = (
    *_serial(115200, "jewell_dmh", "nfs_platform", 0.0),
    ParamSpec("address", 1, "device address on the RS-422 bus", 0, 254),
    ParamSpec(
        "output_code",
        1,
        "automatic output code of command 0x0C: 1=5 Hz (2..6 = 10/20/25/50/100 Hz)",
        1,
        6,
    ),
    ParamSpec("noise_deg", 0.002, "1σ noise of one reading, degrees", 0.0, 10.0),
)

TURNTABLE_PARAMS: tuple[ParamSpec, ...] = (
    *_serial(115200, "zaber_ascii", "nfs_turntable_base", 0.0),
    ParamSpec(
        "joint_name", "nfs_turntable_joint", "name of the joint in joint_states", read_only=True
    ),
    ParamSpec("device_address", 1, "Zaber device address", 1, 99),
    ParamSpec("axis", 1, "Zaber axis number", 1, 9),
    ParamSpec("counts_per_revolution", 1_536_000, "microsteps per turn", 1, 10**9),
    ParamSpec("direction", 1, "+1: positive counts turn counter-clockwise, -1: clockwise", -1, 1),
    ParamSpec("min_angle_deg", -360.0, "lowest target accepted, degrees", -3600.0, 3600.0),
    ParamSpec("max_angle_deg", 360.0, "highest target accepted, degrees", -3600.0, 3600.0),
    ParamSpec("default_timeout", 30.0, "s, move timeout when the request gives 0", 0.1, 3600.0),
    ParamSpec(
        "stall_timeout", 1.0, "s busy without the angle changing that is a stall", 0.05, 60.0
    ),
    ParamSpec("position_tolerance_deg", 0.01, "arrival tolerance, degrees", 0.0, 10.0),
    ParamSpec("poll_rate_hz", 20.0, "position polls (and joint_states) per second", 10.0, 200.0),
    ParamSpec(
        "moving_poll_rate_hz",
        100.0,
        "position polls (and joint_states) per second while a move is under way: where the "
        "table was last seen still and first seen stopped bound the dwells",
        10.0,
        500.0,
    ),
    ParamSpec("reply_timeout", 0.5, "s to wait for the controller's reply", 0.01, 10.0),
    ParamSpec("use_checksum", True, "append and require Zaber checksums"),
)

#: node name -> its declared parameters (the built-in ones included)
NODE_PARAMS: dict[str, tuple[ParamSpec, ...]] = {
    name: (*specs, *BUILTIN_PARAMS)
    for name, specs in (
        ("gyro_driver", GYRO_DRIVER_PARAMS),
        ("inclinometer_driver", INCLINOMETER_DRIVER_PARAMS),
        ("turntable", TURNTABLE_PARAMS),
        ("orchestrator", (*ORCHESTRATOR_PARAMS, AUTOSTART)),
    )
}
