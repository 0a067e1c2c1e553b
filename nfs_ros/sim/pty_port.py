"""A pseudo-terminal that plays a device's serial port, with a stable path and fault injection.

The simulated device owns the master side; the driver opens ``path``, a symlink to the slave
(``/dev/pts/N``), exactly as it would open ``/dev/ttyUSB0``. ``vanish()`` closes the pty (the
driver's reads fail, the symlink disappears, as when a USB adapter is unplugged); ``restore()``
creates a new pty and points the symlink at it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import threading
import time
import tty

from nfs_ros.errors import TransportError


class PtyPort:
    """Master side of a pty exposed at a fixed symlink path."""

    def __init__(self, path: str) -> None:
        """Create the pty and the symlink ``path`` (replacing a stale one).

        Raises:
            TransportError: the pty or the symlink cannot be created.
        """
        self.path = path
        self._lock = threading.Lock()
        self._master = -1
        self._slave = -1
        self.dropped_bytes = 0
        self.blocked_writes = 0
        self.max_block_s = 0.0
        self.restore()

    @property
    def is_open(self) -> bool:
        """False between vanish() and restore()."""
        return self._master >= 0

    @property
    def slave_name(self) -> str:
        """The /dev/pts/N the symlink points at (empty while vanished)."""
        return os.ttyname(self._slave) if self._slave >= 0 else ""

    def restore(self) -> None:
        """(Re)create the pty and point the symlink at it."""
        with self._lock:
            if self._master >= 0:
                return
            try:
                master, slave = os.openpty()
                tty.setraw(master)
                tty.setraw(slave)  # no echo or line editing on the driver's side either
                os.set_blocking(master, False)
                tmp = f"{self.path}.tmp{os.getpid()}"
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
                os.symlink(os.ttyname(slave), tmp)
                os.replace(tmp, self.path)
            except OSError as exc:
                raise TransportError(f"cannot create a pty at {self.path}: {exc}") from exc
            # The device keeps its own slave fd so the pty lives before the driver opens it.
            self._master, self._slave = master, slave

    def vanish(self) -> None:
        """Close the pty and remove the symlink: the port is gone."""
        with self._lock:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path)
            for fd in (self._master, self._slave):
                if fd >= 0:
                    os.close(fd)
            self._master = self._slave = -1

    close = vanish

    def write(self, data: bytes, max_block: float = 0.01) -> bool:
        """Write ``data``; False when the port is vanished.

        Like a UART nobody drains, a full pty buffer does not stop the device: after waiting up to
        ``max_block`` s the rest is dropped and counted in ``dropped_bytes``. Every write that
        found the buffer full counts in ``blocked_writes``, its wait in ``max_block_s``.
        """
        view = memoryview(data)
        t0 = time.monotonic()
        deadline = t0 + max_block
        blocked = False
        while view:
            with self._lock:
                fd = self._master
                if fd < 0:
                    return False
                try:
                    n = os.write(fd, view)
                except BlockingIOError:
                    n = 0
                except OSError as exc:
                    if exc.errno in (errno.EIO, errno.EBADF):
                        return False
                    raise
            view = view[n:]
            if view:
                now = time.monotonic()
                if not blocked:
                    blocked = True
                    self.blocked_writes += 1
                self.max_block_s = max(self.max_block_s, now - t0)
                left = deadline - now
                if left <= 0:
                    self.dropped_bytes += len(view)
                    return True
                select.select([], [fd], [], left)
        if blocked:
            self.max_block_s = max(self.max_block_s, time.monotonic() - t0)
        return True

    def read(self, timeout: float) -> bytes:
        """Bytes the driver wrote, waiting up to ``timeout`` s (b"" if none or vanished)."""
        fd = self._master
        if fd < 0:
            return b""
        try:
            ready, _, _ = select.select([fd], [], [], timeout)
        except (OSError, ValueError):
            return b""
        if not ready:
            return b""
        with self._lock:
            if self._master != fd:
                return b""
            try:
                return os.read(fd, 4096)
            except (BlockingIOError, OSError):
                return b""
