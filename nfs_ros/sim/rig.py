"""A whole simulated rig: one SimWorld and the three devices on ptys in one directory."""

from __future__ import annotations

import tempfile
from pathlib import Path

from nfs_ros.sim.devices import SimInclinometer, SimKvhGyro, SimZaberTurntable
from nfs_ros.sim.world import SimParams, SimWorld


class SimRig:
    """The simulated gyro, inclinometer and turntable sharing one world.

    The ports appear as ``<directory>/gyro``, ``/inclinometer`` and ``/turntable``; pass them
    as the drivers' ``port`` parameters. Use as a context manager, or start() / close().
    """

    def __init__(
        self, params: SimParams | None = None, directory: str | Path | None = None
    ) -> None:
        """Create the world and the devices (not started).

        Args:
            params: truth and grades (defaults when None).
            directory: where the port symlinks go (a fresh temporary directory when None).
        """
        self.params = params or SimParams()
        self._tmp = (
            None if directory is not None else tempfile.TemporaryDirectory(prefix="nfs_sim_")
        )
        self.directory = Path(directory if directory is not None else self._tmp.name)  # type: ignore[union-attr]
        self.world = SimWorld(self.params)
        self.gyro = SimKvhGyro(self.world, str(self.directory / "gyro"))
        self.inclinometer = SimInclinometer(self.world, str(self.directory / "inclinometer"))
        self.turntable = SimZaberTurntable(self.world, str(self.directory / "turntable"))

    def ports(self) -> dict[str, str]:
        """Driver node name -> port path."""
        return {
            "gyro_driver": self.gyro.path,
            "inclinometer_driver": self.inclinometer.path,
            "turntable": self.turntable.path,
        }

    def start(self) -> None:
        """Start the three device threads."""
        for dev in (self.gyro, self.inclinometer, self.turntable):
            dev.start()

    def close(self) -> None:
        """Stop the devices and remove the ports."""
        for dev in (self.gyro, self.inclinometer, self.turntable):
            dev.close()
        if self._tmp is not None:
            self._tmp.cleanup()

    def __enter__(self) -> SimRig:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
