"""Regenerate the small committed bags of test/data/bags (deterministic from their seeds).

Run: ./nfs exec python test/data/make_bags.py   (rewrites every bag listed in BAGS)

Each bag is a simulated fix (nfs_ros.bag.synthetic): a low gyro rate and short dwells keep them
to tens of kB (zstd chunks); the truth is in ``truth.json`` next to them for the tests.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import replace
from pathlib import Path

from nfs_ros.bag.synthetic import SyntheticFix, tactical_gyro, write_synthetic_bag
from nfs_ros.sim.physics import BaseTilt

HERE = Path(__file__).resolve().parent / "bags"

# name -> (spec, how it is recorded)
BAGS: dict[str, tuple[SyntheticFix, dict[str, object]]] = {
    # the orchestrator's layout: /nfs namespace, tilt, NavSatFix, recorded NorthFix
    "four_position_az037_lat48": (
        SyntheticFix(
            "four_position",
            math.radians(37.0),
            math.radians(48.0),
            dwell_time=20.0,
            gyro=tactical_gyro(10.0),
            base=BaseTilt(math.radians(0.3), math.radians(-0.2)),
            joint_hz=5.0,
            tilt_hz=2.0,
            seed=11,
        ),
        {"recorder": "nfs"},
    ),
    # southern hemisphere, heading near west, symmetric two-position
    "symmetric_two_position_az250_lat-33": (
        SyntheticFix(
            "symmetric_two_position",
            math.radians(250.0),
            math.radians(-33.0),
            dwell_time=30.0,
            gyro=tactical_gyro(10.0),
            joint_hz=5.0,
            tilt_hz=2.0,
            seed=12,
        ),
        {"recorder": "nfs"},
    ),
    # another recorder: no namespace, no NorthFix, no tilt, no QoS; latitude from NavSatFix
    "foreign_multi_position_az310_lat10": (
        SyntheticFix(
            "multi_position",
            math.radians(310.0),
            math.radians(10.0),
            dwell_time=15.0,
            gyro=tactical_gyro(10.0),
            joint_hz=5.0,
            tilt_hz=None,
            positions=6,
            frame_id="imu",
            seed=13,
        ),
        {"recorder": "rosbags", "namespace": ""},
    ),
}


def truth(spec: SyntheticFix) -> dict[str, object]:
    """What the tests compare against."""
    return {
        "scheme": spec.scheme,
        "azimuth_deg": math.degrees(spec.truth_azimuth),
        "latitude_deg": math.degrees(spec.latitude),
        "settle_time": spec.settle_time,
    }


def main() -> None:
    HERE.mkdir(parents=True, exist_ok=True)
    table: dict[str, object] = {}
    for name, (spec, how) in BAGS.items():
        path = HERE / name
        shutil.rmtree(path, ignore_errors=True)
        write_synthetic_bag(path, replace(spec), compress=True, **how)  # type: ignore[arg-type]
        table[name] = truth(spec)
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f"{name}: {size / 1024:.1f} kB")
    (HERE / "truth.json").write_text(json.dumps(table, indent=2) + "\n")


if __name__ == "__main__":
    main()
