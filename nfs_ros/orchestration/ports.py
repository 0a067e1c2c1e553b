"""The ports the fix sequence runs over: the turntable, the device streams, the status.

The fix's steps (steps.py, sequence.py) know nothing of ROS; the node implements these with a
service client, subscriptions and publishers (turntable.py, streams.py, outputs.py), and a
simulator or a test can implement them with plain Python.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import IntEnum
from typing import Protocol

from nfs_ros.orchestration.run import StreamStats


class Phase(IntEnum):
    """Where a fix is; the values are nfs_interfaces/msg/NorthFinderStatus's STATE_*."""

    IDLE = 0
    ROTATING = 1
    SETTLING = 2
    MEASURING = 3
    SOLVING = 4
    DONE = 5
    FAILED = 6
    WAITING = 7  # for the device streams (start-up): idle but not ready, or a request waits
    DISTURBED = 8  # measuring: a disturbed span was cut out, the dwell is extended

    @property
    def label(self) -> str:
        """The `state_name` of NorthFinderStatus: idle, rotating, ..., "disturbed, extending"."""
        return "disturbed, extending" if self is Phase.DISTURBED else self.name.lower()


class Feedback(Protocol):
    """Per-request progress report: phase name, position index, position count, progress 0..1,
    and the predicted 1σ of a fix on demand (deg; NaN when none)."""

    def __call__(
        self, phase: str, index: int, count: int, progress: float, sigma_deg: float = ..., /
    ) -> None: ...


class TurntablePort(Protocol):
    """Moves the turntable and says where it is."""

    def available(self) -> bool:
        """Whether a move can be commanded now."""
        ...

    def angle(self) -> float | None:
        """The latest reported turntable angle (rad), None before the first."""
        ...

    async def rotate_to(
        self,
        angle: float,
        timeout: float,
        abort: Callable[[], str] | None = None,
        hold_until: float | None = None,
    ) -> float:
        """Move to ``angle`` (rad, absolute); the encoder angle reached.

        ``abort`` is asked while the table moves: a reason ('' = go on) stops the stage at
        once (its stop command) and ends the move with that reason. ``hold_until`` (s, a stamp
        on the streams' clock): the table stays still until then, and its last still joint
        state before the move is stamped at or after it (the dwell before the move ends there).

        Raises:
            FixAbortedError: the move failed, was aborted, or did not answer within
                ``timeout`` (+ margin).
        """
        ...


    def hold_in_place(self, angle: float, hold_until: float) -> None:
        """Ask for a still joint state stamped at or after ``hold_until`` (s, on the streams'
        clock), the table held where it stands at ``angle`` (rad, its own latest angle: a rotate
        there, no move); the answer is not waited for (the joint state is what counts)."""
        ...


class StreamsPort(Protocol):
    """The device streams as the sequence sees them, and the pace it looks at them."""

    def stats(self, name: str) -> StreamStats:
        """Arrival statistics of "gyro", "tilt" or "joint"."""
        ...

    def navsat_latitude(self) -> float | None:
        """The latest valid NavSatFix latitude (rad), None when none arrived."""
        ...

    async def tick(self, within: float | None = None) -> None:
        """Wait a short while (the node's 10 Hz tick, or ``within`` s if sooner: something the
        caller waits for is due then) for data to arrive."""
        ...


class StatusPort(Protocol):
    """Where the sequence reports its phase (the `status` topic)."""

    def report(
        self,
        phase: Phase,
        *,
        progress: float = 0.0,
        index: int = 0,
        count: int = 0,
        scheme: str | None = None,
        failure: str | None = None,
    ) -> None:
        """The fix is now in ``phase``."""
        ...
