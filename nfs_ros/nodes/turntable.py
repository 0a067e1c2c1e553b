"""turntable: Zaber ASCII rotary stage -> ``turntable/joint_states`` and ``turntable/rotate``.

A poll thread asks the controller for its position (``get pos``) at ``poll_rate_hz``
(``moving_poll_rate_hz`` while a move is under way, from the poll right after ``move abs``) and
publishes every answer as a JointState (so ≥ 10 Hz and at every change), its ``velocity[0]``
0.0 when the controller answered IDLE and NaN (not measured) while it answers BUSY (moving, or
settling after arrival): the dwell before a move ends on the last IDLE state. The
``turntable/rotate`` service (nfs_interfaces/srv/Rotate) refuses NaN/inf and targets outside the
limits with a clear message, sends ``move abs``, and watches the polled state until the encoder
angle is within tolerance (success), the controller raises a fault flag, the table stops short,
the angle stops changing while busy for ``stall_timeout`` s (stall), or the timeout passes; in
every failure it sends ``stop`` and answers success=false with the reason and the encoder angle
reached. A request with ``hold_until`` keeps the table still until the node's clock reads it:
the still state polled right before ``move abs`` (where the dwell before the move ends) is then
stamped at or after it, however early the request came over DDS.

``turntable/stop`` (std_srvs/Trigger) sends the stage's ``stop`` at once and ends a move in
progress (its Rotate call answers success=false, "stopped on request"): a cancelled fix does not
wait for the move to finish.

The service callbacks wait in their own callback groups: spin this node with a
MultiThreadedExecutor (run_node does).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from nfs_interfaces.srv import Rotate
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from nfs_ros.errors import ConfigError, DeviceError, ProtocolError, TransportError
from nfs_ros.nodes.convert import joint_state, ns_from_stamp
from nfs_ros.nodes.diagnostics import ERROR, OK, WARN
from nfs_ros.nodes.serial_driver import SerialDriverNode, finite, run_node
from nfs_ros.params.specs import TURNTABLE_PARAMS
from nfs_ros.protocols import zaber
from nfs_ros.transport.serial_port import SerialTransport

PROTOCOLS = ("zaber_ascii",)
HOLD_STEP = 0.05  # s, longest wait of a hold (Rotate.hold_until) before the clock is read again


def _warning_text(flag: str) -> str:
    return zaber.WARNING_TEXT.get(flag, "unknown flag")


@dataclass(frozen=True, slots=True)
class TurntableConfig:
    """The turntable node's parameters, read once on configure."""

    frame_id: str
    joint_name: str
    device: int
    axis: int
    counts_per_rev: int
    direction: int
    min_angle: float  # rad
    max_angle: float  # rad
    default_timeout: float  # s
    stall_timeout: float  # s
    tolerance: float  # rad
    poll_period: float  # s
    moving_poll_period: float  # s, while a move is under way
    reply_timeout: float  # s
    checksum: bool

    def counts(self, angle: float) -> int:
        """Controller position (microsteps) of encoder angle ``angle`` rad."""
        return round(angle / (2 * math.pi) * self.counts_per_rev) * self.direction

    def angle(self, counts: int) -> float:
        """Encoder angle rad of controller position ``counts``."""
        return counts * self.direction * 2 * math.pi / self.counts_per_rev


@dataclass(frozen=True, slots=True)
class TableState:
    """One polled answer."""

    seq: int
    angle: float
    busy: bool
    warning: str


class Turntable(SerialDriverNode):
    """The turntable node."""

    device_name = "Zaber rotary stage"
    stream_type = JointState
    stream_topic = "turntable/joint_states"

    def __init__(
        self,
        node_name: str = "turntable",
        *,
        parameter_overrides: Sequence[Parameter] | None = None,
        **kwargs: Any,
    ) -> None:
        """Declare the parameters (nothing is opened until configure)."""
        super().__init__(
            node_name, TURNTABLE_PARAMS, parameter_overrides=parameter_overrides, **kwargs
        )
        self.config: TurntableConfig | None = None
        self._decoder = zaber.ReplyDecoder()
        self._io_lock = threading.Lock()  # one request at a time
        self._reply_cond = threading.Condition()
        self._replies: list[zaber.ZaberReply] = []
        self._state_cond = threading.Condition()
        self._state: TableState | None = None
        self._state_stamp = 0  # ns, stamp of the latest state taken
        self._poll_thread: threading.Thread | None = None
        self._poll_stop = threading.Event()
        self._poll_wake = threading.Event()  # poll now (a move was sent, or stopping)
        self._moving = threading.Event()  # a move is under way: poll at moving_poll_period
        self._srv: Any = None
        self._stop_srv: Any = None
        self._group = MutuallyExclusiveCallbackGroup()
        self._stop_group = MutuallyExclusiveCallbackGroup()  # answers while a move is watched
        self._stop_requested = threading.Event()
        self.polls = 0
        self.poll_failures = 0
        self.moves = 0
        self.failed_moves = 0
        self.last_failure = ""

    # ---- configuration ----

    def read_config(self) -> None:
        self.choice("protocol", PROTOCOLS)
        direction = int(self.param("direction"))
        if direction not in (-1, 1):
            raise ConfigError("direction must be +1 or -1")
        lo = math.radians(finite("min_angle_deg", self.param("min_angle_deg")))
        hi = math.radians(finite("max_angle_deg", self.param("max_angle_deg")))
        if lo >= hi:
            raise ConfigError("min_angle_deg must be below max_angle_deg")
        self.config = TurntableConfig(
            frame_id=str(self.param("frame_id")),
            joint_name=str(self.param("joint_name")),
            device=int(self.param("device_address")),
            axis=int(self.param("axis")),
            counts_per_rev=int(self.param("counts_per_revolution")),
            direction=direction,
            min_angle=lo,
            max_angle=hi,
            default_timeout=finite("default_timeout", self.param("default_timeout")),
            stall_timeout=finite("stall_timeout", self.param("stall_timeout")),
            tolerance=math.radians(
                finite("position_tolerance_deg", self.param("position_tolerance_deg"))
            ),
            poll_period=1.0 / finite("poll_rate_hz", self.param("poll_rate_hz")),
            moving_poll_period=1.0
            / finite("moving_poll_rate_hz", self.param("moving_poll_rate_hz")),
            reply_timeout=finite("reply_timeout", self.param("reply_timeout")),
            checksum=bool(self.param("use_checksum")),
        )
        self._decoder = zaber.ReplyDecoder(require_checksum=self.config.checksum)

    def expected_rate_hz(self) -> float:
        return 1.0 / self.config.poll_period if self.config else 0.0

    def silence_timeout(self) -> float:
        return 1.0

    def create_endpoints(self) -> None:
        super().create_endpoints()
        self._srv = self.create_service(
            Rotate, "turntable/rotate", self._rotate, callback_group=self._group
        )
        self._stop_srv = self.create_service(
            Trigger, "turntable/stop", self._on_stop, callback_group=self._stop_group
        )

    def destroy_endpoints(self) -> None:
        self._poll_stop.set()
        self._poll_wake.set()
        if self._poll_thread is not None:
            self._poll_thread.join(timeout=5.0)
            self._poll_thread = None
        if self._srv is not None:
            self.destroy_service(self._srv)
            self._srv = None
        if self._stop_srv is not None:
            self.destroy_service(self._stop_srv)
            self._stop_srv = None
        super().destroy_endpoints()

    def configure_device(self, transport: SerialTransport) -> None:
        # first contact: the controller must answer, else configure fails with the reason
        if self._poll_thread is None:
            self._poll_once()
            if self._state is None:
                raise DeviceError(f"no valid answer from the controller: {self.last_failure}")
            self._poll_stop.clear()
            self._poll_thread = threading.Thread(
                target=self._poll_loop, daemon=True, name="turntable-poll"
            )
            self._poll_thread.start()

    # ---- I/O ----

    def on_bytes(self, data: bytes, t_monotonic: float) -> None:
        msgs = self._decoder.feed(data)
        replies = [m for m in msgs if isinstance(m, zaber.ZaberReply) and m.kind == "@"]
        if replies:
            with self._reply_cond:
                self._replies.extend(replies)
                self._reply_cond.notify_all()

    def _request(self, words: str) -> zaber.ZaberReply:
        """Send one command and wait for its reply.

        Raises:
            DeviceError: no reply within reply_timeout, or the port is down.
        """
        return self._exchange((words,))[0][0]

    def _exchange(self, commands: Sequence[str]) -> tuple[list[zaber.ZaberReply], int, int]:
        """Send commands in one write and wait for their replies, in order (the controller
        answers each before it reads the next); with the node's clock (ns) right before the
        write and at the last reply, both read under the I/O lock (so the stamps of
        consecutive exchanges keep their order).

        Raises:
            DeviceError: a reply missing after reply_timeout, or the port is down.
        """
        cfg = self.config
        transport = self.transport
        if cfg is None or transport is None:
            raise DeviceError("turntable is not configured")
        n = len(commands)
        with self._io_lock:
            with self._reply_cond:
                self._replies.clear()
            data = b"".join(
                zaber.format_command(cfg.device, cfg.axis, words, checksum=cfg.checksum)
                for words in commands
            )
            sent = self.get_clock().now().nanoseconds
            try:
                transport.write(data)
            except (TransportError, ProtocolError) as exc:
                raise DeviceError(f"cannot send {' / '.join(commands)!r}: {exc}") from exc
            with self._reply_cond:
                if not self._reply_cond.wait_for(
                    lambda: len(self._replies) >= n, cfg.reply_timeout
                ):
                    missing = commands[len(self._replies)]
                    raise DeviceError(f"no reply to {missing!r} within {cfg.reply_timeout} s")
                replies = self._replies[:n]
                del self._replies[:n]
            return replies, sent, self.get_clock().now().nanoseconds

    def _poll_once(self) -> None:
        try:
            (reply,), _, received = self._exchange(("get pos",))
        except DeviceError as exc:
            self._poll_failed(str(exc))
            return
        self._take_state(reply, received)

    def _poll_failed(self, why: str) -> None:
        self.poll_failures += 1
        self.last_failure = why
        if self.diagnostics is not None:
            self.diagnostics.set_state(ERROR, f"controller not answering: {why}")

    def _take_state(self, reply: zaber.ZaberReply, stamp_ns: int) -> None:
        """A ``get pos`` answer stamped ``stamp_ns``: the state, diagnostics, a joint state. One
        stamped before the latest taken (the poll thread and a move's still state raced) is
        stale: dropped, so the joint states go forward in time."""
        cfg = self.config
        assert cfg is not None
        try:
            counts = int(reply.data)
        except ValueError:
            self._poll_failed(f"get pos answered {reply.data!r}")
            return
        with self._state_cond:
            if stamp_ns < self._state_stamp:
                return
            self._state_stamp = stamp_ns
            seq = self._state.seq + 1 if self._state else 0
            self._state = state = TableState(seq, cfg.angle(counts), reply.busy, reply.warning)
            self._state_cond.notify_all()
            self.polls += 1
            if self.diagnostics is not None:
                self.diagnostics.tick()
                text = f"controller warning {reply.warning}: {_warning_text(reply.warning)}"
                if reply.fault:
                    self.diagnostics.set_state(ERROR, text)
                elif reply.warning != "--":
                    self.diagnostics.set_state(WARN, text)
                else:
                    self.diagnostics.set_state(OK, "busy" if reply.busy else "idle")
            if self.active and self._pub is not None:  # in the lock: published in stamp order
                # velocity: 0.0 while the controller answers IDLE, NaN (not measured) while
                # BUSY: the dwell before a move ends on the last IDLE state (core/segmenter.py)
                speed = math.nan if state.busy else 0.0
                self._pub.publish(joint_state(cfg.joint_name, state.angle, stamp_ns, speed))

    def _poll_loop(self) -> None:
        cfg = self.config
        assert cfg is not None
        next_t = time.monotonic()
        while not self._poll_stop.is_set():
            self._poll_once()
            moving = self._moving.is_set()
            next_t += cfg.moving_poll_period if moving else cfg.poll_period
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t = time.monotonic()
                delay = 0.0
            if self._poll_wake.wait(delay):  # a move just sent: its first states at once
                self._poll_wake.clear()
                next_t = time.monotonic()

    # ---- the service ----

    def _fail(self, resp: Any, message: str) -> Any:
        self.failed_moves += 1
        self.last_failure = message
        self.get_logger().warning(f"rotate failed: {message}")
        resp.success = False
        resp.message = message
        resp.angle = self._state.angle if self._state else math.nan
        return resp

    def _rotate(self, req: Any, resp: Any) -> Any:
        cfg = self.config
        if cfg is None or not self.active:
            return self._fail(resp, "turntable is not active")
        if not math.isfinite(req.angle):
            return self._fail(resp, f"angle must be a finite number of radians, got {req.angle}")
        if not math.isfinite(req.timeout) or req.timeout < 0:
            return self._fail(resp, f"timeout must be finite and >= 0 s, got {req.timeout}")
        with self._state_cond:
            state = self._state
        if state is None:
            return self._fail(resp, "turntable position unknown (controller not answering)")
        target = state.angle + req.angle if req.relative else req.angle
        if not cfg.min_angle <= target <= cfg.max_angle:
            return self._fail(
                resp,
                f"target {math.degrees(target):.4f} deg outside the limits "
                f"[{math.degrees(cfg.min_angle):.1f}, {math.degrees(cfg.max_angle):.1f}] deg",
            )
        timeout = req.timeout if req.timeout > 0 else cfg.default_timeout
        self.moves += 1
        self._stop_requested.clear()
        held = self._hold(ns_from_stamp(req.hold_until), timeout)
        if held:
            return self._fail(resp, held)
        if self._already_at(cfg.counts(target)):
            # no move (a controller would not move either): the still state just polled, its
            # stamp at or after the hold, is the answer (a last dwell ends on it)
            assert self._state is not None
            resp.success, resp.message, resp.angle = True, "", self._state.angle
            return resp
        # The table still, as late as can be (the dwell before the move ends there): `get pos`
        # and `move abs` in one write. The controller answers the first before it starts the
        # move, so the answer holds at the write: stamped there, and the move loses no round
        # trip to it.
        try:
            (still, reply), sent, _ = self._exchange(
                ("get pos", f"move abs {cfg.counts(target)}")
            )
        except DeviceError as exc:
            return self._fail(resp, str(exc))
        self._take_state(still, sent)
        if reply.rejected:
            return self._fail(resp, f"controller rejected the move: {reply.data}")
        # while the table moves, poll fast: the last state seen still ends the dwell before the
        # move, the first seen stopped starts the next (at poll_rate_hz they were up to a
        # poll off the motion, idle measuring lost at every move)
        self._moving.set()
        self._poll_wake.set()
        try:
            return self._watch_move(resp, target, timeout)
        finally:
            self._moving.clear()

    def _already_at(self, counts: int) -> bool:
        """Is the table idle at ``counts``? Asked afresh (``get pos``, stamped at its write)
        when the latest state says so; False when it does not, or the controller is silent."""
        cfg = self.config
        assert cfg is not None
        with self._state_cond:
            state = self._state
        if state is None or state.busy or cfg.counts(state.angle) != counts:
            return False
        try:
            (still,), sent, _ = self._exchange(("get pos",))
        except DeviceError as exc:
            self._poll_failed(str(exc))
            return False
        self._take_state(still, sent)
        with self._state_cond:
            state = self._state
        return state is not None and not state.busy and cfg.counts(state.angle) == counts

    def _hold(self, until_ns: int, timeout: float) -> str:
        """Keep the table still until the node's clock reads ``until_ns`` (0: no hold), so the
        poll that follows (the dwell's end) is stamped at or after it; '' or why not."""
        if until_ns <= 0:
            return ""
        clock = self.get_clock()
        ahead = (until_ns - clock.now().nanoseconds) * 1e-9
        if ahead > timeout:
            return f"hold_until is {ahead:.3f} s ahead, beyond the move's timeout {timeout:.2f} s"
        while (left := (until_ns - clock.now().nanoseconds) * 1e-9) > 0.0:
            # in short waits: the clock may be ROS time, and a stop ends the hold at once
            if self._stop_requested.wait(min(left, HOLD_STEP)):
                return "stopped on request (turntable/stop) before the move"
        return ""

    def _watch_move(self, resp: Any, target: float, timeout: float) -> Any:
        cfg = self.config
        assert cfg is not None
        start = time.monotonic()
        deadline = start + timeout
        with self._state_cond:
            seen = self._state.seq if self._state else -1
            last_angle = self._state.angle if self._state else math.nan
        last_change = start
        while True:
            with self._state_cond:
                self._state_cond.wait_for(
                    lambda seen=seen: self._state is not None and self._state.seq > seen,  # type: ignore[misc]
                    max(0.0, min(deadline - time.monotonic(), cfg.poll_period * 4)),
                )
                st = self._state
            now = time.monotonic()
            if self._stop_requested.is_set():
                where = f"{math.degrees(st.angle):.4f} deg" if st else "unknown angle"
                return self._fail(
                    resp,
                    f"stopped on request (turntable/stop) at {where} "
                    f"(target {math.degrees(target):.4f} deg)",
                )
            if st is not None and st.seq > seen:
                seen = st.seq
                if st.warning in zaber.FAULT_FLAGS:
                    self._stop_table()
                    return self._fail(
                        resp,
                        f"controller reports {st.warning} "
                        f"({_warning_text(st.warning)}) at "
                        f"{math.degrees(st.angle):.4f} deg",
                    )
                if not st.busy:
                    if abs(st.angle - target) <= cfg.tolerance:
                        resp.success = True
                        resp.message = ""
                        resp.angle = st.angle
                        return resp
                    return self._fail(
                        resp,
                        f"stopped at {math.degrees(st.angle):.4f} deg, "
                        f"target {math.degrees(target):.4f} deg",
                    )
                if abs(st.angle - last_angle) > 1e-9:
                    last_angle, last_change = st.angle, now
                elif now - last_change > cfg.stall_timeout:
                    self._stop_table()
                    return self._fail(
                        resp,
                        f"stall: busy but the angle stayed at "
                        f"{math.degrees(st.angle):.4f} deg for "
                        f"{now - last_change:.2f} s (target {math.degrees(target):.4f} deg)",
                    )
            if now >= deadline:
                self._stop_table()
                where = f"{math.degrees(st.angle):.4f} deg" if st else "unknown angle"
                return self._fail(
                    resp,
                    f"timeout after {timeout:.2f} s at {where} "
                    f"(target {math.degrees(target):.4f} deg)",
                )

    def _on_stop(self, _req: Any, resp: Any) -> Any:
        """`turntable/stop`: the stage's stop now; a move being watched ends."""
        if self.config is None or not self.active:
            resp.success, resp.message = False, "turntable is not active"
            return resp
        self._stop_requested.set()
        try:
            self._request("stop")
        except DeviceError as exc:
            resp.success, resp.message = False, f"stop failed: {exc}"
            return resp
        with self._state_cond:
            state = self._state
        where = f"{math.degrees(state.angle):.3f} deg" if state else "unknown angle"
        resp.success, resp.message = True, f"stop sent at {where}"
        self.get_logger().info(f"stop on request at {where}")
        return resp

    def _stop_table(self) -> None:
        try:
            self._request("stop")
        except DeviceError as exc:
            self.get_logger().error(f"stop failed: {exc}")

    def diagnostic_values(self) -> dict[str, object]:
        st = self._state
        return {
            "angle_deg": f"{math.degrees(st.angle):.5f}" if st else "unknown",
            "busy": st.busy if st else "unknown",
            "warning": st.warning if st else "unknown",
            "polls": self.polls,
            "poll_failures": self.poll_failures,
            "checksum_errors": self._decoder.checksum_errors,
            "moves": self.moves,
            "failed_moves": self.failed_moves,
            "last_failure": self.last_failure,
        }


def main(args: Sequence[str] | None = None) -> int:
    """Entry point ``turntable``."""
    return run_node(Turntable, args)


if __name__ == "__main__":
    raise SystemExit(main())
