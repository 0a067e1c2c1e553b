"""One fix from request to answer: wait for the streams, measure (a plan, on demand, or passive),
publish, go home, report.

Runs over the ports (ports.py) and nothing else, as the steps it is made of do (steps.py); the
ways to measure are modules of their own: planned.py (a scheme's positions), on_demand.py (until
a target σ), passive.py (whatever the streams show).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.demand import describe_stop
from nfs_ros.errors import FixAbortedError, NfsError
from nfs_ros.orchestration.guards import never_received
from nfs_ros.orchestration.on_demand import measure_on_demand
from nfs_ros.orchestration.passive import observe
from nfs_ros.orchestration.planned import measure_plan
from nfs_ros.orchestration.ports import Feedback, Phase
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.steps import FixSteps, never
from nfs_ros.orchestration.vehicle import VehicleFix

WAITING_FEEDBACK_PERIOD = 1.0  # s between feedback messages while a request waits for streams
#: s after the orchestrator's start during which a request also waits for a first NavSatFix
#: (a 1 Hz GNSS topic is discovered and delivers within it); later, no NavSatFix: no latitude
NAVSAT_GRACE = 3.0


@dataclass(frozen=True)
class FixOutcome:
    """How a fix ended: the answer's success and message, and the fix when there is one."""

    success: bool
    message: str
    vehicle: VehicleFix | None = None
    stop_reason: str = ""  # what ended the measuring (core.demand.STOP_*), '' on failure


class FixSequence(FixSteps):
    """Runs one FixRun to its outcome over the turntable, streams and status ports."""

    async def run(
        self,
        run: FixRun,
        *,
        publish: Callable[[VehicleFix], None],
        finish: Callable[[], None],
        feedback: Feedback | None = None,
        cancelled: Callable[[], bool] = never,
    ) -> FixOutcome:
        """Measure and solve, ``publish`` the fix, ``finish`` (every path), go home, report.

        ``finish`` runs once the measurement is over and before the move home (the node closes
        the bag there, so the bag holds no homing move).
        """
        config, request = run.config, run.request
        vehicle: VehicleFix | None = None
        try:
            if config.passive:
                vehicle = await observe(self, run, cancelled)
            else:
                vehicle = await (measure_plan if request.demand is None else measure_on_demand)(
                    self, run, feedback, cancelled
                )
            publish(vehicle)
            message = describe(vehicle, run.request.scheme, run.request.latitude_source)
            if request.demand is not None:
                message += "; " + describe_stop(
                    run.stop_reason, request.demand, math.sqrt(vehicle.fix.variance),
                    vehicle.duration,
                )  # fmt: skip
            success = True
        except (FixAbortedError, NfsError) as exc:
            message, success, vehicle = str(exc), False, None
        finally:
            finish()
        home_error = "" if config.passive else await self.go_home(config.rotate_timeout)
        if success:
            self.status.report(Phase.DONE, progress=1.0, scheme=request.scheme)
            self.log.info(message)
            if home_error:
                message += f"; warning: {home_error}"
        else:
            if home_error:
                message += f"; and {home_error}"
            self.fail(message, scheme=request.scheme)
        return FixOutcome(success, message, vehicle, run.stop_reason if success else "")

    async def wait_ready(
        self,
        config: OrchestratorConfig,
        *,
        needs_navsat: bool,
        started: float = -math.inf,
        feedback: Feedback | None = None,
        cancelled: Callable[[], bool] = never,
    ) -> None:
        """A request that arrives while the device streams are still starting (a required
        stream never received yet) waits for them, ``startup_wait`` at most, reported as WAITING
        in status and feedback. While they start, or within NAVSAT_GRACE of ``started`` (the
        orchestrator's start, monotonic s), it also waits for the NavSatFix its latitude comes
        from. A stream that was seen and fell silent is a fault for check_streams, never waited
        for; a GNSS that never delivers is "no latitude", not a wait on every request.

        Raises:
            FixAbortedError: cancelled, or still missing after ``startup_wait``.
        """
        deadline = time.monotonic() + config.startup_wait
        last_feedback = -math.inf
        while True:
            missing = [] if config.passive else never_received(self.streams, config)
            starting = bool(missing) or time.monotonic() < started + NAVSAT_GRACE
            if needs_navsat and starting and self.streams.navsat_latitude() is None:
                missing.append("NavSatFix 'fix'")
            if not missing:
                return
            if cancelled():
                raise FixAbortedError("cancelled while waiting for the device streams")
            if time.monotonic() >= deadline:
                raise FixAbortedError(
                    f"{', '.join(missing)} never received (waited startup_wait "
                    f"{config.startup_wait:g} s)"
                )
            self.status.report(Phase.WAITING)
            now = time.monotonic()
            if feedback is not None and now - last_feedback >= WAITING_FEEDBACK_PERIOD:
                feedback(f"waiting for {', '.join(missing)}", 0, 0, 0.0)
                last_feedback = now
            await self.streams.tick()

    def fail(self, reason: str, *, scheme: str | None = None) -> None:
        """A fix failed (or was refused): log it and report it."""
        self.log.error(f"fix failed: {reason}")
        self.status.report(Phase.FAILED, failure=reason, scheme=scheme)


def describe(vehicle: VehicleFix, scheme: str, latitude_source: str) -> str:
    """The answer's message for a fix: azimuth ± 1σ, latitude source, flags."""
    fix = vehicle.fix
    message = (
        f"{scheme}: azimuth {math.degrees(vehicle.azimuth):.3f} deg "
        f"+- {math.degrees(math.sqrt(fix.variance)):.3f} (1 sigma), "
        f"latitude from {latitude_source}"
    )
    if fix.ambiguous:
        message += (
            f"; AMBIGUOUS: mirror solution {math.degrees(vehicle.azimuth_alternative):.3f} deg"
        )
    if not fix.reliable:
        message += f"; flagged unreliable: {fix.warning}"
    elif fix.warning:  # a caution on a reliable fix (e.g. disturbed spans cut out)
        message += f"; caution: {fix.warning}"
    return message
