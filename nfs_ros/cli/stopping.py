"""Commands that run until stopped (`./nfs bringup`, `./nfs sim`): SIGINT (Ctrl-C) and SIGTERM
(a supervisor's stop) end them through their own clean-up, with no traceback."""

from __future__ import annotations

import signal
import threading
from types import FrameType


def stop_on_signals() -> threading.Event:
    """An event that SIGINT and SIGTERM set (their handlers, from now on)."""
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return stop


def wait_until(stop: threading.Event) -> None:
    """Wait for ``stop``, waking twice a second (signal handlers run in between)."""
    while not stop.wait(0.5):
        pass
