"""Simulated KVH gyro, Jewell inclinometer and Zaber turntable, each on its own pty and thread.

Each speaks the real protocol (nfs_ros.protocols) on a PtyPort, so a driver cannot tell it from
hardware. Physics from nfs_ros.sim.physics through the shared SimWorld. Fault hooks on every
device: ``vanish()`` / ``restore()`` (the port disappears and comes back), ``pause()`` /
``resume()`` (the device stops talking); the turntable adds ``SimWorld.set_stalled`` and the
gyro ``SimWorld.bump``. No rclpy here.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from nfs_ros.errors import DeviceError, ProtocolError
from nfs_ros.protocols import jewell, kvh, zaber
from nfs_ros.sim.physics import GyroOutput, Inclinometer
from nfs_ros.sim.pty_port import PtyPort
from nfs_ros.sim.world import SimWorld

#: Frames generated per physics call at 1 kHz (the turntable angle is held over this block).
_GYRO_BLOCK = 10


class _PtyDevice:
    """A device thread on a pty: reads commands, emits periodic output."""

    name = "device"

    def __init__(self, path: str) -> None:
        self.port = PtyPort(path)
        self._stop = threading.Event()
        self._paused = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def path(self) -> str:
        """The path the driver opens (a symlink to the pty slave)."""
        return self.port.path

    def start(self) -> None:
        """Start the device thread."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name=f"sim-{self.name}", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop the thread and remove the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.port.close()

    def __enter__(self) -> _PtyDevice:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def vanish(self) -> None:
        """Fault: the port disappears (pty closed, symlink removed)."""
        self.port.vanish()

    def restore(self) -> None:
        """The port comes back (new pty behind the same path)."""
        self.port.restore()
        self._on_restore()

    def pause(self) -> None:
        """Fault: the device stops sending (port stays)."""
        self._paused.set()

    def resume(self) -> None:
        """Undo pause()."""
        self._paused.clear()

    def _on_restore(self) -> None:
        """Hook: reset protocol state after a power cycle."""

    def _run(self) -> None:
        raise NotImplementedError


class SimKvhGyro(_PtyDevice):
    """KVH DSP-1760 in normal mode: 36-byte frames at ``=dr``, RATE or DELTA, RAD or DEG.

    Understands ``=config,0|1``, ``=dr,N``, ``=rotfmt,RATE|DELTA``, ``=rotunits,RAD|DEG``. In
    config mode it stops streaming; the first two frames after leaving it (or after a power-up)
    have their status bits cleared, as the real unit's do.

    Attributes:
        frames_sent: frames written.
        write_log: when ``log_writes`` is set, (frame index, monotonic time of the write).
    """

    name = "kvh"

    def __init__(
        self,
        world: SimWorld,
        path: str,
        *,
        data_rate_hz: int = 1000,
        rate_source: Callable[[int], float] | None = None,
        log_writes: bool = False,
        clock_ppm: float = 0.0,
    ) -> None:
        """Create the device (call start()).

        Args:
            world: the shared truth and turntable.
            path: where the port appears.
            data_rate_hz: power-up data rate.
            rate_source: instead of the physics, rate (rad/s) of frame ``index`` (benchmarks).
            log_writes: keep (index, write time) of every frame in write_log.
            clock_ppm: the device crystal's rate error (positive: its frames come slower).
        """
        super().__init__(path)
        self.world = world
        self._rate_source = rate_source
        self._output = kvh.KvhOutputConfig(data_rate_hz=data_rate_hz)
        self._config_mode = False
        self._invalid_left = kvh.INVALID_FRAMES_AFTER_CONFIG
        self._commands = bytearray()
        self._sequence = 0
        self._generation = 0
        self._gyro = self._new_gyro()
        self.frames_sent = 0
        self.write_log: list[tuple[int, float]] | None = [] if log_writes else None
        self.clock_ppm = clock_ppm
        self._drop = 0
        #: with ``log_writes``: (first frame index, its monotonic sample time, period) per burst
        self.schedule_log: list[tuple[int, float, float]] | None = [] if log_writes else None

    def _new_gyro(self) -> GyroOutput:
        # A new data rate needs a new noise stream; a different seed keeps it independent.
        p = self.world.params
        self._generation += 1
        return GyroOutput(
            p.gyro_config(self._output.data_rate_hz),
            np.random.default_rng(p.seed + 1000 * self._generation),
        )

    @property
    def output(self) -> kvh.KvhOutputConfig:
        """Current output settings."""
        return self._output

    def _on_restore(self) -> None:
        self._config_mode = False
        self._invalid_left = kvh.INVALID_FRAMES_AFTER_CONFIG

    def _handle_commands(self, data: bytes) -> None:
        self._commands += data
        while b"\n" in self._commands:
            line, _, rest = bytes(self._commands).partition(b"\n")
            self._commands = bytearray(rest)
            try:
                (cmd,) = kvh.parse_commands([line.rstrip(b"\r")])
            except (ProtocolError, ValueError):
                continue
            self._apply(cmd)

    def _apply(self, cmd: kvh.KvhCommand) -> None:
        value = cmd.values[0].upper() if cmd.values else ""
        try:
            if cmd.name == "config":
                self._config_mode = value == "1"
            elif cmd.name == "dr":
                self._output = replace(self._output, data_rate_hz=int(value))
                self._gyro = self._new_gyro()
            elif cmd.name == "rotfmt":
                self._output = replace(self._output, rotation_format=kvh.RotationFormat(value))
            elif cmd.name == "rotunits":
                self._output = replace(self._output, rotation_units=kvh.RotationUnits(value))
            else:
                return
        except (ValueError, ProtocolError):
            return  # the real unit ignores a bad value
        self._invalid_left = kvh.INVALID_FRAMES_AFTER_CONFIG

    def drop_frames(self, n: int = 1) -> None:
        """Fault: the next ``n`` frames are never written (their sequence numbers are used)."""
        self._drop += n

    def _rates(self, n: int) -> list[float]:
        # the true rate is held over the block (10 ms at 1 kHz); the noise is per sample
        return self._gyro.run(np.full(n, self.world.gyro_rate()))[0].tolist()

    def _period(self) -> float:
        return (1.0 + self.clock_ppm * 1e-6) / self._output.data_rate_hz

    def _run(self) -> None:
        period = self._period()
        next_t = time.monotonic()
        pending: list[float] = []
        while not self._stop.is_set():
            now = time.monotonic()
            data = self.port.read(max(0.0, min(next_t - now, 0.05)))
            if data:
                self._handle_commands(data)
            if self._stop.is_set():
                break
            now = time.monotonic()
            new_period = self._period()
            if new_period != period:
                period, next_t, pending = new_period, now + new_period, []
            if self._config_mode or self._paused.is_set() or not self.port.is_open:
                next_t = now + period
                continue
            # Emit every frame that is due (catching up after a late wake-up keeps the mean rate).
            due = int((now - next_t) / period) + 1 if now >= next_t else 0
            if due <= 0:
                continue
            due = min(due, 200)
            out = bytearray()
            for k in range(due):
                if self._rate_source is not None:
                    # frame index = its position in the stream (frames_sent counts whole bursts)
                    rate = self._rate_source(self.frames_sent + k)
                else:
                    if not pending:
                        pending = self._rates(_GYRO_BLOCK if period <= 0.01 else 1)
                    rate = pending.pop(0)
                status = 0x00 if self._invalid_left > 0 else 0x04
                self._invalid_left = max(0, self._invalid_left - 1)
                value = self._output.field_value(rate)
                frame = kvh.encode_frame((0.0, 0.0, value), sequence=self._sequence, status=status)
                if self._drop > 0:
                    self._drop -= 1
                else:
                    out += frame
                self._sequence = (self._sequence + 1) % kvh.SEQUENCE_MODULUS
            t_write = time.monotonic()
            if self.schedule_log is not None:
                self.schedule_log.append((self.frames_sent, next_t, period))
            if self.port.write(bytes(out)) and self.write_log is not None:
                self.write_log.extend((self.frames_sent + i, t_write) for i in range(due))
            self.frames_sent += due
            next_t += due * period


class SimInclinometer(_PtyDevice):
    """Jewell DMH inclinometer: answers 0x04 with an angle report, 0x0C sets automatic output."""

    name = "inclinometer"

    def __init__(
        self, world: SimWorld, path: str, *, address: int = 1, auto_code: int = 0
    ) -> None:
        """Create the device (call start()); ``auto_code``: power-up automatic-output code."""
        super().__init__(path)
        self.world = world
        self.address = address
        self._auto_code = auto_code
        self._decoder = jewell.JewellDecoder()
        p = world.params
        self._sim = Inclinometer(p.inclinometer_config(10.0), np.random.default_rng(p.seed + 2))
        self.reports_sent = 0
        self._drop = 0

    def drop_reports(self, n: int = 1) -> None:
        """Fault: the next ``n`` automatic reports are never written (their slots pass)."""
        self._drop += n

    def _report(self) -> bytes:
        r, p = self._sim.read(self.world.up_in_platform())
        roll, pitch = float(r), float(p)
        x_deg, y_deg = jewell.axis_angles_from_tilt(roll, pitch)
        return jewell.encode_angle_report(self.address, x_deg, y_deg, 25.0)

    def _handle(self, msg: jewell.AngleReport | jewell.Message) -> None:
        if not isinstance(msg, jewell.Message) or msg.address not in (self.address, 0xFF):
            return
        if msg.command == jewell.CMD_READ_ANGLES:
            self._send(self._report())
        elif msg.command == jewell.CMD_SET_DATA_MODE and msg.data:
            if msg.data[0] in jewell.DATA_MODE_RATES_HZ:
                self._auto_code = msg.data[0]
            self._send(jewell.encode_message(self.address, msg.command | 0x80, msg.data[:1]))
        elif msg.command == jewell.CMD_SET_ADDRESS and msg.data:
            self.address = msg.data[0]
            self._send(jewell.encode_message(self.address, msg.command | 0x80, msg.data[:1]))

    def _send(self, data: bytes) -> None:
        if not self._paused.is_set() and self.port.write(data):
            self.reports_sent += data[3] == 0x84

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            rate = jewell.DATA_MODE_RATES_HZ.get(self._auto_code, 0.0)
            wait = 0.05 if rate <= 0 else max(0.0, min(next_t - time.monotonic(), 0.05))
            data = self.port.read(wait)
            for msg in self._decoder.feed(data) if data else ():
                self._handle(msg)
            now = time.monotonic()
            if rate > 0 and now >= next_t:
                report = self._report()
                if self._drop > 0:
                    self._drop -= 1
                else:
                    self._send(report)
                # on the device's own schedule: a late wake-up catches up, as the real unit's
                # reports would have left on time (a stall of over a second restarts it)
                next_t = next_t + 1.0 / rate if now - next_t < 1.0 else now + 1.0 / rate
            elif rate <= 0:
                next_t = now


class SimZaberTurntable(_PtyDevice):
    """Zaber ASCII rotary stage controller (device 1, axis 1) driving the SimWorld turntable.

    Commands: ``move abs N``, ``move rel N``, ``get pos``, ``home``, ``stop``, ``estop``, the
    empty command (status), ``warnings`` and ``warnings clear``. Positions in microsteps,
    ``counts_per_rev`` per turn, positive = counter-clockwise. Replies carry a checksum.
    With ``report_stall`` a stalled move raises the FS flag after ``stall_report_after`` s.
    """

    name = "zaber"

    def __init__(
        self,
        world: SimWorld,
        path: str,
        *,
        device: int = 1,
        counts_per_rev: int = 1_536_000,
        report_stall: bool = False,
        stall_report_after: float = 0.5,
    ) -> None:
        """Create the controller (call start())."""
        super().__init__(path)
        self.world = world
        self.device = device
        self.counts_per_rev = counts_per_rev
        self.report_stall = report_stall
        self.stall_report_after = stall_report_after
        self._decoder = zaber.CommandDecoder()
        self._warnings: set[str] = set()
        self._stall_since = math.nan
        self._last_angle = math.nan

    def _counts(self, angle: float) -> int:
        return round(angle / (2 * math.pi) * self.counts_per_rev)

    def _angle(self, counts: int) -> float:
        return counts * 2 * math.pi / self.counts_per_rev

    def _warning(self) -> str:
        for flag in ("FS", "FE", "WR", "NI"):
            if flag in self._warnings:
                return flag
        return "--"

    def _reply(self, cmd: zaber.ZaberCommand, *, ok: bool = True, data: str = "0") -> None:
        _, busy = self.world.turntable_state()
        line = zaber.format_reply(
            self.device,
            cmd.axis,
            flag="OK" if ok else "RJ",
            busy=busy,
            warning=self._warning(),
            data=data,
            message_id=cmd.message_id,
        )
        if not self._paused.is_set():
            self.port.write(line)

    def _move_to(self, cmd: zaber.ZaberCommand, target: float) -> None:
        try:
            self.world.command_turntable(target)
        except DeviceError:
            self._reply(cmd, ok=False, data="BADDATA")
            return
        self._warnings.discard("NI")
        self._stall_since = math.nan
        self._reply(cmd)

    def _handle(self, cmd: zaber.ZaberCommand) -> None:
        if cmd.device not in (0, self.device) or cmd.axis not in (0, 1):
            return
        words = cmd.words
        angle, _ = self.world.turntable_state()
        if words[:2] in (("move", "abs"), ("move", "rel")) and len(words) == 3:
            try:
                counts = int(words[2])
            except ValueError:
                self._reply(cmd, ok=False, data="BADDATA")
                return
            base = self._counts(angle) if words[1] == "rel" else 0
            self._move_to(cmd, self._angle(base + counts))
        elif words == ("get", "pos"):
            self._reply(cmd, data=str(self._counts(angle)))
        elif words == ("home",):
            self._warnings.discard("WR")
            self._move_to(cmd, 0.0)
        elif words in (("stop",), ("estop",)):
            self.world.stop_turntable()
            self._reply(cmd)
        elif words == ():
            self._reply(cmd)
        elif words == ("warnings",):
            flags = sorted(self._warnings)
            self._reply(cmd, data=" ".join([f"{len(flags):02d}", *flags]))
        elif words == ("warnings", "clear"):
            flags = sorted(self._warnings)
            self._warnings.clear()
            self._reply(cmd, data=" ".join([f"{len(flags):02d}", *flags]))
        else:
            self._reply(cmd, ok=False, data="BADCOMMAND")

    def _watch_stall(self) -> None:
        angle, busy = self.world.turntable_state()
        if not self.report_stall or not busy:
            self._stall_since = math.nan
            return
        if angle != self._last_angle:
            self._last_angle, self._stall_since = angle, time.monotonic()
        elif time.monotonic() - self._stall_since > self.stall_report_after:
            self._warnings.add("FS")
            self.world.stop_turntable()

    def _run(self) -> None:
        while not self._stop.is_set():
            data = self.port.read(0.02)
            for cmd in self._decoder.feed(data) if data else ():
                with contextlib.suppress(ProtocolError):
                    self._handle(cmd)
            self._watch_stall()
