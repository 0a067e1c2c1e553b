"""The orchestrator node: parameters, the find_north service and action, and wiring.

A fix is run by nfs_ros/orchestration/sequence.py (made of steps.py) over ports this node provides:
the turntable behind `turntable/rotate`, the device streams on an intake thread
(orchestration/streams.py), the publishers (orchestration/outputs.py), the bag
(orchestration/recording.py) and the diagnostics (orchestration/diagnostics.py). One run at a time;
a second request is refused.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from nfs_interfaces.action import FindNorth as FindNorthAction
from nfs_interfaces.msg import NorthFix
from nfs_interfaces.srv import FindNorth
from rcl_interfaces.msg import (
    SetParametersResult,
)
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter

from nfs_ros.core.config import ORCHESTRATOR_PARAMS, OrchestratorConfig
from nfs_ros.errors import ConfigError, FixAbortedError
from nfs_ros.nodes.lifecycle import ManagedNode, run_managed_node
from nfs_ros.orchestration.diagnostics import north_finder_status
from nfs_ros.orchestration.guards import check_streams, never_received
from nfs_ros.orchestration.outputs import FixOutputs
from nfs_ros.orchestration.ports import Feedback, Phase
from nfs_ros.orchestration.recording import close_recorder, open_recorder, prepare_recording
from nfs_ros.orchestration.requests import validate_request
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.sequence import FixSequence, never
from nfs_ros.orchestration.streams import StreamInputs
from nfs_ros.orchestration.turntable import RotateClient, Ticker
from nfs_ros.orchestration.vehicle import VehicleFix
from nfs_ros.params.specs import BUILTIN_PARAMS, NODE_PARAMS

DIAGNOSTICS_PERIOD = 1.0  # s
BUSY = "busy: a fix is already in progress"


@dataclass
class _Endpoints:
    """What configure builds and cleanup destroys."""

    streams: StreamInputs
    outputs: FixOutputs
    turntable: RotateClient
    sequence: FixSequence
    diagnostics_pub: Any
    service: Any
    action: ActionServer
    timers: list[Any]


class Orchestrator(ManagedNode):
    """North-finder orchestrator, a managed node (see the module docstring).

    Configure subscribes to the streams and offers `find_north` (service and action); requests
    are served while active and refused otherwise; deactivate cancels a fix in progress;
    cleanup and shutdown close everything configure opened (a bag still open included).
    """

    def __init__(self, node_name: str = "orchestrator", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_specs(NODE_PARAMS["orchestrator"][: -len(BUILTIN_PARAMS)])
        self.config = self._read_config()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._busy = False
        self._claim_lock = threading.Lock()
        self._active = False
        self._deactivated = False  # a fix in progress ends at its next look ("deactivated")
        self._endpoints: _Endpoints | None = None
        self._started = time.monotonic()  # configure restarts it: the streams start anew

    @property
    def streams(self) -> StreamInputs:
        """The stream inputs (between configure and cleanup)."""
        return self._configured().streams

    @property
    def outputs(self) -> FixOutputs:
        """The publishers (between configure and cleanup)."""
        return self._configured().outputs

    def _configured(self) -> _Endpoints:
        if self._endpoints is None:
            raise RuntimeError(f"{self.get_fully_qualified_name()} is not configured")
        return self._endpoints

    # -- lifecycle -------------------------------------------------------------------------------

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.config = self._read_config()
        except ConfigError as exc:
            self.get_logger().error(f"configure failed: {exc}")
            return TransitionCallbackReturn.FAILURE
        group = ReentrantCallbackGroup()
        ticker = Ticker(self, group)
        streams = StreamInputs(self, ticker.tick, navsat_topic=self.config.navsat_topic)
        outputs = FixOutputs(self, group)
        outputs.report(Phase.WAITING)  # until every required stream was seen
        self._started = time.monotonic()
        turntable = RotateClient(self, group, ticker, streams.latest_joint_angle)
        self._endpoints = _Endpoints(
            streams=streams,
            outputs=outputs,
            turntable=turntable,
            sequence=FixSequence(turntable, streams, outputs, self.get_logger()),
            diagnostics_pub=self.create_publisher(DiagnosticArray, "/diagnostics", 10),
            service=self.create_service(
                FindNorth, "find_north", self._on_find_north, callback_group=group
            ),
            action=ActionServer(
                self,
                FindNorthAction,
                "find_north",
                execute_callback=self._execute_action,
                goal_callback=self._on_goal,
                cancel_callback=lambda _goal: CancelResponse.ACCEPT,
                callback_group=group,
            ),
            timers=[
                ticker.timer,
                outputs.timer,
                self.create_timer(
                    DIAGNOSTICS_PERIOD, self._publish_diagnostics, callback_group=group
                ),
            ],
        )
        streams.start()
        prepare_recording(self.config, f"{self.get_name()}-bag-prepare")
        self.get_logger().info(
            f"configured: scheme {self.config.scheme}, dwell {self.config.dwell_time} s, "
            f"recording {'on' if self.config.record else 'off'}"
        )
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active, self._deactivated = True, False
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        if self._busy:
            self._deactivated = True
            self.get_logger().warning("deactivated mid-fix: the fix ends at once")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._busy:
            self.get_logger().error("cleanup refused: a fix is still ending")
            return TransitionCallbackReturn.FAILURE
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        """Stop the intake, close a fix's bag still open (shutdown mid-fix), destroy endpoints."""
        self._active = False
        parts, self._endpoints = self._endpoints, None
        if parts is None:
            return
        parts.streams.stop()
        run, parts.streams.run = parts.streams.run, None
        if run is not None and run.recorder is not None:
            self.get_logger().warning(f"shut down mid-fix: closing {run.recorder.path}")
            close_recorder(self, run)
        parts.streams.destroy()
        parts.action.destroy()
        parts.turntable.destroy()
        self.destroy_service(parts.service)
        for timer in parts.timers:
            self.destroy_timer(timer)
        parts.outputs.destroy()
        self.destroy_publisher(parts.diagnostics_pub)

    def end_fix(self, timeout: float) -> bool:
        """Before the executor stops: a fix in flight ends as a cancel does (bag closed, table
        home, the client answered) while callbacks still run, ``timeout`` s at most; True when
        no fix remains. Else its coroutine would resume into destroyed handles."""
        if not self._busy:
            return True
        self._deactivated = True
        self.get_logger().warning("shutting down mid-fix: the fix ends at once")
        deadline = time.monotonic() + timeout
        while self._busy and time.monotonic() < deadline:
            time.sleep(0.05)
        return not self._busy

    def destroy_node(self) -> None:
        """Close what configure opened, then destroy the node."""
        self._teardown()
        super().destroy_node()

    # -- parameters ----------------------------------------------------------------------------

    def _read_config(self, overrides: dict[str, Any] | None = None) -> OrchestratorConfig:
        values = {spec.name: self.get_parameter(spec.name).value for spec in ORCHESTRATOR_PARAMS}
        values.update(overrides or {})
        return OrchestratorConfig.from_mapping(values)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        known = {spec.name for spec in ORCHESTRATOR_PARAMS}
        try:
            config = self._read_config({p.name: p.value for p in parameters if p.name in known})
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = config  # a run in progress keeps the configuration it started with
        return SetParametersResult(successful=True)

    # -- requests ------------------------------------------------------------------------------

    def _claim(self) -> bool:
        with self._claim_lock:  # a bringup's executor has several threads
            if self._busy:
                return False
            self._busy = True
            return True

    def _not_active(self) -> str:
        """Why a request is refused in this lifecycle state, or ''."""
        if self._active:
            return ""
        return (
            f"not active (lifecycle state {self._state_machine.current_state[1]}): "
            "activate the orchestrator first"
        )

    def _starting(self) -> bool:
        """Still on the way to active: in a transition to it, or inactive just after configure
        under autostart (activate follows at once). The service exists from configure on, so a
        robot's first request can arrive in that window."""
        state = self._state_machine.current_state[1]
        if state in ("configuring", "activating"):
            return True
        recent = time.monotonic() - self._started < self.config.startup_wait
        return state == "inactive" and recent and bool(self.get_parameter("autostart").value)

    async def _wait_active(self) -> str:
        """'' once active; a request that arrives while the node is starting waits for it
        (startup_wait at most, as for the device streams), else the reason it is refused."""
        parts = self._endpoints
        while not self._active and parts is not None and self._starting():
            self._configured().outputs.report(Phase.WAITING)
            await parts.streams.tick()
        return self._not_active()

    async def _on_find_north(
        self, request: FindNorth.Request, response: FindNorth.Response
    ) -> FindNorth.Response:
        refused = await self._wait_active()
        if refused or not self._claim():
            response.success, response.message = False, refused or BUSY
            return response
        try:
            success, message, fix, stop_reason = await self._run_fix(request)
        finally:
            self._busy = False
        response.success, response.message, response.stop_reason = success, message, stop_reason
        if fix is not None:
            response.fix = fix
        return response

    def _on_goal(self, goal: FindNorthAction.Goal) -> GoalResponse:
        refused = "" if self._starting() else self._not_active()  # starting: execute waits
        if refused:
            self.get_logger().warning(f"goal rejected: {refused}")
            return GoalResponse.REJECT
        if self._busy:
            self.get_logger().warning("goal rejected: a fix is already in progress")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    async def _execute_action(self, goal_handle: ServerGoalHandle) -> FindNorthAction.Result:
        result = FindNorthAction.Result()
        refused = await self._wait_active()
        if refused or not self._claim():
            goal_handle.abort()
            result.success, result.message = False, refused or BUSY
            return result
        goal = goal_handle.request

        def feedback(
            phase: str, index: int, count: int, progress: float, sigma_deg: float = math.nan, /
        ) -> None:
            goal_handle.publish_feedback(
                FindNorthAction.Feedback(
                    phase=phase, position_index=index, position_count=count, progress=progress,
                    predicted_sigma_deg=sigma_deg,
                )
            )  # fmt: skip

        try:
            success, message, fix, stop_reason = await self._run_fix(
                goal,
                feedback=feedback,
                cancelled=lambda: goal_handle.is_cancel_requested or self._deactivated,
            )
        finally:
            self._busy = False
        result.success, result.message, result.stop_reason = success, message, stop_reason
        if fix is not None:
            result.fix = fix
        if goal_handle.is_cancel_requested and not success:
            goal_handle.canceled()
        elif success:
            goal_handle.succeed()
        else:
            goal_handle.abort()
        return result

    async def _run_fix(
        self,
        asked: FindNorth.Request | FindNorthAction.Goal,
        *,
        feedback: Feedback | None = None,
        cancelled: Callable[[], bool] = never,
    ) -> tuple[bool, str, NorthFix | None, str]:
        """Validate, check the streams, open the bag, run the sequence; (success, message, fix,
        what ended the measuring)."""
        use_latitude = bool(asked.use_latitude)
        config = self.config
        parts = self._configured()
        streams, outputs = parts.streams, parts.outputs
        try:
            needs_navsat = not (use_latitude or config.latitude is not None)
            if not config.passive:  # a bringup's first request: the streams are starting
                await parts.sequence.wait_ready(
                    config,
                    needs_navsat=needs_navsat,
                    started=self._started,
                    feedback=feedback,
                    cancelled=cancelled,
                )
            request = validate_request(
                asked.scheme, asked.dwell_time, use_latitude, asked.latitude, config,
                streams.navsat_latitude(), asked.target_sigma_deg, asked.max_time,
            )  # fmt: skip
            if not config.passive:
                check_streams(streams, config)
        except (ConfigError, FixAbortedError) as exc:
            parts.sequence.fail(str(exc))
            return False, str(exc), None, ""
        recorder = open_recorder(self, streams, outputs.heading_topic, config, request)
        run = FixRun(config, request, recorder)
        streams.run = run
        published: list[NorthFix] = []

        def publish(vehicle: VehicleFix) -> None:
            published.append(outputs.publish_fix(vehicle, run))

        def finish() -> None:
            streams.run = None
            close_recorder(self, run)

        outcome = await parts.sequence.run(
            run,
            publish=publish,
            finish=finish,
            feedback=feedback,
            cancelled=lambda: cancelled() or self._deactivated,
        )
        message = outcome.message
        if recorder is not None:
            message += f"; bag {recorder.path}"
        fix = published[0] if outcome.success else None
        return outcome.success, message, fix, outcome.stop_reason

    # -- diagnostics ------------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        parts = self._endpoints
        if parts is None:
            return
        outputs = parts.outputs
        missing = never_received(parts.streams, self.config)
        if not self._busy and outputs.phase in (Phase.IDLE, Phase.WAITING):
            # idle means ready: every required stream seen (status says so, not only logs)
            outputs.report(Phase.WAITING if missing else Phase.IDLE)
        array = DiagnosticArray()
        array.status = [
            north_finder_status(
                f"{self.get_fully_qualified_name()}: north finder",
                outputs.phase,
                outputs.status.last_failure,
                outputs.fixes_done,
                outputs.fixes_failed,
                parts.streams.all_stats,
                outputs.last_fix,
                missing,
            )
        ]
        array.header.stamp = self.get_clock().now().to_msg()
        parts.diagnostics_pub.publish(array)


def main(args: list[str] | None = None) -> int:
    """`ros2 run nfs_ros orchestrator`: init, build, autostart, spin, clean up (Jazzy style)."""
    # Every callback is short or a coroutine (the sequence awaits), so one thread serves them;
    # the 1 kHz streams have their own intake thread.
    return run_managed_node(Orchestrator, SingleThreadedExecutor, args, name="orchestrator")


if __name__ == "__main__":
    raise SystemExit(main())
