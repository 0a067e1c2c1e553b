"""SerialTransport on loop:// and on a real pty: streaming, writes, vanish and reconnect."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from nfs_ros.errors import TransportError
from nfs_ros.sim.pty_port import PtyPort
from nfs_ros.transport.serial_port import LinkState, SerialConfig, SerialTransport


class Sink:
    def __init__(self) -> None:
        self.data = bytearray()
        self.states: list[tuple[LinkState, str]] = []
        self.cond = threading.Condition()

    def on_data(self, chunk: bytes, t: float) -> None:
        with self.cond:
            self.data += chunk
            self.cond.notify_all()

    def on_state(self, state: LinkState, reason: str) -> None:
        with self.cond:
            self.states.append((state, reason))
            self.cond.notify_all()

    def wait_for(self, predicate: Callable[[], bool], timeout: float = 5.0) -> bool:
        with self.cond:
            return self.cond.wait_for(predicate, timeout)


def test_config_refuses_nonsense() -> None:
    with pytest.raises(TransportError):
        SerialConfig(port="")
    with pytest.raises(TransportError):
        SerialConfig(port="loop://", read_timeout=float("nan"))
    for bad in (-0.001, 0.051, float("nan")):
        with pytest.raises(TransportError, match="batch_interval"):
            SerialConfig(port="loop://", batch_interval=bad)


def test_open_failure_is_a_transport_error_with_the_reason(tmp_path: Path) -> None:
    t = SerialTransport(SerialConfig(port=str(tmp_path / "nope")), lambda d, t: None)
    with pytest.raises(TransportError, match="cannot open"):
        t.open()


def test_write_when_closed_raises() -> None:
    t = SerialTransport(SerialConfig(port="loop://"), lambda d, t: None)
    with pytest.raises(TransportError, match="not open"):
        t.write(b"x")


def test_loop_url_round_trip_and_counters() -> None:
    sink = Sink()
    with SerialTransport(SerialConfig(port="loop://"), sink.on_data, sink.on_state) as t:
        t.start()
        payload = bytes(range(256)) * 12  # loop:// buffers 4096 bytes
        t.write(payload)
        assert sink.wait_for(lambda: len(sink.data) >= len(payload))
        assert bytes(sink.data) == payload
        stats = t.stats()
        assert stats.bytes_read == len(payload) == stats.bytes_written
        assert stats.opens == 1 and stats.reconnects == 0
    assert sink.states[0][0] is LinkState.CONNECTED and sink.states[-1][0] is LinkState.CLOSED


def test_pty_stream_survives_vanish_and_reconnects(tmp_path: Path) -> None:
    port = PtyPort(str(tmp_path / "dev"))
    sink = Sink()
    reconnected = threading.Event()
    cfg = SerialConfig(port=port.path, read_timeout=0.02, reconnect_min=0.02, reconnect_max=0.1)
    t = SerialTransport(cfg, sink.on_data, sink.on_state, on_connect=lambda _: reconnected.set())
    t.open()
    t.start()
    try:
        assert port.write(b"before")
        assert sink.wait_for(lambda: bytes(sink.data) == b"before")
        # the driver's writes reach the device side
        t.write(b"=config,1\r\n")
        got = b""
        deadline = time.monotonic() + 5
        while not got.endswith(b"\r\n") and time.monotonic() < deadline:
            got += port.read(0.1)
        assert got == b"=config,1\r\n"

        port.vanish()
        assert sink.wait_for(lambda: any(s is LinkState.RECONNECTING for s, _ in sink.states))
        time.sleep(0.2)  # several failed reopen attempts while the port is gone
        assert t.stats().failed_opens >= 1
        port.restore()
        assert reconnected.wait(5.0)
        assert port.write(b"after")
        assert sink.wait_for(lambda: bytes(sink.data).endswith(b"after"))
        stats = t.stats()
        assert stats.reconnects == 1 and stats.disconnects == 1
        assert "vanished" in stats.last_error or "cannot open" in stats.last_error
    finally:
        t.close()
        port.close()


@pytest.mark.parametrize("batch_interval", [0.0, 0.005])
def test_reader_drains_the_pty_while_the_consumer_is_blocked(
    tmp_path: Path, batch_interval: float
) -> None:
    """A consumer stuck far longer than the pty buffer lasts loses nothing: the reader keeps
    reading into the queue, the device never finds the pty full for long, and the queued chunks
    are delivered in order, joined."""
    port = PtyPort(str(tmp_path / "dev"))
    gate = threading.Event()
    sink = Sink()

    def on_data(chunk: bytes, t: float) -> None:
        gate.wait(30.0)
        sink.on_data(chunk, t)

    cfg = SerialConfig(port=port.path, batch_interval=batch_interval)
    payload = bytes(i % 251 for i in range(200_000))  # ~50 pty buffers
    with SerialTransport(cfg, on_data) as t:
        t.start()
        for i in range(0, len(payload), 1000):
            assert port.write(payload[i : i + 1000], max_block=5.0)
        assert port.dropped_bytes == 0
        gate.set()
        assert sink.wait_for(lambda: len(sink.data) >= len(payload), timeout=10.0)
        stats = t.stats()
    port.close()
    assert bytes(sink.data) == payload
    assert stats.bytes_read == len(payload)
    assert stats.max_queued > 1 and stats.dispatches < stats.chunks
