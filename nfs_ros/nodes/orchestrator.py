"""The orchestrator: runs a scheme's sequence on the turntable, solves, publishes the fix.

Data path (per sample, kept short): raw CDR from the subscriptions -> decoded stamp and value ->
the run's recorder (bytes as received) and its DwellSegmenter / DisturbanceMonitor. The
sequence itself is a coroutine on the executor: it awaits the turntable's `rotate` service and
a 20 Hz tick, never blocking a thread. One run at a time; a second request is refused.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseWithCovarianceStamped
from nfs_interfaces.action import FindNorth as FindNorthAction
from nfs_interfaces.msg import NorthFinderStatus, NorthFix
from nfs_interfaces.srv import FindNorth, Rotate
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.action.server import ServerGoalHandle
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import (
    ExternalShutdownException,
    SingleThreadedExecutor,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from sensor_msgs.msg import Imu, JointState, NavSatFix

from nfs_ros.bag.cdr import decode_imu
from nfs_ros.core.config import ORCHESTRATOR_PARAMS, OrchestratorConfig, ParamSpec
from nfs_ros.core.estimators import solve, solve_positions
from nfs_ros.core.guards import DisturbanceMonitor
from nfs_ros.core.schemes import PlannedPosition, plan, plan_adaptive_fine
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.types import SCHEMES, Dwell, Fix
from nfs_ros.errors import BagError, ConfigError, EstimationError, FixAbortedError, NfsError
from nfs_ros.nodes.fix_messages import (
    VehicleFix,
    heading_imu_message,
    heading_pose_message,
    north_fix_message,
    to_vehicle,
)
from nfs_ros.nodes.intake import IntakeStream, StreamIntake
from nfs_ros.nodes.qos import LATCHED_QOS, STREAM_QOS

TICK_PERIOD = 0.05  # s, how often the sequence looks at its state
FINALIZE_TIMEOUT = 2.0  # s to wait for the samples of the last dwell still in flight

STATE_NAMES = {
    NorthFinderStatus.STATE_IDLE: "idle",
    NorthFinderStatus.STATE_ROTATING: "rotating",
    NorthFinderStatus.STATE_SETTLING: "settling",
    NorthFinderStatus.STATE_MEASURING: "measuring",
    NorthFinderStatus.STATE_SOLVING: "solving",
    NorthFinderStatus.STATE_DONE: "done",
    NorthFinderStatus.STATE_FAILED: "failed",
}


NO_LATITUDE = (
    "no latitude: set parameter latitude_deg, pass use_latitude and latitude, "
    "or publish sensor_msgs/NavSatFix on 'fix'"
)


def stamp_seconds(sec: int, nanosec: int) -> float:
    """Header stamp to float seconds: the one formula live and replay share."""
    return sec + nanosec * 1e-9


@dataclass
class StreamStats:
    """Arrival statistics of one input topic (for guards and diagnostics)."""

    count: int = 0
    last_arrival: float = -math.inf  # monotonic s
    window_start: float = field(default_factory=time.monotonic)
    window_count: int = 0
    rate_hz: float = 0.0
    decode_errors: int = 0

    def arrived(self, now: float, count: int = 1) -> None:
        self.count += count
        self.window_count += count
        self.last_arrival = now

    def roll_window(self, now: float) -> None:
        span = now - self.window_start
        if span > 0:
            self.rate_hz = self.window_count / span
        self.window_start, self.window_count = now, 0

    def silent_for(self, now: float) -> float:
        return now - self.last_arrival


@dataclass(frozen=True)
class FixRequest:
    """A validated request: scheme, dwell time, and where the latitude comes from."""

    scheme: str
    dwell_time: float
    latitude: float
    latitude_source: str
    scheme_given: bool = True  # False: the configured default was taken


class FixRun:
    """State of one fix in progress: its segmenter, disturbance guard and recorder.

    Fed from the data callbacks (under the node's lock) and read by the sequence coroutine.
    """

    def __init__(self, config: OrchestratorConfig, request: FixRequest, recorder: Any) -> None:
        errors = config.error_model()
        self.config = config
        self.request = request
        self.segmenter = DwellSegmenter.for_config(config)
        self.monitor = DisturbanceMonitor(
            chunk_time=config.disturbance_chunk_time,
            threshold_sigma=config.disturbance_threshold_sigma,
            arw=errors.arw,
            bias_instability=errors.bias_instability,
            tilt_change=math.radians(config.disturbance_tilt_change_deg),
        )
        self.recorder = recorder
        self.freeze_stamp: float | None = None  # no raw sample stamped later is recorded
        self.failure: str | None = None  # set by a data callback, raised by the sequence
        self.monitored_dwell_start: float | None = None
        self.max_tilt = 0.0
        self.started = time.monotonic()

    def record(self, topic: str, data: bytes, stamp: float, log_time_ns: int) -> None:
        if self.recorder is not None and (self.freeze_stamp is None or stamp <= self.freeze_stamp):
            self.recorder.write(topic, data, log_time_ns)

    def in_monitored_dwell(self, t: float) -> bool:
        start = self.monitored_dwell_start
        return start is not None and t >= start

    def on_rates(self, t: np.ndarray, rate: np.ndarray, sample_variance: np.ndarray) -> None:
        self.segmenter.feed_rates(t, rate)
        start = self.monitored_dwell_start
        if start is None or self.failure is not None:
            return
        first = int(np.searchsorted(t, start, side="left"))
        for ti, ri, vi in zip(
            t[first:].tolist(),
            rate[first:].tolist(),
            sample_variance[first:].tolist(),
            strict=True,
        ):
            disturbance = self.monitor.add_rate(ti, ri, vi)
            if disturbance is not None:
                self.failure = disturbance.reason
                return

    def on_tilt(self, t: float, roll: float, pitch: float) -> None:
        self.segmenter.feed_tilt(t, roll, pitch)
        self.max_tilt = max(self.max_tilt, abs(roll), abs(pitch))
        if self.in_monitored_dwell(t) and self.failure is None:
            disturbance = self.monitor.add_tilt(t, roll, pitch)
            if disturbance is not None:
                self.failure = disturbance.reason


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

        self._lock = threading.Lock()
        self._run: FixRun | None = None
        self._busy = False
        self._state = NorthFinderStatus.STATE_IDLE
        self._status = NorthFinderStatus(state_name="idle")
        self._tick_waiters: list[Future] = []
        self._streams = {name: StreamStats() for name in ("gyro", "tilt", "joint")}
        self._latest_joint_angle: float | None = None
        self._navsat_latitude: float | None = None
        self._fixes_done = 0
        self._fixes_failed = 0
        self._last_fix: NorthFix | None = None

        # The 1 kHz streams go to a small intake node on its own executor thread: rclpy takes one
        # message per wait-set round, and a round over this node's many services and timers (or
        # a whole bringup's) costs far more than one over three subscriptions.
        self._intake = Node(
            f"{node_name}_intake",
            namespace=self.get_namespace(),
            context=self.context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        intake = self._intake
        noop = _taken_by_intake
        self._gyro_sub = intake.create_subscription(Imu, "gyro/rate", noop, STREAM_QOS, raw=True)
        self._tilt_sub = intake.create_subscription(
            Imu, "inclinometer/tilt", noop, STREAM_QOS, raw=True
        )
        self._joint_sub = intake.create_subscription(
            JointState, "turntable/joint_states", noop, STREAM_QOS, raw=True
        )
        self._navsat_sub = intake.create_subscription(NavSatFix, "fix", noop, 10, raw=True)
        self._stream_intake = StreamIntake(
            intake,
            [
                IntakeStream(self._gyro_sub, self._on_gyro),
                IntakeStream(self._tilt_sub, one_by_one(self._on_tilt)),
                IntakeStream(self._joint_sub, one_by_one(self._on_joint)),
                IntakeStream(self._navsat_sub, one_by_one(self._on_navsat)),
            ],
            name=f"{node_name}-intake",
        )
        self._stream_intake.start()
        control_group = ReentrantCallbackGroup()

        self._heading_pub = self.create_publisher(NorthFix, "heading", LATCHED_QOS)
        self._imu_pub = self.create_publisher(Imu, "heading/imu", LATCHED_QOS)
        self._pose_pub = self.create_publisher(
            PoseWithCovarianceStamped, "heading/pose", LATCHED_QOS
        )
        self._status_pub = self.create_publisher(NorthFinderStatus, "status", 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)

        self._rotate = self.create_client(Rotate, "turntable/rotate", callback_group=control_group)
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
        self.create_timer(TICK_PERIOD, self._on_tick, callback_group=control_group)
        self.create_timer(0.5, self._publish_status, callback_group=control_group)
        self.create_timer(1.0, self._publish_diagnostics, callback_group=control_group)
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

    # -- intake thread ---------------------------------------------------------------------------

    def destroy_node(self) -> None:
        """Stop the intake thread, close a fix's bag still open (shutdown mid-fix), destroy."""
        self._stream_intake.stop()
        with self._lock:
            run, self._run = self._run, None
        if run is not None and run.recorder is not None:
            self.get_logger().warning(f"shut down mid-fix: closing {run.recorder.path}")
            self._close_recorder(run.recorder, run)
        self._intake.destroy_node()
        super().destroy_node()

    # -- data callbacks (short: decode, record, feed) --------------------------------------------

    def _on_gyro(self, batch: list[bytes]) -> None:
        """A batch of raw gyro/rate messages: decode the three fields the solver needs."""
        now = time.monotonic()
        topic = self._gyro_sub.topic_name
        ends = np.cumsum([len(data) for data in batch], dtype=np.int64)
        starts = np.concatenate((np.zeros(1, dtype=np.int64), ends[:-1]))
        try:
            fields = decode_imu(b"".join(batch), starts, ends, topic)
        except BagError as exc:
            self._streams["gyro"].decode_errors += len(batch)
            self.get_logger().error(f"{topic}: undecodable batch: {exc}")
            return
        self._streams["gyro"].arrived(now, len(batch))
        log_ns = time.time_ns()
        with self._lock:
            run = self._run
            if run is None:
                return
            for data, t in zip(batch, fields.stamp.tolist(), strict=True):
                run.record(topic, data, t, log_ns)
            try:
                run.on_rates(fields.stamp, fields.angular_velocity_x, fields.angular_velocity_cov0)
            except EstimationError as exc:
                run.failure = run.failure or str(exc)

    def _on_tilt(self, data: bytes) -> None:
        now = time.monotonic()
        msg = deserialize_message(data, Imu)
        self._streams["tilt"].arrived(now)
        t = stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)
        roll, pitch = roll_pitch(msg)
        with self._lock:
            run = self._run
            if run is None:
                return
            run.record(self._tilt_sub.topic_name, data, t, time.time_ns())
            try:
                run.on_tilt(t, roll, pitch)
            except EstimationError as exc:
                run.failure = run.failure or str(exc)

    def _on_joint(self, data: bytes) -> None:
        now = time.monotonic()
        msg = deserialize_message(data, JointState)
        self._streams["joint"].arrived(now)
        if not msg.position:
            self._streams["joint"].decode_errors += 1
            return
        t = stamp_seconds(msg.header.stamp.sec, msg.header.stamp.nanosec)
        angle = float(msg.position[0])
        self._latest_joint_angle = angle
        with self._lock:
            run = self._run
            if run is None or run.freeze_stamp is not None:
                return
            run.record(self._joint_sub.topic_name, data, t, time.time_ns())
            try:
                run.segmenter.feed_joint(t, angle)
            except EstimationError as exc:
                run.failure = run.failure or str(exc)

    def _on_navsat(self, data: bytes) -> None:
        msg = deserialize_message(data, NavSatFix)
        if msg.status.status >= 0 and math.isfinite(msg.latitude) and abs(msg.latitude) <= 90.0:
            self._navsat_latitude = math.radians(msg.latitude)
        with self._lock:
            run = self._run
            if run is not None and run.recorder is not None:
                run.recorder.write(self._navsat_sub.topic_name, data, time.time_ns())

    def _resolved(self, name: str) -> str:
        return self.resolve_topic_name(name)

    # -- requests ------------------------------------------------------------------------------

    def _validate(
        self,
        scheme: str,
        dwell_time: float,
        use_latitude: bool,
        latitude: float,
        config: OrchestratorConfig,
    ) -> FixRequest:
        given = bool(scheme)
        scheme = scheme or config.scheme
        if scheme not in SCHEMES:
            raise ConfigError(f"unknown scheme '{scheme}'; known: {', '.join(SCHEMES)}")
        if not math.isfinite(dwell_time) or dwell_time < 0.0:
            raise ConfigError(f"dwell_time must be a finite number >= 0 s, got {dwell_time}")
        dwell = dwell_time or config.dwell_time
        shortest = min(
            p.dwell
            for p in plan(
                scheme,
                dwell,
                resolve_quadrant=config.resolve_quadrant,
                positions=config.multi_position_count,
            )
        )
        if shortest < config.min_dwell:
            raise ConfigError(
                f"{scheme} with dwell_time {dwell:g} s has a {shortest:g} s position, below "
                f"min_dwell {config.min_dwell:g} s: give a longer dwell_time"
            )
        if use_latitude:
            if not math.isfinite(latitude) or abs(latitude) > math.pi / 2:
                raise ConfigError(f"latitude must be finite and within +-pi/2 rad, got {latitude}")
            return FixRequest(scheme, dwell, latitude, "request", given)
        if config.latitude is not None:
            return FixRequest(scheme, dwell, config.latitude, "parameter latitude_deg", given)
        if self._navsat_latitude is not None:
            return FixRequest(scheme, dwell, self._navsat_latitude, "NavSatFix topic 'fix'", given)
        if config.passive:  # the observed streams may bring a NavSatFix: decided at the end
            return FixRequest(scheme, dwell, math.nan, "pending", given)
        raise ConfigError(NO_LATITUDE)

    def _claim(self) -> bool:
        with self._lock:
            if self._busy:
                return False
            self._busy = True
            return True

    async def _on_find_north(
        self, request: FindNorth.Request, response: FindNorth.Response
    ) -> FindNorth.Response:
        if not self._claim():
            response.success = False
            response.message = "busy: a fix is already in progress"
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
            result.success, result.message = False, "busy: a fix is already in progress"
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

    # -- the sequence ----------------------------------------------------------------------------

    async def _run_fix(
        self,
        scheme: str,
        dwell_time: float,
        use_latitude: bool,
        latitude: float,
        *,
        feedback: Callable[[str, int, int, float], None] | None = None,
        cancelled: Callable[[], bool] = lambda: False,
    ) -> tuple[bool, str, NorthFix | None]:
        config = self.config
        try:
            request = self._validate(scheme, dwell_time, use_latitude, latitude, config)
        except ConfigError as exc:
            self._fail(str(exc))
            return False, str(exc), None
        try:
            if not config.passive:
                self._check_streams_or_raise(config)
        except FixAbortedError as exc:
            self._fail(str(exc))
            return False, str(exc), None
        recorder = self._open_recorder(config, request)
        run = FixRun(config, request, recorder)
        with self._lock:
            self._run = run
        message = ""
        published: NorthFix | None = None
        try:
            if config.passive:
                fix, vehicle = await self._observe(run, cancelled)
            else:
                fix, vehicle = await self._sequence(run, feedback, cancelled)
            published = north_fix_message(vehicle, config.frame_id)
            self._publish_fix(vehicle, published, run)
            message = (
                f"{request.scheme}: azimuth {math.degrees(vehicle.azimuth):.3f} deg "
                f"+- {math.degrees(math.sqrt(fix.variance)):.3f} (1 sigma), "
                f"latitude from {run.request.latitude_source}"
            )
            if fix.ambiguous:
                message += (
                    f"; AMBIGUOUS: mirror solution "
                    f"{math.degrees(vehicle.azimuth_alternative):.3f} deg"
                )
            if not fix.reliable:
                message += f"; flagged unreliable: {fix.warning}"
            success = True
        except (FixAbortedError, NfsError) as exc:
            message = str(exc)
            success = False
        finally:
            with self._lock:
                self._run = None
            if recorder is not None:
                self._close_recorder(recorder, run)
        home_error = "" if config.passive else await self._go_home(config)
        if success:
            self._fixes_done += 1
            self._set_state(NorthFinderStatus.STATE_DONE, progress=1.0)
            self.get_logger().info(message)
            if home_error:
                message += f"; warning: {home_error}"
        else:
            if home_error:
                message += f"; and {home_error}"
            self._fail(message)
            published = None
        if recorder is not None:
            message += f"; bag {recorder.path}"
        return success, message, published

    async def _sequence(
        self,
        run: FixRun,
        feedback: Callable[[str, int, int, float], None] | None,
        cancelled: Callable[[], bool],
    ) -> tuple[Fix, VehicleFix]:
        config, request = run.config, run.request
        positions = plan(
            request.scheme,
            request.dwell_time,
            resolve_quadrant=config.resolve_quadrant,
            positions=config.multi_position_count,
        )
        fine_pending = request.scheme == "adaptive"
        # adaptive: the fine stage (two positions of dwell_time) is planned after the coarse one
        planned_total = sum(p.dwell for p in positions) + (2 * request.dwell_time * fine_pending)
        done_time = 0.0
        first_move = time.monotonic()
        index = 0
        while index < len(positions):
            position = positions[index]
            last = index == len(positions) - 1 and not fine_pending
            await self._dwell_at(
                run, position, index, len(positions), done_time, planned_total, feedback,
                cancelled, last=last,
            )  # fmt: skip
            done_time += position.dwell
            index += 1
            if index == len(positions) and fine_pending:
                fine_pending = False
                positions = positions + self._plan_fine_stage(run, index)
        self._set_state(
            NorthFinderStatus.STATE_SOLVING, progress=1.0, index=index, count=len(positions)
        )
        dwells = await self._wait_dwells(run, len(positions))
        self.get_logger().info(
            "dwells: "
            + ", ".join(
                f"{math.degrees(d.angle):.2f} deg {d.duration:.2f} s "
                f"({d.sample_count} samples, sigma_mean "
                f"{math.degrees(math.sqrt(d.mean_rate_variance)) * 3600:.4f} deg/h)"
                for d in dwells
            )
        )
        fix = solve(request.scheme, dwells, latitude=request.latitude, errors=config.error_model())
        return fix, self._vehicle(run, fix, dwells, time.monotonic() - first_move)

    def _plan_fine_stage(self, run: FixRun, coarse_count: int) -> list[PlannedPosition]:
        """Adaptive: where the fine positions go, from the coarse dwells so far.

        The last coarse dwell is still open (the move to the first fine position will end it):
        its statistics so far decide the plan. The final fix uses the completed dwells, so a
        replay of the bag gets the same fix without knowing this snapshot.
        """
        request = run.request
        with self._lock:
            coarse = run.segmenter.dwells
            snapshot = run.segmenter.snapshot_open_dwell()
        if snapshot is not None:
            coarse.append(snapshot)
        if len(coarse) < coarse_count:
            raise FixAbortedError(
                f"adaptive: {len(coarse)} coarse dwells found, expected {coarse_count}"
            )
        coarse_fix = solve(
            "four_position", coarse, latitude=request.latitude, errors=run.config.error_model()
        )
        return plan_adaptive_fine(coarse_fix, request.dwell_time)

    def _vehicle(self, run: FixRun, fix: Fix, dwells: list[Dwell], duration: float) -> VehicleFix:
        """The fix for the vehicle axis; roll and pitch from the dwell nearest θ = 0."""
        config = run.config
        tilt_dwell = min(dwells, key=lambda d: abs(math.remainder(d.angle, 2 * math.pi)))
        return to_vehicle(
            fix,
            boresight_offset=math.radians(config.boresight_offset_deg),
            roll=tilt_dwell.roll,
            pitch=tilt_dwell.pitch,
            tilt_variance=tilt_dwell.tilt_variance + config.error_model().tilt_sigma ** 2,
            stamp=dwells[-1].t_end,
            duration=duration,
            dwell_times=tuple(d.duration for d in dwells),
        )

    async def _observe(self, run: FixRun, cancelled: Callable[[], bool]) -> tuple[Fix, VehicleFix]:
        """Passive mode: segment whatever the streams show until they fall silent, then solve.

        The turntable is never commanded (a bag player, or another process, moves it); the
        disturbance guard is off since nobody planned the dwells.
        """
        config, request = run.config, run.request
        started = time.monotonic()
        gyro_count = self._streams["gyro"].count
        self._set_state(NorthFinderStatus.STATE_MEASURING)
        while True:
            if cancelled():
                raise FixAbortedError("cancelled")
            if run.failure is not None:
                raise FixAbortedError(run.failure)
            now = time.monotonic()
            seen = self._streams["gyro"].count > gyro_count
            if not seen and now - started > config.passive_start_timeout:
                raise FixAbortedError(
                    f"passive: no gyro/rate data within {config.passive_start_timeout} s"
                )
            quiet = min(self._streams[k].silent_for(now) for k in ("gyro", "joint"))
            if seen and quiet > config.passive_idle_time:
                break
            await self._tick()
        self._set_state(NorthFinderStatus.STATE_SOLVING, progress=1.0)
        with self._lock:
            run.segmenter.close()
            dwells = run.segmenter.dwells
            skipped = run.segmenter.skipped
        if not dwells:
            detail = f": {'; '.join(skipped[:3])}" if skipped else ""
            raise FixAbortedError(f"passive: the streams showed no dwell{detail}")
        latitude = request.latitude
        if math.isnan(latitude):
            if self._navsat_latitude is None:
                raise FixAbortedError(NO_LATITUDE)
            latitude = self._navsat_latitude
            run.request = replace(
                request, latitude=latitude, latitude_source="NavSatFix topic 'fix'"
            )
        scheme = request.scheme if request.scheme_given else None
        fix = solve_positions(
            dwells, latitude=latitude, errors=config.error_model(), scheme=scheme
        )
        return fix, self._vehicle(run, fix, dwells, dwells[-1].t_end - dwells[0].t_start)

    async def _dwell_at(
        self,
        run: FixRun,
        position: PlannedPosition,
        index: int,
        count: int,
        done_time: float,
        planned_total: float,
        feedback: Callable[[str, int, int, float], None] | None,
        cancelled: Callable[[], bool],
        *,
        last: bool,
    ) -> None:
        config = run.config

        def report(state: int, extra: float = 0.0) -> None:
            progress = min(1.0, (done_time + extra) / planned_total) if planned_total else 0.0
            self._set_state(state, progress=progress, index=index, count=count)
            if feedback is not None:
                feedback(STATE_NAMES[state], index, count, progress)

        report(NorthFinderStatus.STATE_ROTATING)
        with self._lock:  # the disturbance guard watches dwells only, never a move
            run.monitored_dwell_start = None
            run.monitor.reset()
        reached = await self._rotate_to(position.angle, config)
        tolerance = max(math.radians(config.stationary_tolerance_deg), 1e-9)
        # Wait for the segmenter to see the stationary segment at the angle reached.
        report(NorthFinderStatus.STATE_SETTLING)
        while True:
            self._guard(run, cancelled)
            with self._lock:
                angle = run.segmenter.open_angle
                start = run.segmenter.open_dwell_start
                measured = run.segmenter.open_dwell_duration
                at_target = angle is not None and abs(angle - reached) <= 10 * tolerance
                if at_target and start is not None and run.monitored_dwell_start is None:
                    run.monitored_dwell_start = start
            if run.monitored_dwell_start is not None and measured > 0.0:
                report(NorthFinderStatus.STATE_MEASURING, min(measured, position.dwell))
            if run.monitored_dwell_start is not None and measured >= position.dwell:
                break
            await self._tick()
        if last:
            # The last dwell ends here: nothing stamped later is recorded, so the bag's last
            # stationary segment ends where the live one does (nfs_ros/core/segmenter.py).
            with self._lock:
                run.freeze_stamp = run.segmenter.latest_joint_stamp
                run.segmenter.close(wait_for_streams=True)

    async def _wait_dwells(self, run: FixRun, expected: int) -> list[Dwell]:
        """The ``expected`` dwells once final: the last one's samples still in flight arrive
        (FINALIZE_TIMEOUT at most) before the segmenter is told to finish."""
        deadline = time.monotonic() + FINALIZE_TIMEOUT
        while True:
            with self._lock:
                dwells = run.segmenter.dwells
                waiting = run.segmenter.waiting_segments
            if len(dwells) >= expected:
                return dwells[:expected]
            if time.monotonic() > deadline or not waiting:
                with self._lock:
                    run.segmenter.finalize()
                    dwells = run.segmenter.dwells
                    skipped = run.segmenter.skipped
                if len(dwells) >= expected:
                    return dwells[:expected]
                detail = f" ({'; '.join(skipped)})" if skipped else ""
                raise FixAbortedError(f"expected {expected} dwells, found {len(dwells)}{detail}")
            self._guard(run, lambda: False, streams=False)
            await self._tick()

    def _guard(self, run: FixRun, cancelled: Callable[[], bool], *, streams: bool = True) -> None:
        if cancelled():
            raise FixAbortedError("cancelled")
        if run.failure is not None:
            raise FixAbortedError(run.failure)
        if streams:
            self._check_streams_or_raise(run.config)
        limit = math.radians(run.config.tilt_limit_deg)
        if run.max_tilt > limit:
            raise FixAbortedError(
                f"platform tilted {math.degrees(run.max_tilt):.3f} deg, beyond tilt.limit_deg "
                f"{run.config.tilt_limit_deg}"
            )

    def _check_streams_or_raise(self, config: OrchestratorConfig) -> None:
        now = time.monotonic()
        required = [("gyro", "gyro/rate"), ("joint", "turntable/joint_states")]
        if config.tilt_required:
            required.append(("tilt", "inclinometer/tilt"))
        for key, topic in required:
            silent = self._streams[key].silent_for(now)
            if silent > config.stream_timeout:
                what = "never received" if math.isinf(silent) else f"silent for {silent:.2f} s"
                raise FixAbortedError(f"{topic} {what} (stream_timeout {config.stream_timeout} s)")
        expected = config.expected_rate_hz
        gyro_rate = self._streams["gyro"].rate_hz
        if expected > 0 and gyro_rate and gyro_rate < 0.9 * expected:
            raise FixAbortedError(f"gyro/rate at {gyro_rate:.1f} Hz, expected {expected:.1f} Hz")

    async def _rotate_to(self, angle: float, config: OrchestratorConfig) -> float:
        if not self._rotate.service_is_ready():
            raise FixAbortedError("turntable/rotate service not available")
        future = self._rotate.call_async(
            Rotate.Request(angle=angle, relative=False, timeout=config.rotate_timeout)
        )
        deadline = time.monotonic() + config.rotate_timeout + 2.0
        while not future.done():
            if time.monotonic() > deadline:
                future.cancel()
                raise FixAbortedError(
                    f"turntable/rotate to {math.degrees(angle):.3f} deg did not answer within "
                    f"{config.rotate_timeout + 2.0:.1f} s"
                )
            await self._tick()
        response = future.result()
        if response is None or not response.success:
            why = response.message if response is not None else "no response"
            raise FixAbortedError(
                f"turntable failed to reach {math.degrees(angle):.3f} deg: {why}"
            )
        return float(response.angle)

    async def _go_home(self, config: OrchestratorConfig) -> str:
        """Back to θ = 0 at the end of every run; returns a problem, or ''."""
        if not self._rotate.service_is_ready():
            return "turntable/rotate not available to return home"
        if self._latest_joint_angle is not None and abs(self._latest_joint_angle) < 1e-9:
            return ""
        try:
            await self._rotate_to(0.0, config)
        except FixAbortedError as exc:
            self.get_logger().error(f"return home failed: {exc}")
            return f"return home failed: {exc}"
        return ""

    # -- ticking, state, output -------------------------------------------------------------------

    async def _tick(self) -> None:
        future = Future()
        with self._lock:
            self._tick_waiters.append(future)
        await future

    def _on_tick(self) -> None:
        with self._lock:
            waiters, self._tick_waiters = self._tick_waiters, []
        for future in waiters:
            if not future.done():
                future.set_result(None)

    def _set_state(
        self,
        state: int,
        *,
        progress: float = 0.0,
        index: int = 0,
        count: int = 0,
        failure: str | None = None,
    ) -> None:
        changed = state != self._state or index != self._status.position_index
        self._state = state
        status = self._status
        status.state = state
        status.state_name = STATE_NAMES[state]
        run = self._run
        if run is not None:
            status.scheme = run.request.scheme
        status.position_index = index
        status.position_count = count
        status.progress = float(progress)
        if failure is not None:
            status.last_failure = failure
        if changed:
            self._publish_status()

    def _fail(self, reason: str) -> None:
        self._fixes_failed += 1
        self.get_logger().error(f"fix failed: {reason}")
        self._set_state(NorthFinderStatus.STATE_FAILED, failure=reason)

    def _publish_status(self) -> None:
        self._status.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(self._status)

    def _publish_fix(self, vehicle: VehicleFix, message: NorthFix, run: FixRun) -> None:
        frame = run.config.frame_id
        self._heading_pub.publish(message)
        self._imu_pub.publish(heading_imu_message(vehicle, frame))
        self._pose_pub.publish(heading_pose_message(vehicle, frame))
        self._last_fix = message
        if run.recorder is not None:
            run.recorder.write_message(self._resolved("heading"), message, time.time_ns())

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        for stats in self._streams.values():
            stats.roll_window(now)
        status = DiagnosticStatus(name=f"{self.get_name()}: north finder", hardware_id="nfs")
        state = STATE_NAMES[self._state]
        if self._state == NorthFinderStatus.STATE_FAILED:
            status.level = DiagnosticStatus.WARN
            status.message = f"last fix failed: {self._status.last_failure}"
        elif self._state in (NorthFinderStatus.STATE_SETTLING, NorthFinderStatus.STATE_MEASURING):
            status.level = DiagnosticStatus.OK
            status.message = "measuring, do not move"
        else:
            status.level = DiagnosticStatus.OK
            status.message = state
        values = [
            KeyValue(key="state", value=state),
            KeyValue(key="fixes done", value=str(self._fixes_done)),
            KeyValue(key="fixes failed", value=str(self._fixes_failed)),
        ]
        for name, stats in self._streams.items():
            silent = stats.silent_for(now)
            values.append(KeyValue(key=f"{name} rate (Hz)", value=f"{stats.rate_hz:.1f}"))
            values.append(KeyValue(key=f"{name} messages", value=str(stats.count)))
            values.append(
                KeyValue(
                    key=f"{name} silent (s)",
                    value="never" if math.isinf(silent) else f"{silent:.2f}",
                )
            )
        if self._last_fix is not None:
            values.append(
                KeyValue(
                    key="last azimuth (deg)", value=f"{math.degrees(self._last_fix.azimuth):.4f}"
                )
            )
        status.values = values
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)

    # -- recording ------------------------------------------------------------------------------

    def _open_recorder(self, config: OrchestratorConfig, request: FixRequest) -> Any:
        if not config.record:
            return None
        from nfs_ros.bag.recorder import BagRecorder

        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S_%f")
        path = Path(config.bag_dir) / f"nfs_fix_{stamp}_{request.scheme}"
        path.parent.mkdir(parents=True, exist_ok=True)
        recorder = BagRecorder(path).open()
        for subscription, msgtype in (
            (self._gyro_sub, "sensor_msgs/msg/Imu"),
            (self._tilt_sub, "sensor_msgs/msg/Imu"),
            (self._joint_sub, "sensor_msgs/msg/JointState"),
        ):
            topic = subscription.topic_name
            offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
            recorder.add_topic(topic, msgtype, qos=offered or [STREAM_QOS])
        navsat_topic = self._navsat_sub.topic_name
        recorder.add_topic(navsat_topic, "sensor_msgs/msg/NavSatFix", qos=[STREAM_QOS])
        recorder.add_topic(
            self._resolved("heading"), "nfs_interfaces/msg/NorthFix", qos=[LATCHED_QOS]
        )
        return recorder

    def _close_recorder(self, recorder: Any, run: FixRun) -> None:
        try:
            recorder.close()
        except NfsError as exc:
            self.get_logger().error(f"closing bag {recorder.path}: {exc}")


def _taken_by_intake(_msg: object) -> None:
    """Never called: no executor spins the intake node; StreamIntake takes its messages."""


def one_by_one(handler: Callable[[bytes], None]) -> Callable[[list[bytes]], None]:
    """A batch handler for a low-rate stream whose messages are handled one at a time."""

    def handle(batch: list[bytes]) -> None:
        for data in batch:
            handler(data)

    return handle


def roll_pitch(msg: Imu) -> tuple[float, float]:
    """Roll and pitch (rad) of an inclinometer Imu message's quaternion (yaw ignored)."""
    q = msg.orientation
    roll = math.atan2(2.0 * (q.w * q.x + q.y * q.z), 1.0 - 2.0 * (q.x * q.x + q.y * q.y))
    sin_pitch = max(-1.0, min(1.0, 2.0 * (q.w * q.y - q.z * q.x)))
    return roll, math.asin(sin_pitch)


def main(args: list[str] | None = None) -> None:
    """`ros2 run nfs_ros orchestrator`."""
    rclpy.init(args=args)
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
