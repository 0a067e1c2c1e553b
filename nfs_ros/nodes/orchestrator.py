"""The orchestrator node: parameters, the find_north service and action, and wiring.

A fix is run by nfs_ros/orchestration/sequence.py over ports this node provides: the turntable
behind `turntable/rotate`, the device streams on an intake thread (orchestration/streams.py), the
publishers (orchestration/outputs.py), the bag (orchestration/recording.py) and the diagnostics
(orchestration/diagnostics.py). One run at a time; a second request is refused.
"""

from __future__ import annotations

import sys
import threading
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from nfs_interfaces.action import FindNorth as FindNorthAction
from nfs_interfaces.msg import NorthFix
from nfs_interfaces.srv import FindNorth
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from nfs_ros.core.config import ORCHESTRATOR_PARAMS, OrchestratorConfig, ParamSpec
from nfs_ros.errors import ConfigError, FixAbortedError
from nfs_ros.orchestration.diagnostics import north_finder_status
from nfs_ros.orchestration.guards import check_streams
from nfs_ros.orchestration.outputs import FixOutputs
from nfs_ros.orchestration.ports import Feedback
from nfs_ros.orchestration.recording import close_recorder, open_recorder
from nfs_ros.orchestration.requests import validate_request
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.sequence import FixSequence, never
from nfs_ros.orchestration.streams import StreamInputs
from nfs_ros.orchestration.turntable import RotateClient, Ticker
from nfs_ros.orchestration.vehicle import VehicleFix
from nfs_ros.params.files import node_main_argv

DIAGNOSTICS_PERIOD = 1.0  # s
BUSY = "busy: a fix is already in progress"


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if isinstance(spec.default, bool) or spec.low is None or spec.high is None:
        return descriptor
    if isinstance(spec.default, int):
        descriptor.integer_range = [
            IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)
        ]
    elif isinstance(spec.default, float) and spec.name != "latitude_deg":  # NaN = unset
        descriptor.floating_point_range = [
            FloatingPointRange(from_value=spec.low, to_value=spec.high, step=0.0)
        ]
    return descriptor


class Orchestrator(Node):
    """North-finder orchestrator node (see the module docstring)."""

    def __init__(self, node_name: str = "orchestrator", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        for spec in ORCHESTRATOR_PARAMS:
            self.declare_parameter(spec.name, spec.default, _descriptor(spec))
        self.config = self._read_config()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._busy = False
        self._claim_lock = threading.Lock()

        control_group = ReentrantCallbackGroup()
        ticker = Ticker(self, control_group)
        self.streams = StreamInputs(self, ticker.tick, navsat_topic=self.config.navsat_topic)
        self.streams.start()
        self.outputs = FixOutputs(self, control_group)
        turntable = RotateClient(self, control_group, ticker, self.streams.latest_joint_angle)
        self.sequence = FixSequence(turntable, self.streams, self.outputs, self.get_logger())
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)

        self.create_service(
            FindNorth, "find_north", self._on_find_north, callback_group=control_group
        )
        self._action = ActionServer(
            self,
            FindNorthAction,
            "find_north",
            execute_callback=self._execute_action,
            goal_callback=self._on_goal,
            cancel_callback=lambda _goal: CancelResponse.ACCEPT,
            callback_group=control_group,
        )
        self.create_timer(
            DIAGNOSTICS_PERIOD, self._publish_diagnostics, callback_group=control_group
        )
        self.get_logger().info(
            f"ready: scheme {self.config.scheme}, dwell {self.config.dwell_time} s, "
            f"recording {'on' if self.config.record else 'off'}"
        )

    # -- parameters ----------------------------------------------------------------------------

    def _read_config(self, overrides: dict[str, Any] | None = None) -> OrchestratorConfig:
        values = {spec.name: self.get_parameter(spec.name).value for spec in ORCHESTRATOR_PARAMS}
        values.update(overrides or {})
        return OrchestratorConfig.from_mapping(values)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            config = self._read_config({p.name: p.value for p in parameters})
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = config  # a run in progress keeps the configuration it started with
        return SetParametersResult(successful=True)

    def destroy_node(self) -> None:
        """Stop the intake thread, close a fix's bag still open (shutdown mid-fix), destroy."""
        self.streams.stop()
        run, self.streams.run = self.streams.run, None
        if run is not None and run.recorder is not None:
            self.get_logger().warning(f"shut down mid-fix: closing {run.recorder.path}")
            close_recorder(self, run)
        self.streams.destroy()
        super().destroy_node()

    # -- requests ------------------------------------------------------------------------------

    def _claim(self) -> bool:
        with self._claim_lock:  # a bringup's executor has several threads
            if self._busy:
                return False
            self._busy = True
            return True

    async def _on_find_north(
        self, request: FindNorth.Request, response: FindNorth.Response
    ) -> FindNorth.Response:
        if not self._claim():
            response.success, response.message = False, BUSY
            return response
        try:
            success, message, fix = await self._run_fix(
                request.scheme, request.dwell_time, request.use_latitude, request.latitude
            )
        finally:
            self._busy = False
        response.success, response.message = success, message
        if fix is not None:
            response.fix = fix
        return response

    def _on_goal(self, goal: FindNorthAction.Goal) -> GoalResponse:
        if self._busy:
            self.get_logger().warning("goal rejected: a fix is already in progress")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    async def _execute_action(self, goal_handle: ServerGoalHandle) -> FindNorthAction.Result:
        result = FindNorthAction.Result()
        if not self._claim():
            goal_handle.abort()
            result.success, result.message = False, BUSY
            return result
        goal = goal_handle.request

        def feedback(phase: str, index: int, count: int, progress: float) -> None:
            goal_handle.publish_feedback(
                FindNorthAction.Feedback(
                    phase=phase, position_index=index, position_count=count, progress=progress
                )
            )

        try:
            success, message, fix = await self._run_fix(
                goal.scheme,
                goal.dwell_time,
                goal.use_latitude,
                goal.latitude,
                feedback=feedback,
                cancelled=lambda: goal_handle.is_cancel_requested,
            )
        finally:
            self._busy = False
        result.success, result.message = success, message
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
        scheme: str,
        dwell_time: float,
        use_latitude: bool,
        latitude: float,
        *,
        feedback: Feedback | None = None,
        cancelled: Any = never,
    ) -> tuple[bool, str, NorthFix | None]:
        """Validate, check the streams, open the bag, run the sequence; (success, message, fix)."""
        config = self.config
        try:
            request = validate_request(
                scheme, dwell_time, use_latitude, latitude, config,
                self.streams.navsat_latitude(),
            )  # fmt: skip
            if not config.passive:
                check_streams(self.streams, config)
        except (ConfigError, FixAbortedError) as exc:
            self.sequence.fail(str(exc))
            return False, str(exc), None
        recorder = open_recorder(self, self.streams, self.outputs.heading_topic, config, request)
        run = FixRun(config, request, recorder)
        self.streams.run = run
        published: list[NorthFix] = []

        def publish(vehicle: VehicleFix) -> None:
            published.append(self.outputs.publish_fix(vehicle, run))

        def finish() -> None:
            self.streams.run = None
            close_recorder(self, run)

        outcome = await self.sequence.run(
            run, publish=publish, finish=finish, feedback=feedback, cancelled=cancelled
        )
        message = outcome.message
        if recorder is not None:
            message += f"; bag {recorder.path}"
        return outcome.success, message, (published[0] if outcome.success else None)

    # -- diagnostics ------------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        outputs = self.outputs
        array = DiagnosticArray()
        array.status = [
            north_finder_status(
                f"{self.get_name()}: north finder",
                outputs.phase,
                outputs.status.last_failure,
                outputs.fixes_done,
                outputs.fixes_failed,
                self.streams.all_stats,
                outputs.last_fix,
            )
        ]
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)


def main(args: list[str] | None = None) -> None:
    """`ros2 run nfs_ros orchestrator`."""
    # its --params-file files checked for this node first: a bad value is one line, not a trace
    rclpy.init(args=node_main_argv(sys.argv if args is None else args, "orchestrator"))
    node = Orchestrator()
    # Every callback is short or a coroutine (the sequence awaits), so one thread serves them;
    # the 1 kHz streams have their own intake thread.
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
