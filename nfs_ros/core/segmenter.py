"""Dwells found from the turntable angle: one rule for the live orchestrator and for replay.

A stationary segment is a run of turntable joint states whose angle stays within ``tolerance`` of
the segment's first angle. It starts at the stamp t_s of its first joint state and ends at the
stamp t_e of its last one. Its dwell is every gyro (and tilt) sample stamped in [t_c, t_e], where
t_c is where the data say the platform has settled (:class:`SettleTest`: the rate shows no more
ringing than white noise would), and at the latest t_s + settle_time (an upper bound). Because
live and replay feed this same class with the same stamped messages, a bag recorded by the
orchestrator replays to the same dwells and the same fix.

Samples may arrive before the joint state that covers them (different topics, different
latencies): they wait in a bounded queue. A closed segment becomes a Dwell once the gyro stream
(and the tilt stream, once one was seen) has passed its end, so late samples are never lost.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from nfs_ros.core.accumulator import DwellAccumulator
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.stamps import StampCheck
from nfs_ros.core.types import Dwell
from nfs_ros.errors import EstimationError


class SegmentationError(EstimationError):
    """The streams cannot be segmented (samples pile up with no joint state covering them)."""


#: Settle test: blocks of this many seconds of gyro samples ...
SETTLE_BLOCK_S = 0.05
#: ... this many consecutive blocks tested together (0.4 s) ...
SETTLE_BLOCKS = 8
#: ... passing when the variance of their means is below this many times what white noise of the
#: blocks' own scatter gives: F(7, ~400) at 0.95, so a stationary window passes 19 times in 20 (a
#: miss costs one block, 50 ms) and a ringing must be well inside the noise to pass.
SETTLE_F_LIMIT = 2.0
#: Fewer samples per block than this: no test (the upper bound settle_time decides).
SETTLE_MIN_BLOCK_SAMPLES = 4


class SettleTest:
    """Has the platform settled after a stop? A test on the gyro samples themselves.

    After a move the stage rings: the rate about the sensitive axis oscillates and decays. White
    noise alone makes the means of consecutive short blocks scatter by the within-block scatter
    over √n; a ringing (or any motion slower than a block) makes them scatter more. The test
    passes at the end of the first window of SETTLE_BLOCKS blocks whose block-mean variance is
    below SETTLE_F_LIMIT times the white-noise value, and the dwell counts from that window's
    start (its samples were tested stationary). A platform that never passes is taken as settled
    at the upper bound t_s + settle_time, as before.
    """

    def __init__(self, t_start: float, bound: float) -> None:
        """A test for a segment that started at ``t_start``, settled at ``bound`` at the latest."""
        self.t_start = t_start
        self.bound = bound
        self.settled_at: float | None = None if bound > t_start else bound
        self._blocks: list[tuple[int, float, float]] = []  # (n, sum, sum of squares)
        self._block = -1

    def offer(self, t: np.ndarray, rate: np.ndarray) -> None:
        """Samples of the segment, in stamp order, while not settled."""
        if self.settled_at is not None or t.size == 0:
            return
        beyond = t >= self.bound
        if beyond.any():
            t, rate = t[~beyond], rate[~beyond]
        index = np.floor((t - self.t_start) / SETTLE_BLOCK_S).astype(np.int64)
        for b in np.unique(index):
            r = rate[index == b]
            self._close_blocks_before(int(b))
            if self.settled_at is not None:
                return
            n, s1, s2 = self._blocks[-1] if self._blocks and self._block == b else (0, 0.0, 0.0)
            entry = (n + r.size, s1 + float(r.sum()), s2 + float(np.dot(r, r)))
            if self._blocks and self._block == b:
                self._blocks[-1] = entry
            else:
                self._blocks.append(entry)
                self._block = int(b)
        if beyond.any():
            self.settled_at = self.bound

    def _close_blocks_before(self, b: int) -> None:
        """A sample of block ``b`` arrived: the blocks before it are complete; test them."""
        if not self._blocks or self._block >= b:
            return
        window = self._blocks[-SETTLE_BLOCKS:]
        if self._block + 1 != b or len(window) < SETTLE_BLOCKS:
            if self._block + 1 != b:  # a gap in the gyro stream: start the window afresh
                self._blocks = []
            return
        n = np.array([w[0] for w in window], dtype=float)
        if n.min() < SETTLE_MIN_BLOCK_SAMPLES:
            return
        means = np.array([w[1] for w in window]) / n
        within = (np.array([w[2] for w in window]) - n * means**2).sum() / (n - 1).sum()
        if within <= 0.0:
            return
        spread = float(np.var(means, ddof=1)) * float(np.mean(n))
        if spread < SETTLE_F_LIMIT * within:
            first = self._block - SETTLE_BLOCKS + 1
            self.settled_at = self.t_start + first * SETTLE_BLOCK_S


@dataclass
class _Segment:
    t_start: float
    t_end: float  # stamp of the latest joint state in the segment
    angle: float
    settle_time: float = 0.0  # upper bound of the settling, s
    closed: bool = False
    first_sample: float = math.nan  # stamps of the first and last gyro sample counted
    last_sample: float = math.nan
    accumulator: DwellAccumulator = field(init=False)
    settle: SettleTest = field(init=False)
    # samples (gyro t, rate; tilt t, roll, pitch) held until the settle test decides
    _held: list[tuple[np.ndarray, np.ndarray]] = field(init=False, default_factory=list)
    _held_tilt: list[tuple[float, float, float]] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.accumulator = DwellAccumulator(self.angle)
        self.settle = SettleTest(self.t_start, self.t_start + self.settle_time)

    @property
    def settled_at(self) -> float | None:
        return self.settle.settled_at

    def offer_rates(self, t: np.ndarray, rate: np.ndarray) -> None:
        """Samples stamped in the segment, in order: counted once the platform has settled."""
        if self.settle.settled_at is None:
            self.settle.offer(t, rate)
            if self.settle.settled_at is None:
                self._held.append((t, rate))
                return
            self._release()
        at = self.settle.settled_at
        assert at is not None
        if t.size and t[0] < at:
            keep = t >= at
            t, rate = t[keep], rate[keep]
        if t.size:
            self.add_many(t, rate)

    def offer_tilt(self, t: float, roll: float, pitch: float) -> None:
        """A tilt sample stamped in the segment: counted from where the gyro says settled."""
        at = self.settle.settled_at
        if at is None:
            self._held_tilt.append((t, roll, pitch))
        elif t >= at:
            self.accumulator.add_tilt(roll, pitch)

    def _release(self) -> None:
        """The settle test passed: count what was held from the settling point on."""
        held, self._held = self._held, []
        held_tilt, self._held_tilt = self._held_tilt, []
        for t, rate in held:
            self.offer_rates(t, rate)
        for sample in held_tilt:
            self.offer_tilt(*sample)

    def settle_now(self) -> None:
        """No more samples (the segment ends): settled at the bound if not yet decided."""
        if self.settle.settled_at is None:
            self.settle.settled_at = self.settle.bound
            self._release()

    def add(self, t: float, rate: float) -> None:
        if self.accumulator.count == 0:
            self.first_sample = t
        self.last_sample = t
        self.accumulator.add(t, rate)

    def add_many(self, t: np.ndarray, rate: np.ndarray) -> None:
        if self.accumulator.count == 0:
            self.first_sample = float(t[0])
        self.last_sample = float(t[-1])
        self.accumulator.add_many(t, rate)


class DwellSegmenter:
    """Streaming dwell segmentation of joint states, gyro rates and tilt samples."""

    def __init__(
        self,
        *,
        settle_time: float,
        tolerance: float = 1e-5,
        min_dwell: float = 1.0,
        max_pending: int = 200_000,
        arw_floor: float = 0.0,
        stamp_gap: float = math.inf,
        settle_from_data: bool = False,
    ) -> None:
        """Start with no data.

        Args:
            settle_time: s after a segment starts before its samples count (with
                ``settle_from_data``: at the latest).
            tolerance: rad; a joint state further than this from the segment's first angle
                starts a new segment.
            min_dwell: s; segments with a shorter dwell are moves or pauses, not dwells.
            max_pending: samples allowed to wait for a covering joint state.
            arw_floor: configured ARW (rad/√s), floor of each dwell's noise estimate (the
                drifting bias is the estimator's, counted once there).
            stamp_gap: s; a longer step between a stream's stamps is a gap. Samples stamped
                before their stream's latest are dropped (nfs_ros/core/stamps.py, ``stamps``).
            settle_from_data: samples count from where :class:`SettleTest` finds the gyro
                settled (never later than settle_time).
        """
        for name, value in (("settle_time", settle_time), ("tolerance", tolerance)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self.settle_time = float(settle_time)
        self.settle_from_data = bool(settle_from_data)
        self.tolerance = float(tolerance)
        self.min_dwell = float(min_dwell)
        self.max_pending = int(max_pending)
        self._arw_floor = float(arw_floor)
        self._segments: deque[_Segment] = deque()  # not yet turned into dwells
        self._pending_rates: deque[tuple[float, float]] = deque()
        self._pending_tilt: deque[tuple[float, float, float]] = deque()
        self._latest_joint: float | None = None
        self._latest_rate = -math.inf
        self._latest_tilt: float | None = None  # None: no tilt stream seen
        self._dwells: list[Dwell] = []
        self._skipped: list[str] = []
        self._closed = False
        self.stamps = StampCheck(stamp_gap)

    @classmethod
    def for_config(cls, config: OrchestratorConfig) -> DwellSegmenter:
        """The segmenter of the orchestrator's parameters: live and replay build it here."""
        errors = config.error_model()
        return cls(
            settle_time=config.settle_time,
            tolerance=math.radians(config.stationary_tolerance_deg),
            min_dwell=config.min_dwell,
            arw_floor=errors.arw,
            stamp_gap=config.stream_timeout,
            settle_from_data=config.settle_from_data,
        )

    # -- input ------------------------------------------------------------------------------

    def feed_joint(self, t: float, angle: float) -> None:
        """A turntable joint state (stamp s, angle rad), in stamp order."""
        if self._closed:
            raise SegmentationError("joint state fed after close()")
        if not (math.isfinite(t) and math.isfinite(angle)):
            raise SegmentationError(f"non-finite joint state t={t!r} angle={angle!r}")
        if not self.stamps.joint.keep_one(t):
            return
        current = self._segments[-1] if self._segments else None
        if current is not None and not current.closed:
            if abs(angle - current.angle) <= self.tolerance:
                current.t_end = t
            else:
                current.closed = True
                self._segments.append(self._new_segment(t, angle))
        else:
            self._segments.append(self._new_segment(t, angle))
        self._latest_joint = t
        self._drain_pending()
        self._finalize_ready()

    def feed_rate(self, t: float, rate: float) -> None:
        """One gyro sample (stamp s, rate rad/s), in arrival order."""
        if not self.stamps.gyro.keep_one(t):
            return
        self._latest_rate = max(self._latest_rate, t)
        if self._latest_joint is not None and t <= self._latest_joint:
            self._route_rate(t, rate)
        elif not self._closed:
            self._pending_rates.append((t, rate))
            self._check_pending()
        self._finalize_ready()

    def feed_rates(self, t: ArrayLike, rate: ArrayLike) -> None:
        """Many gyro samples in arrival order: routed in bulk where joints cover them."""
        ts = np.asarray(t, dtype=float).ravel()
        rs = np.asarray(rate, dtype=float).ravel()
        if ts.shape != rs.shape:
            raise ValueError("t and rate must have the same length")
        keep = self.stamps.gyro.keep(ts)
        if not keep.all():
            ts, rs = ts[keep], rs[keep]
        if ts.size == 0:
            return
        covered = 0
        if self._latest_joint is not None and not self._pending_rates:
            covered = int(np.searchsorted(ts, self._latest_joint, side="right"))
            for segment in self._segments:
                lo = np.searchsorted(ts[:covered], segment.t_start, "left")
                hi = np.searchsorted(ts[:covered], segment.t_end, "right")
                if hi > lo:
                    segment.offer_rates(ts[lo:hi], rs[lo:hi])
        self._latest_rate = max(self._latest_rate, float(ts[-1]))
        if self._closed:
            return
        self._pending_rates.extend(zip(ts[covered:].tolist(), rs[covered:].tolist(), strict=True))
        self._check_pending()
        self._finalize_ready()

    def feed_tilt(self, t: float, roll: float, pitch: float) -> None:
        """One inclinometer sample (stamp s, roll and pitch rad), in arrival order."""
        if not self.stamps.tilt.keep_one(t):
            return
        self._latest_tilt = t if self._latest_tilt is None else max(self._latest_tilt, t)
        if self._latest_joint is not None and t <= self._latest_joint:
            self._route_tilt(t, roll, pitch)
        elif not self._closed:
            self._pending_tilt.append((t, roll, pitch))
            self._check_pending()
        self._finalize_ready()

    def close(self, *, wait_for_streams: bool = False) -> None:
        """No more joint states: the open segment ends at its last joint state.

        Samples stamped later are dropped. Replay calls it at the end of the bag and every
        dwell becomes final at once. Live, ``wait_for_streams=True`` lets samples still in
        flight (stamped up to that joint state) arrive: a dwell becomes final once the streams
        pass its end, or at :meth:`finalize`.
        """
        self._closed = True
        if self._segments:
            self._segments[-1].closed = True
        self._pending_rates.clear()
        self._pending_tilt.clear()
        self._finalize_ready(force=not wait_for_streams)

    def finalize(self) -> None:
        """Make every closed segment final now, whatever the streams have delivered."""
        self._finalize_ready(force=True)

    # -- output -----------------------------------------------------------------------------

    @property
    def dwells(self) -> list[Dwell]:
        """Finished dwells, in the order measured."""
        return list(self._dwells)

    @property
    def skipped(self) -> list[str]:
        """Why stationary segments were not taken as dwells (for diagnostics)."""
        return list(self._skipped)

    @property
    def open_dwell_duration(self) -> float:
        """Seconds of samples counted so far in the open segment's dwell (0 when none)."""
        if not self._segments or self._segments[-1].closed:
            return 0.0
        segment = self._segments[-1]
        count = segment.accumulator.count
        if count < 2:
            return 0.0
        return (segment.last_sample - segment.first_sample) * count / (count - 1)

    def snapshot_open_dwell(self) -> Dwell | None:
        """The open segment's dwell as it stands (None when too short); it stays open."""
        if not self._segments or self._segments[-1].closed:
            return None
        accumulator = self._segments[-1].accumulator
        if accumulator.count < 2:
            return None
        return accumulator.finish(self._arw_floor)

    @property
    def open_dwell_start(self) -> float | None:
        """Stamp from which the open segment's samples count (settled from the data, or t_s +
        settle_time at the latest), None when there is no open segment or it is settling."""
        if not self._segments or self._segments[-1].closed:
            return None
        return self._segments[-1].settled_at

    @property
    def open_segment_start(self) -> float | None:
        """Stamp of the open segment's first joint state (None when there is none)."""
        if not self._segments or self._segments[-1].closed:
            return None
        return self._segments[-1].t_start

    @property
    def waiting_segments(self) -> int:
        """Closed segments not yet final (their streams have not passed their end)."""
        return sum(1 for segment in self._segments if segment.closed)

    @property
    def open_angle(self) -> float | None:
        """Angle of the open segment, None when there is none."""
        if not self._segments or self._segments[-1].closed:
            return None
        return self._segments[-1].angle

    @property
    def open_scatter(self) -> float:
        """Per-sample standard deviation of the open segment's dwell so far (NaN when short)."""
        if not self._segments or self._segments[-1].closed:
            return math.nan
        return self._segments[-1].accumulator.std

    @property
    def latest_joint_stamp(self) -> float | None:
        """Stamp of the latest joint state fed."""
        return self._latest_joint

    @property
    def pending_count(self) -> int:
        """Samples waiting for a joint state that covers them."""
        return len(self._pending_rates) + len(self._pending_tilt)

    # -- internals --------------------------------------------------------------------------

    def _new_segment(self, t: float, angle: float) -> _Segment:
        segment = _Segment(t, t, float(angle), self.settle_time)
        if not self.settle_from_data:  # the fixed rule: settled at t_s + settle_time
            segment.settle.settled_at = t + self.settle_time
        return segment

    def _segment_at(self, t: float) -> _Segment | None:
        # Few segments are open at once (usually one or two): a reverse scan is cheapest.
        for segment in reversed(self._segments):
            if segment.t_start <= t <= segment.t_end:
                return segment
            if t > segment.t_end:
                return None
        return None

    def _route_rate(self, t: float, rate: float) -> None:
        segment = self._segment_at(t)
        if segment is None:
            return
        at = segment.settled_at
        if at is None:
            segment.offer_rates(np.array([t]), np.array([rate]))
        elif t >= at:
            segment.add(t, rate)

    def _route_tilt(self, t: float, roll: float, pitch: float) -> None:
        segment = self._segment_at(t)
        if segment is not None:
            segment.offer_tilt(t, roll, pitch)

    def _drain_pending(self) -> None:
        latest = self._latest_joint
        assert latest is not None
        while self._pending_rates and self._pending_rates[0][0] <= latest:
            self._route_rate(*self._pending_rates.popleft())
        while self._pending_tilt and self._pending_tilt[0][0] <= latest:
            self._route_tilt(*self._pending_tilt.popleft())

    def _check_pending(self) -> None:
        if self.pending_count > self.max_pending:
            raise SegmentationError(
                f"{self.pending_count} samples wait for a turntable joint state: "
                "the turntable stream has stalled"
            )

    def _finalize_ready(self, force: bool = False) -> None:
        while self._segments and self._segments[0].closed:
            segment = self._segments[0]
            streams_past = self._latest_rate > segment.t_end and (
                self._latest_tilt is None or self._latest_tilt > segment.t_end
            )
            if not (force or streams_past):
                return
            self._segments.popleft()
            segment.settle_now()
            self._finish(segment)

    def _finish(self, segment: _Segment) -> None:
        accumulator = segment.accumulator
        where = f"segment at {math.degrees(segment.angle):.3f} deg"
        if accumulator.count < 2:
            if segment.t_end - segment.t_start >= self.settle_time + self.min_dwell:
                self._skipped.append(f"{where}: {accumulator.count} gyro samples")
            return
        dwell = accumulator.finish(self._arw_floor)
        if dwell.duration < self.min_dwell:
            self._skipped.append(f"{where}: dwell {dwell.duration:.3f} s < {self.min_dwell} s")
            return
        self._dwells.append(dwell)
