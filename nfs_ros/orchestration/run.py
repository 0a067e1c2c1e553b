"""One fix in progress (FixRun) and the arrival statistics of an input stream (StreamStats)."""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.types import JOINT_UNKNOWN
from nfs_ros.orchestration.requests import FixRequest

#: s over which a stream's arrival rate is judged (diagnostics and the gyro-rate guard)
RATE_HORIZON = 5.0


@dataclass
class StreamStats:
    """Arrival statistics of one input topic (for guards and diagnostics).

    ``rate_hz`` is the stream's sample rate over the last RATE_HORIZON s on the samples' own
    clock (their stamps, where the caller gives them; else arrival times). A lossless stream
    that a starved driver or intake delivered late and then caught up read 742-867 Hz of
    1 kHz over arrival windows of 1-5 s, which tripped the gyro-rate guard (meant for a device
    set to the wrong data rate) of fixes that lost no sample.
    """

    count: int = 0
    last_arrival: float = -math.inf  # monotonic s
    window_count: int = 0
    rate_hz: float = 0.0
    decode_errors: int = 0
    #: messages the publisher sent that never arrived (DDS sequence-number gaps, intake.py)
    lost_in_transport: int = 0
    #: the samples' clock (stamp s, or arrival s) at the newest sample and at the window start
    clock: float = math.nan
    window_start: float = math.nan
    #: (clock at start, samples) of the last windows
    windows: deque[tuple[float, int]] = field(default_factory=deque)

    def arrived(self, now: float, count: int = 1, stamp: float | None = None) -> None:
        """``count`` samples arrived at monotonic ``now``; ``stamp``: the newest one's stamp."""
        self.count += count
        self.last_arrival = now
        self.clock = now if stamp is None else stamp
        if math.isnan(self.window_start):  # the first samples only start the clock
            self.window_start = self.clock
            return
        self.window_count += count

    def roll_window(self, now: float) -> None:
        """End the current window (the diagnostics period) and update ``rate_hz``."""
        if not self.clock > self.window_start:  # nothing new (or a stamp went back)
            return
        self.windows.append((self.window_start, self.window_count))
        while len(self.windows) > 1 and self.clock - self.windows[1][0] >= RATE_HORIZON:
            self.windows.popleft()
        span = self.clock - self.windows[0][0]
        self.rate_hz = sum(count for _, count in self.windows) / span
        self.window_start, self.window_count = self.clock, 0

    def silent_for(self, now: float) -> float:
        return now - self.last_arrival


class Recorder(Protocol):
    """What a run needs of its bag (nfs_ros.bag.recorder.BagRecorder)."""

    def write(self, topic: str, data: bytes, log_time_ns: int) -> None: ...

    def write_many(self, topic: str, messages: list[bytes], log_time_ns: int) -> None: ...


class FixRun:
    """State of one fix in progress: its segmenter (which cuts disturbed spans out of the
    dwells, nfs_ros/core/guards.py) and recorder.

    Fed from the stream callbacks (intake thread) and read by the sequence coroutine, both under
    ``lock``.
    """

    def __init__(
        self, config: OrchestratorConfig, request: FixRequest, recorder: Any = None
    ) -> None:
        self.lock = threading.Lock()
        self.config = config
        self.request = request
        self.segmenter = DwellSegmenter.for_config(config)
        self.recorder = recorder  # None once closed (or when not recording)
        self.freeze_stamp: float | None = None  # no raw sample stamped later is recorded
        self.failure: str | None = None  # set by a data callback, raised by the sequence
        self.measuring_from: float | None = None  # where the planned dwell under way counts
        self.max_tilt = 0.0
        self.started = time.monotonic()
        self.stop_reason = ""  # what ended the measuring (core.demand.STOP_*), once it ended
        #: stamp where the dwell before the next move holds its plan (Rotate hold_until)
        self.hold_until: float | None = None
        #: the first joint state stamped at or after this ends the last dwell (freeze_stamp)
        self.end_at: float | None = None
        # joint states kept from the segmenter and the bag while a stop is confirmed (None: fed
        # at once): (stamp, angle, the message to record as (topic, data, log_time_ns) or None,
        # motion as core.types.joint_motion)
        self.held_joints: list[tuple[float, float, tuple[str, bytes, int] | None, int]] | None = (
            None
        )

    def record(self, topic: str, data: bytes, stamp: float, log_time_ns: int) -> None:
        if self.recorder is not None and (self.freeze_stamp is None or stamp <= self.freeze_stamp):
            self.recorder.write(topic, data, log_time_ns)

    def record_many(
        self, topic: str, batch: list[bytes], stamps: np.ndarray, log_time_ns: int
    ) -> None:
        """:meth:`record` of each message of a batch (stamps in s), in one call."""
        if self.recorder is None:
            return
        if self.freeze_stamp is not None:
            batch = [data for data, t in zip(batch, stamps, strict=True) if t <= self.freeze_stamp]
        self.recorder.write_many(topic, batch, log_time_ns)

    def fail(self, reason: str) -> None:
        """Remember the first failure a data callback saw (the sequence raises it)."""
        self.failure = self.failure or reason

    def on_rates(self, t: np.ndarray, rate: np.ndarray, sample_variance: np.ndarray) -> None:
        """Gyro samples (``sample_variance``, the driver's, is not needed: the segmenter's
        disturbance test takes the scatter from the samples)."""
        self.segmenter.feed_rates(t, rate)

    def on_tilt(self, t: float, roll: float, pitch: float) -> None:
        self.segmenter.feed_tilt(t, roll, pitch)
        self.max_tilt = max(self.max_tilt, abs(roll), abs(pitch))

    def on_joint(
        self,
        t: float,
        angle: float,
        message: tuple[str, bytes, int] | None = None,
        motion: int = JOINT_UNKNOWN,
    ) -> None:
        """A joint state, the message to record for it (topic, data, log_time_ns) and what its
        velocity says of the controller (core.types.joint_motion)."""
        if self.freeze_stamp is not None:  # the last dwell is over: later moves are not ours
            return
        if self.held_joints is not None:
            self.held_joints.append((t, angle, message, motion))
            return
        if message is not None:
            self.record(message[0], message[1], t, message[2])
        self.segmenter.feed_joint(t, angle, motion)
        if self.end_at is not None and t >= self.end_at:
            self.freeze_stamp = t  # the last dwell ends on the first state at or after end_at

    def hold_joints(self) -> None:
        """Keep joint states from the segmenter and the bag: the open dwell counts no sample
        stamped past the latest one fed, so a look once the streams have passed it sees what the
        dwell will hold if it ends there, and so does a replay of the bag if it ends there (call
        under ``lock``)."""
        if self.held_joints is None:
            self.held_joints = []

    def release_joints(self) -> None:
        """Record and feed the joint states held (call under ``lock``)."""
        held, self.held_joints = self.held_joints, None
        for t, _angle, message, _motion in held or []:
            if message is not None:
                self.record(message[0], message[1], t, message[2])
        if held:
            stamps, angles, _, motions = zip(*held, strict=True)
            self.segmenter.feed_joints(stamps, angles, motions)
