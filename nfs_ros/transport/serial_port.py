"""The one serial transport: pyserial's ``serial_for_url`` with a reader thread and reconnection.

Works with device paths (``/dev/ttyUSB0``, a pty slave, a symlink to either) and pyserial URLs
(``socket://host:port``, ``loop://``). Two threads: the reader only reads (large reads, a time
stamp, a queue put) so the kernel's small tty buffer (a pty holds about 4 kB, 0.1 s of a 1 kHz
gyro) is drained even while the owner is busy; the dispatcher hands the queued chunks, joined
into one when several are waiting, to the data callback with the arrival time of the newest.
When the device vanishes (read error, EOF on a closed pty) the reader closes the port and reopens
it with exponential backoff, telling the owner through a state callback. No rclpy here.
"""

from __future__ import annotations

import contextlib
import enum
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import serial

from nfs_ros.errors import TransportError

DataCallback = Callable[[bytes, float], None]


class LinkState(enum.Enum):
    """Where the link is."""

    CLOSED = "closed"
    CONNECTED = "connected"
    RECONNECTING = "reconnecting"


StateCallback = Callable[[LinkState, str], None]


@dataclass(frozen=True, slots=True)
class SerialConfig:
    """How to open and watch the port.

    Attributes:
        port: device path or pyserial URL.
        baud: line rate (ignored by ptys and sockets).
        read_timeout: s, longest a read blocks (bounds how fast stop() returns).
        reconnect_min: s, first wait before reopening a vanished port.
        reconnect_max: s, the backoff doubles up to this.
        chunk_size: most bytes handed over per callback.
        batch_interval: s, least time between two reads. A fast stream then arrives in fewer,
            larger chunks (fewer thread wake-ups, like a USB adapter's latency timer); keep it
            well below the time the kernel's buffer lasts (a pty holds about 4 kB).
    """

    port: str
    baud: int = 921600
    read_timeout: float = 0.05
    reconnect_min: float = 0.1
    reconnect_max: float = 5.0
    chunk_size: int = 65536
    batch_interval: float = 0.0

    def __post_init__(self) -> None:
        if not self.port:
            raise TransportError("serial port is empty")
        if self.baud <= 0:
            raise TransportError(f"baud {self.baud} must be > 0")
        for name in ("read_timeout", "reconnect_min", "reconnect_max"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise TransportError(f"{name} {value} must be finite and > 0")
        if not 0.0 <= self.batch_interval <= 0.05:
            raise TransportError(f"batch_interval {self.batch_interval} must be in [0, 0.05] s")
        if self.reconnect_max < self.reconnect_min:
            raise TransportError("reconnect_max must be >= reconnect_min")


@dataclass
class TransportStats:
    """Counters, updated by the reader thread (read them as a snapshot via SerialTransport.stats).

    Attributes:
        bytes_read: total bytes received.
        bytes_written: total bytes sent.
        chunks: reads that returned data.
        dispatches: data callbacks made (queued chunks are joined).
        max_queued: most chunks that waited for the dispatcher at once.
        opens: successful opens (the first one included).
        reconnects: successful reopens after the port vanished.
        disconnects: times the port vanished or failed while open.
        failed_opens: reopen attempts that failed.
        last_data: monotonic time of the last chunk (nan before any).
        last_error: text of the last error ('' if none).
    """

    bytes_read: int = 0
    bytes_written: int = 0
    chunks: int = 0
    dispatches: int = 0
    max_queued: int = 0
    opens: int = 0
    reconnects: int = 0
    disconnects: int = 0
    failed_opens: int = 0
    last_data: float = math.nan
    last_error: str = ""


class SerialTransport:
    """A serial link with a reader thread.

    Typical use: ``open()`` (raises TransportError with the reason), ``start()`` to stream to
    ``on_data``, ``write()`` for commands, ``close()``. Usable as a context manager.
    """

    def __init__(
        self,
        config: SerialConfig,
        on_data: DataCallback,
        on_state: StateCallback | None = None,
        on_connect: Callable[[SerialTransport], None] | None = None,
    ) -> None:
        """Create the transport (nothing is opened yet).

        Args:
            config: port settings.
            on_data: called from the dispatcher thread with (bytes, monotonic arrival time of
                the newest of them).
            on_state: called on every state change with (state, reason).
            on_connect: called after each successful reopen (e.g. to re-send configuration).
        """
        self._config = config
        self._on_data = on_data
        self._on_state = on_state
        self._on_connect = on_connect
        self._serial: serial.SerialBase | None = None
        self._lock = threading.Lock()  # guards _serial for write/close against the reader
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._dispatcher: threading.Thread | None = None
        self._queue: queue.SimpleQueue[tuple[bytes, float] | None] = queue.SimpleQueue()
        self._stats = TransportStats()
        self._state = LinkState.CLOSED

    @property
    def config(self) -> SerialConfig:
        """The configuration (read-only)."""
        return self._config

    @property
    def state(self) -> LinkState:
        """Current link state."""
        return self._state

    def stats(self) -> TransportStats:
        """A copy of the counters."""
        with self._lock:
            s = self._stats
            return TransportStats(**{k: getattr(s, k) for k in s.__dataclass_fields__})

    def _set_state(self, state: LinkState, reason: str) -> None:
        self._state = state
        if self._on_state is not None:
            self._on_state(state, reason)

    def _open_port(self) -> serial.SerialBase:
        cfg = self._config
        try:
            port = serial.serial_for_url(
                cfg.port, baudrate=cfg.baud, timeout=cfg.read_timeout, write_timeout=1.0
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise TransportError(f"cannot open {cfg.port} at {cfg.baud} baud: {exc}") from exc
        # Bytes queued before we opened are stale: their arrival times would be wrong.
        with contextlib.suppress(serial.SerialException, OSError, NotImplementedError):
            port.reset_input_buffer()
        return port

    def open(self) -> None:
        """Open the port now (the driver's configure step).

        Raises:
            TransportError: the port cannot be opened, with the reason.
        """
        if self._serial is not None:
            return
        port = self._open_port()
        with self._lock:
            self._serial = port
            self._stats.opens += 1
        self._set_state(LinkState.CONNECTED, f"opened {self._config.port}")

    def start(self) -> None:
        """Start the reader and dispatcher threads (the port must be open, or it is reopened)."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._queue = queue.SimpleQueue()
        self._dispatcher = threading.Thread(
            target=self._dispatch, name=f"serial-dispatch:{self._config.port}", daemon=True
        )
        self._dispatcher.start()
        self._thread = threading.Thread(
            target=self._run, name=f"serial-reader:{self._config.port}", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Stop the threads (chunks already read are still delivered); the port stays open."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0 + self._config.reconnect_max)
            self._thread = None
        if self._dispatcher is not None:
            self._queue.put(None)
            self._dispatcher.join(timeout=5.0)
            self._dispatcher = None

    def close(self) -> None:
        """Stop the reader and close the port."""
        self.stop()
        with self._lock:
            port, self._serial = self._serial, None
        if port is not None:
            port.close()
        if self._state is not LinkState.CLOSED:
            self._set_state(LinkState.CLOSED, "closed")

    def __enter__(self) -> SerialTransport:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, data: bytes) -> None:
        """Send bytes.

        Raises:
            TransportError: the port is not open or the write failed.
        """
        with self._lock:
            port = self._serial
            if port is None:
                raise TransportError(f"{self._config.port} is not open")
            try:
                port.write(data)
                port.flush()
            except (serial.SerialException, OSError) as exc:
                raise TransportError(f"write to {self._config.port} failed: {exc}") from exc
            self._stats.bytes_written += len(data)

    # ---- reader and dispatcher threads ----

    def _dispatch(self) -> None:
        get, limit = self._queue.get, self._config.chunk_size
        while True:
            item = get()
            if item is None:
                return
            data, t = item
            queued = 1
            while len(data) < limit and not self._queue.empty():
                more = self._queue.get_nowait()
                if more is None:
                    self._deliver(data, t, queued)
                    return
                data, t, queued = data + more[0], more[1], queued + 1
            self._deliver(data, t, queued)

    def _deliver(self, data: bytes, t: float, queued: int) -> None:
        with self._lock:
            self._stats.dispatches += 1
            self._stats.max_queued = max(self._stats.max_queued, queued)
        self._on_data(data, t)

    def _run(self) -> None:
        put, sleep = self._queue.put, time.sleep
        batch, chunk_size = self._config.batch_interval, self._config.chunk_size
        backoff = self._config.reconnect_min
        while not self._stop.is_set():
            port = self._serial
            if port is None:
                if self._stop.wait(backoff):
                    break
                if self._reopen():
                    backoff = self._config.reconnect_min
                else:
                    backoff = min(2.0 * backoff, self._config.reconnect_max)
                continue
            try:
                waiting = port.in_waiting
                if waiting:
                    data = port.read(min(waiting, chunk_size))
                else:
                    data = port.read(1)  # blocks up to read_timeout
                    if data and (waiting := port.in_waiting):
                        data += port.read(min(waiting, chunk_size))
            except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
                # TypeError/AttributeError: pyserial's fd was closed under it by close().
                if self._stop.is_set():
                    break
                self._lost(f"{self._config.port} vanished: {exc}")
                continue
            if data:
                now = time.monotonic()
                with self._lock:
                    self._stats.bytes_read += len(data)
                    self._stats.chunks += 1
                    self._stats.last_data = now
                put((data, now))
                if batch:
                    sleep(batch)

    def _lost(self, reason: str) -> None:
        with self._lock:
            port, self._serial = self._serial, None
            self._stats.disconnects += 1
            self._stats.last_error = reason
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()
        self._set_state(LinkState.RECONNECTING, reason)

    def _reopen(self) -> bool:
        try:
            port = self._open_port()
        except TransportError as exc:
            with self._lock:
                self._stats.failed_opens += 1
                self._stats.last_error = str(exc)
            return False
        with self._lock:
            self._serial = port
            self._stats.opens += 1
            self._stats.reconnects += 1
        self._set_state(LinkState.CONNECTED, f"reopened {self._config.port}")
        if self._on_connect is not None:
            try:
                self._on_connect(self)
            except TransportError as exc:
                self._lost(f"reconfiguration after reopen failed: {exc}")
                return False
        return True
