"""The vehicle azimuth with a boresight on a tilted base, against scipy's Rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rigid_body import rigid_dwells
from scipy.spatial.transform import Rotation

from nfs_ros.core.estimators import solve
from nfs_ros.core.geometry import vehicle_azimuth
from nfs_ros.core.schemes import plan
from nfs_ros.core.types import ErrorModel, vehicle_azimuths
from nfs_ros.sim.physics import BaseTilt, Rig

RAD = math.radians
CASES = [  # γ0, boresight, base roll, base pitch (deg)
    (30.0, 90.0, 2.0, -1.5),
    (200.0, -135.0, -2.5, 1.5),
    (350.0, 45.0, 0.0, 3.0),
    (10.0, 170.0, 3.0, 0.0),
]


def scipy_vehicle_azimuth(gamma0: float, boresight: float, roll: float, pitch: float) -> float:
    """Base from_euler('ZYX', [π/2 − γ0, p, r]); the vehicle is the base turned by the
    boresight about its own z (clockwise seen from above); azimuth = π/2 − its ZYX yaw."""
    base = Rotation.from_euler("ZYX", [math.pi / 2 - gamma0, pitch, roll])
    vehicle = base * Rotation.from_euler("z", -boresight)
    return float((math.pi / 2 - vehicle.as_euler("ZYX")[0]) % (2 * math.pi))


@pytest.mark.parametrize(("gamma", "boresight", "roll", "pitch"), CASES)
def test_vehicle_azimuth_is_the_turned_axis_yaw(
    gamma: float, boresight: float, roll: float, pitch: float
) -> None:
    args = (RAD(gamma), RAD(boresight), RAD(roll), RAD(pitch))
    truth = scipy_vehicle_azimuth(*args)
    assert float(vehicle_azimuth(*args)) == pytest.approx(truth, abs=1e-12)
    # the simulator's own rotations give the same truth
    rig = Rig(args[0], 0.7, BaseTilt(args[2], args[3]))
    assert float(rig.vehicle_azimuth(args[1])) == pytest.approx(truth, abs=1e-12)
    # and the tilt matters: an azimuth difference would be off by this much
    offset = math.remainder(args[0] + args[1] - truth, 2 * math.pi)
    assert abs(math.degrees(offset)) > 0.01


def test_fix_vehicle_azimuth_uses_the_estimated_base_normal() -> None:
    """A fix on a tilted base (rigid-body dwells): vehicle_azimuths turns its azimuth about the
    base normal it estimated, exactly as scipy turns the true base."""
    gamma, roll, pitch, boresight = RAD(130.0), RAD(2.5), RAD(-2.0), RAD(100.0)
    angles = [p.angle for p in plan("four_position", 60.0)]
    dwells = rigid_dwells(gamma, RAD(45.0), angles, base_roll=roll, base_pitch=pitch)
    errors = ErrorModel.from_params(0.01, 0.01, 0.0, 100.0, 0.003, 0.003)
    fix = solve("four_position", dwells, latitude=RAD(45.0), errors=errors)
    azimuth, alternative = vehicle_azimuths(fix, boresight)
    truth = scipy_vehicle_azimuth(gamma, boresight, roll, pitch)
    assert abs(math.remainder(azimuth - truth, 2 * math.pi)) < RAD(1e-6)
    assert np.isnan(alternative)
    assert vehicle_azimuths(fix, 0.0)[0] == pytest.approx(fix.azimuth, abs=1e-12)
