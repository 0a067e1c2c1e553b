"""The whole simulated system in this process, for faults only a simulated device can make.

A port vanishing or a stage stalling happens inside the simulator, so the nodes run here (as
`./nfs bringup --sim` runs them) while clients stay separate processes.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from nfs_ros.bench.processes import FAST_SIM, wait_until


class InProcessSystem:
    """Drivers, turntable, orchestrator and the simulated rig on a private domain."""

    def __init__(
        self,
        domain_id: int,
        workdir: Path,
        extra: dict[str, dict[str, Any]] | None = None,
    ) -> None:
        """Nodes and rig with FAST_SIM's parameters, updated per node from ``extra``."""
        import rclpy
        from rclpy.context import Context

        from nfs_ros.nodes.system import NorthFinderSystem, SystemOptions

        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        overrides = {key: dict(values) for key, values in FAST_SIM.items()}
        overrides["sim"] = overrides.pop("/**")
        overrides["orchestrator"]["bag_dir"] = str(workdir / "bags")
        for key, values in (extra or {}).items():
            overrides.setdefault(key, {}).update(values)
        self.system: Any = NorthFinderSystem(
            SystemOptions(sim=True, overrides=overrides), context=self.context
        )

    def __enter__(self) -> InProcessSystem:
        self.system.start()
        streams = self.system.orchestrator.streams.all_stats
        wait_until(
            lambda: all(not math.isinf(s.silent_for(time.monotonic())) for s in streams.values()),
            30.0,
        )
        return self

    def __exit__(self, *exc: object) -> None:
        import rclpy

        self.system.stop()
        rclpy.try_shutdown(context=self.context)

    # the faults, and their repair
    def gyro_vanish(self) -> None:
        self.system.rig.gyro.vanish()

    def gyro_restore(self) -> None:
        self.system.rig.gyro.restore()

    def tilt_vanish(self) -> None:
        self.system.rig.inclinometer.vanish()

    def tilt_restore(self) -> None:
        self.system.rig.inclinometer.restore()

    def table_vanish(self) -> None:
        self.system.rig.turntable.vanish()

    def table_restore(self) -> None:
        self.system.rig.turntable.restore()

    def stall(self) -> None:
        self.system.rig.world.set_stalled(True)

    def unstall(self) -> None:
        self.system.rig.world.set_stalled(False)

    def spinning(self) -> bool:
        """The executor thread still runs (a callback's exception would have ended it)."""
        thread = self.system._thread
        return thread is not None and thread.is_alive()
