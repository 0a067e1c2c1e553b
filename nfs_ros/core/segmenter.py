"""Dwells found from the turntable angle: one rule for the live orchestrator and for replay.

A stationary segment is a run of turntable joint states whose angle stays within ``tolerance`` of
the segment's first angle, cut short where the controller accepts a move: a joint state whose
velocity says the controller is in motion (nfs_ros's turntable: NaN while it answers BUSY) right
after one at rest (0.0: IDLE) ends the segment on the state at rest, however little the table has
moved yet (a poll that answers 1-5 ms into a move at 180 deg/s² sees 0.0001-0.002 deg, often inside
the tolerance, and the dwell would count samples of the move: the sensitive axis is horizontal, so
the rotation itself reaches the mean only through the axis's elevation misalignment e, angle·sin e
/ T, ~5e-4 deg/h at e = 0.06 deg; what a move's start shakes the platform by is not bounded at
all). Only NaN says a move began: a finite velocity (another driver's measured one, a servo
dithering by a count) is unknown. It starts at the stamp t_s of its first joint state (still by the
angle, busy or not: a controller settles BUSY for a while after arriving) and ends at the stamp t_e
of its last one. Joint states without a velocity (another driver, a bag recorded before the field)
and moves commanded while the controller is still BUSY (no edge from rest to motion) fall back to
the angle alone. Its dwell is every gyro (and tilt) sample stamped in [t_c, t_e], where t_c is
where the data say the platform has settled (:class:`SettleTest`: the rate shows no more ringing
than white noise would), and at the latest t_s + settle_time (an upper bound). Because live and
replay feed this same class with the same stamped messages, a bag recorded by the orchestrator
replays to the same dwells and the same fix.

Samples may arrive before the joint state that covers them (different topics, different
latencies): they wait in a bounded queue. A closed segment becomes a Dwell once the gyro stream
(and the tilt stream, once one was seen) has passed its end, so late samples are never lost; the
tilt stream's stamps are evenly spaced, so it has passed once its latest is within most of its
spacing of the end (TILT_NEXT_SHARE).
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from nfs_ros.core.accumulator import DwellAccumulator
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.guards import Disturbance, DisturbanceCut, DisturbanceRule
from nfs_ros.core.stamps import StampCheck
from nfs_ros.core.types import JOINT_AT_REST, JOINT_IN_MOTION, JOINT_UNKNOWN, Dwell
from nfs_ros.errors import EstimationError


class SegmentationError(EstimationError):
    """The streams cannot be segmented (samples pile up with no joint state covering them)."""


#: Settle test: windows of this many seconds of gyro samples, cut in blocks ... (The samples of
#: the window the test passed on count in the dwell's mean, but with ``noise_after_settle_window``
#: not in its noise estimate. What ringing the test leaves decays from there: at the simulated
#: stage's stop it raised a 1 s dwell's batch-means noise density 1.4x at 1 kHz and 2.3x at
#: 100 Hz; from the window's end on, 1.03x at both.)
SETTLE_WINDOW_S = 0.4
#: ... of this many seconds (the orchestrator's ``settle_block_time``; 0.05 before it existed,
#: 8 blocks a window: F(7, ~400) at 0.95, a stationary window passed 19 times in 20) ...
SETTLE_BLOCK_S = 0.025
#: ... passing when the variance of the window's block means is below this many times what white
#: noise of the blocks' own scatter gives (the orchestrator's ``settle_variance_ratio``; 2.0
#: before it existed). What the limit trades: the ringing left where the count starts moves the
#: dwell's mean by what it has still to ring out as an angle, ε(t_c)/T. On the simulated stage
#: (0.0003°, 8 Hz, τ 0.2 s; DSP-1760 at 1 kHz; 400 stops) the count starts 0.29 s after the
#: stop at 2.0, and that error is 0.093, 0.066, 0.046 σ (rms) of a 7.5, 15, 30 s dwell's white
#: noise; at 3.0, 0.225 s and 0.121, 0.085, 0.060 σ: 1.5, 0.7, 0.4 % of their variance. (2.0 is
#: F(15, ~400) at 0.99: a quiet window failed 2 times in 100; at 3.0 almost never.)
SETTLE_VARIANCE_RATIO = 3.0
#: A gyro slower than this has blocks too thin to test (4 samples in 50 ms, 2 in 25 ms): no test
#: (the upper bound settle_time decides).
SETTLE_MIN_RATE_HZ = 80.0
#: The tilt stream has passed a segment's end once its latest stamp is within this share of
#: its least spacing of the end: the inclinometer's stamps are evenly spaced (a clock of its
#: output rate, nfs_ros/protocols/sample_clock.py), so the next one is a spacing later and none
#: can come between. The share left (20 ms at 5 Hz) is for a stamp off the grid: the clock's
#: slew is at most 100 ppm, and a re-anchor (a gross error, counted in /diagnostics) steps back
#: by more than its 5 ms threshold. (0.5 before: the last dwell's answer waited for the next
#: report whenever its end lay 0.1-0.18 s past the latest, 40 % of the time at 5 Hz.)
TILT_NEXT_SHARE = 0.9


class SettleTest:
    """Has the platform settled after a stop? A test on the gyro samples themselves.

    After a move the stage rings: the rate about the sensitive axis oscillates and decays. White
    noise alone makes the means of consecutive short blocks scatter by the within-block scatter
    over √n; a ringing (or any motion slower than a block) makes them scatter more. The test
    passes at the end of the first window of SETTLE_WINDOW_S (blocks of ``block_time``) whose
    block-mean variance is below ``ratio`` times the white-noise value, and the dwell counts
    from that window's start (its samples were tested stationary). A platform that never passes
    is taken as settled at the upper bound t_s + settle_time, as before.

    Blocks of 25 ms against 50 ms (16 a window, not 8): the count start moves in steps half as
    long and the window has twice the degrees of freedom, while the 8 Hz ringing of the
    simulated stage loses less in a block mean (sinc 0.94 against 0.76). On that stage at 1 kHz
    (400 stops) the test passes 0.30 s after the stop on average, against 0.34 s, with no more
    ringing left in the counted samples (0.090 against 0.092 of a 7.5 s dwell's white-noise σ,
    rms).

    A window is tested when a sample of the block after it arrives (so a gap in the gyro stream
    breaks the windows across it). Vectorised over the blocks and windows of each offer; a block
    is summed once it is complete and every window with element-wise arithmetic, so the verdict
    does not depend on how the samples were chunked.
    """

    def __init__(
        self,
        t_start: float,
        bound: float,
        block_time: float = SETTLE_BLOCK_S,
        ratio: float = SETTLE_VARIANCE_RATIO,
    ) -> None:
        """A test for a segment that started at ``t_start``, settled at ``bound`` at the latest,
        on blocks of ``block_time`` s, passing below ``ratio`` (SETTLE_VARIANCE_RATIO)."""
        self.t_start = t_start
        self.bound = bound
        self.block_time = float(block_time)
        self.ratio = float(ratio)
        self.blocks = max(2, round(SETTLE_WINDOW_S / block_time))  # a window
        self.min_samples = max(2, math.ceil(SETTLE_MIN_RATE_HZ * block_time - 1e-9))
        self.settled_at: float | None = None if bound > t_start else bound
        # the latest complete blocks (index, samples, Σr, Σr²), a window's but one at most
        self._index = np.empty(0, dtype=np.int64)
        self._n = np.empty(0, dtype=np.int64)
        self._s1 = np.empty(0)
        self._s2 = np.empty(0)
        self._open_block = 0  # index of the block still filling, and its samples
        self._open_rates = np.empty(0)

    def offer(self, t: np.ndarray, rate: np.ndarray) -> None:
        """Samples of the segment, in stamp order, while not settled."""
        if self.settled_at is not None or t.size == 0:
            return
        before = int(np.searchsorted(t, self.bound, side="left"))
        if before:
            self._add_blocks(t[:before], rate[:before])
        if before < t.size and self.settled_at is None:
            self.settled_at = self.bound

    def _add_blocks(self, t: np.ndarray, rate: np.ndarray) -> None:
        index = np.floor((t - self.t_start) / self.block_time).astype(np.int64)
        if self._open_rates.size:
            index = np.concatenate((np.full(self._open_rates.size, self._open_block), index))
            rate = np.concatenate((self._open_rates, rate))
        starts = np.concatenate(([0], np.flatnonzero(np.diff(index)) + 1))
        blocks = index[starts]
        self._open_block, self._open_rates = int(blocks[-1]), rate[starts[-1] :]
        if blocks.size == 1:
            return
        done = rate[: starts[-1]]
        kept = self._index.size
        index_all = np.concatenate((self._index, blocks[:-1]))
        n = np.concatenate((self._n, np.diff(starts)))
        s1 = np.concatenate((self._s1, np.add.reduceat(done, starts[:-1])))
        s2 = np.concatenate((self._s2, np.add.reduceat(done * done, starts[:-1])))
        first = self._first_passing(index_all, n, s1, s2, blocks[1:], kept)
        if first is not None:
            self.settled_at = self.t_start + first * self.block_time
            return
        last = self.blocks - 1
        self._index, self._n = index_all[-last:], n[-last:]
        self._s1, self._s2 = s1[-last:], s2[-last:]

    def _first_passing(
        self,
        index: np.ndarray,
        n: np.ndarray,
        s1: np.ndarray,
        s2: np.ndarray,
        following: np.ndarray,
        kept: int,
    ) -> int | None:
        """First block of the first passing window among those ending at a new complete block
        (position ``kept`` on) whose following block (``following``) came next, or None."""
        w = self.blocks
        end = np.arange(max(kept, w - 1), index.size)
        if end.size == 0:
            return None
        contiguous = index[end] - index[end - (w - 1)] == w - 1
        end = end[contiguous & (following[end - kept] == index[end] + 1)]
        if end.size == 0:
            return None
        cols = [end - (w - 1) + j for j in range(w)]
        # element-wise folds (no reductions): each window's verdict is independent of the others
        fewest = n[cols[0]]
        means = [s1[c] / n[c] for c in cols]
        count = within = mean_sum = 0.0
        for c, m in zip(cols, means, strict=True):
            fewest = np.minimum(fewest, n[c])
            within = within + (s2[c] - n[c] * (m * m))
            count = count + (n[c] - 1.0)
            mean_sum = mean_sum + m
        with np.errstate(invalid="ignore", divide="ignore"):  # blocks of 1: no test anyway
            within = within / count
        centre = mean_sum / w
        scatter = 0.0
        samples = 0.0
        for c, m in zip(cols, means, strict=True):
            scatter = scatter + (m - centre) * (m - centre)
            samples = samples + n[c]
        spread = scatter / (w - 1) * (samples / w)
        quiet = spread < self.ratio * within
        passed = np.flatnonzero((fewest >= self.min_samples) & (within > 0.0) & quiet)
        if passed.size == 0:
            return None
        return int(index[end[passed[0]]]) - (w - 1)


class _Segment:
    """A stationary segment: its stamps, settle test and accumulator, made when first needed.

    The joint states of a move start a segment each, most with one gyro sample or none: those
    only keep their samples (``_raw``) and never build a test or an accumulator.
    """

    __slots__ = (
        "_accumulator", "_block_time", "_bound", "_cut", "_held", "_held_tilt",
        "_noise_after_window", "_ratio", "_raw", "_rule", "_settle", "_started", "_tilt_clock",
        "angle", "closed", "offered", "settled_at", "t_end", "t_start",
    )  # fmt: skip

    def __init__(
        self,
        t: float,
        angle: float,
        settle_time: float,
        from_data: bool,
        rule: DisturbanceRule | None = None,
        tilt_clock: Callable[[], float | None] = lambda: None,
        noise_after_window: bool = True,
        block_time: float = SETTLE_BLOCK_S,
        ratio: float = SETTLE_VARIANCE_RATIO,
    ) -> None:
        self.t_start = t
        self.t_end = t  # stamp of the latest joint state in the segment
        self.angle = angle
        self.closed = False
        self._bound = t + settle_time  # settled at the latest
        # where the counted samples start; None while the data decide (settle_from_data)
        self.settled_at: float | None = None if from_data and self._bound > t else self._bound
        self._settle: SettleTest | None = None
        self._accumulator: DwellAccumulator | None = None
        self._raw: list[tuple[np.ndarray, np.ndarray]] = []  # a first lone sample
        self.offered = 0  # gyro samples offered
        self._started = False
        # gyro (t, rate) and tilt (t, roll, pitch) samples held until the settle test decides
        self._held: list[tuple[np.ndarray, np.ndarray]] = []
        self._held_tilt: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        # the disturbance test (core.guards), from the settled stamp on; None: no test
        self._rule = rule
        self._tilt_clock = tilt_clock
        self._cut: DisturbanceCut | None = None
        self._noise_after_window = noise_after_window
        self._block_time = block_time
        self._ratio = ratio

    @property
    def accumulator(self) -> DwellAccumulator:
        if self._accumulator is None:
            self._accumulator = DwellAccumulator(self.angle)
        return self._accumulator

    @property
    def cut(self) -> DisturbanceCut | None:
        """The disturbance test, once the platform settled (None without a rule)."""
        if self._cut is None and self._rule is not None and self.settled_at is not None:
            self._cut = DisturbanceCut(
                self._rule, self.settled_at, self.accumulator, self._tilt_clock
            )
        return self._cut

    @property
    def disturbances(self) -> list[Disturbance]:
        """The spans cut out of the dwell so far."""
        return self._cut.disturbances if self._cut is not None else []

    def counted_duration(self) -> float:
        """Seconds the dwell counts so far, the held samples no verdict cut yet included."""
        accumulator = self._accumulator
        cut = self._cut
        if cut is None:
            count = self.count
            if accumulator is None or count < 2:
                return 0.0
            return (accumulator.t_last - accumulator.t_first) * count / (count - 1)
        held = cut.provisional()
        extra = sum(c[0].size for c in held)
        counted = self.count
        if counted >= 2 and accumulator is not None:
            return accumulator.duration * (counted + extra) / counted
        if extra < 2:
            return 0.0
        first, last = held[0][0][0], held[-1][0][-1]
        return float(last - first) * extra / (extra - 1)

    def counted_samples(self) -> int:
        """Gyro samples ``counted_duration`` counts (the held ones no verdict cut yet included)."""
        held = self._cut.provisional() if self._cut is not None else []
        return self.count + sum(c[0].size for c in held)

    def snapshot(self, arw_floor: float) -> Dwell | None:
        """The dwell as it stands, the held samples no verdict cut yet included (None when
        fewer than 2 samples)."""
        cut = self._cut
        held = cut.provisional() if cut is not None else []
        if self.count + sum(c[0].size for c in held) < 2:
            return None
        accumulator = self.accumulator
        if held:
            accumulator = copy.deepcopy(accumulator)
            for t, rate, after_cut in held:
                accumulator.add_many(t, rate, new_part=after_cut and accumulator.count > 0)
        return accumulator.finish(arw_floor)

    @property
    def count(self) -> int:
        """Gyro samples counted in the dwell."""
        return self._accumulator.count if self._accumulator is not None else 0

    def offer_rates(self, t: np.ndarray, rate: np.ndarray) -> None:
        """Samples stamped in the segment, in order: counted once the platform has settled."""
        self.offered += t.size
        if not self._started:
            self._raw.append((t, rate))
            if self.offered >= 2:
                self.flush()
            return
        self._process(t, rate)

    def flush(self) -> None:
        """Process the samples kept raw (any number: the result does not depend on it)."""
        if self._started:
            return
        self._started = True
        raw, self._raw = self._raw, []
        if raw:
            self._process(*_joined(raw))

    def _process(self, t: np.ndarray, rate: np.ndarray) -> None:
        if self.settled_at is None:
            if self._settle is None:
                self._settle = SettleTest(self.t_start, self._bound, self._block_time, self._ratio)
            self._settle.offer(t, rate)
            if self._settle.settled_at is None:
                self._held.append((t, rate))
                return
            self._decide(self._settle.settled_at)
        self._count(t, rate)

    def _count(self, t: np.ndarray, rate: np.ndarray) -> None:
        at = self.settled_at
        assert at is not None
        first = int(np.searchsorted(t, at, side="left"))
        if first < t.size:
            cut = self.cut
            if cut is not None:
                cut.offer_rates(t[first:], rate[first:])
            else:
                self.accumulator.add_many(t[first:], rate[first:])

    def offer_tilt(self, t: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> None:
        """Tilt samples stamped in the segment: counted from where the gyro says settled."""
        at = self.settled_at
        if at is None:
            self._held_tilt.append((t, roll, pitch))
            return
        first = int(np.searchsorted(t, at, side="left"))
        if first < t.size:
            cut = self.cut
            if cut is not None:
                cut.offer_tilt(t[first:], roll[first:], pitch[first:])
            else:
                self.accumulator.add_tilt_many(roll[first:], pitch[first:])

    def _decide(self, at: float) -> None:
        """The platform settled at ``at``: count what was held from there on."""
        self.settled_at = at
        if self._noise_after_window and at < self._bound:  # the test passed: ringing may be left
            self.accumulator.noise_after(at + SETTLE_WINDOW_S)
        held, self._held = self._held, []
        held_tilt, self._held_tilt = self._held_tilt, []
        if held:
            self._count(*_joined(held))
        for sample in held_tilt:
            self.offer_tilt(*sample)

    def settle_now(self) -> None:
        """No more samples (the segment ends): settled at the bound if not yet decided."""
        self.flush()
        if self.settled_at is None:
            self._decide(self._bound)
        cut = self.cut
        if cut is not None:
            cut.finish()
            self.accumulator.cut_samples = cut.cut_samples


def _joined(chunks: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    if len(chunks) == 1:
        return chunks[0]
    return np.concatenate([c[0] for c in chunks]), np.concatenate([c[1] for c in chunks])


class _Queue:
    """Samples stamped after the latest joint state, in stamp order, waiting for one to cover
    them: chunks of arrays (stamps, then one array per value)."""

    def __init__(self) -> None:
        self._chunks: list[tuple[np.ndarray, ...]] = []
        self.count = 0

    def push(self, *columns: np.ndarray) -> None:
        if columns[0].size:
            self._chunks.append(columns)
            self.count += int(columns[0].size)

    def take_until(self, stamp: float) -> tuple[np.ndarray, ...] | None:
        """The samples stamped up to ``stamp`` (None when there are none); the rest stay."""
        if not self._chunks or self._chunks[0][0][0] > stamp:
            return None
        chunks = self._chunks
        columns = chunks[0] if len(chunks) == 1 else tuple(
            np.concatenate([c[k] for c in chunks]) for k in range(len(chunks[0]))
        )  # fmt: skip
        covered = int(np.searchsorted(columns[0], stamp, side="right"))
        rest = tuple(c[covered:] for c in columns)
        self._chunks, self.count = ([rest], int(rest[0].size)) if rest[0].size else ([], 0)
        return tuple(c[:covered] for c in columns)

    def clear(self) -> None:
        self._chunks, self.count = [], 0


class DwellSegmenter:
    """Streaming dwell segmentation of joint states, gyro rates and tilt samples.

    Samples go in as arrays of any length (the orchestrator's batches, a whole bag) and are
    routed in bulk; the dwells are the same to the last bit whatever the chunking.
    """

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
        disturbance: DisturbanceRule | None = None,
        noise_after_settle_window: bool = True,
        settle_block_time: float = SETTLE_BLOCK_S,
        settle_variance_ratio: float = SETTLE_VARIANCE_RATIO,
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
            disturbance: cut disturbed spans out of every dwell by this rule
                (nfs_ros/core/guards.py); None: no test.
            noise_after_settle_window: a dwell whose start the test found takes its noise
                estimate from the samples after the test's window (SETTLE_WINDOW_S), which the
                ringing the test leaves cannot reach (false: from all its samples, as bags
                recorded before the orchestrator parameter of the name).
            settle_block_time: s, the settle test's blocks (:class:`SettleTest`).
            settle_variance_ratio: the settle test's limit (:class:`SettleTest`, > 1).
        """
        for name, value in (("settle_time", settle_time), ("tolerance", tolerance)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        self.settle_time = float(settle_time)
        self.settle_from_data = bool(settle_from_data)
        self.noise_after_settle_window = bool(noise_after_settle_window)
        if not (math.isfinite(settle_block_time) and 0.0 < settle_block_time <= SETTLE_WINDOW_S):
            raise ValueError(f"settle_block_time must be in (0, {SETTLE_WINDOW_S}] s")
        self.settle_block_time = float(settle_block_time)
        if not (math.isfinite(settle_variance_ratio) and settle_variance_ratio > 1.0):
            raise ValueError("settle_variance_ratio must be finite and > 1")
        self.settle_variance_ratio = float(settle_variance_ratio)
        self.tolerance = float(tolerance)
        self.min_dwell = float(min_dwell)
        self.max_pending = int(max_pending)
        self._arw_floor = float(arw_floor)
        self._segments: deque[_Segment] = deque()  # not yet turned into dwells
        self._pending_rates = _Queue()
        self._pending_tilt = _Queue()
        self._latest_joint: float | None = None
        self._joint_at_rest = False  # the latest joint state said the controller is at rest
        self._latest_rate = -math.inf
        self._rate_spacing = math.inf  # least step between consecutive gyro stamps seen (s)
        self._latest_tilt: float | None = None  # None: no tilt stream seen
        self._tilt_spacing = 0.0  # least step between consecutive tilt stamps seen (s)
        self._dwells: list[Dwell] = []
        self._skipped: list[str] = []
        self._closed = False
        self.stamps = StampCheck(stamp_gap)
        self.disturbance = disturbance
        self._tilt_routed: float | None = None  # the latest tilt stamp handed to the segments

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
            noise_after_settle_window=config.noise_after_settle_window,
            settle_block_time=config.settle_block_time,
            settle_variance_ratio=config.settle_variance_ratio,
            disturbance=DisturbanceRule(
                chunk_time=config.disturbance_chunk_time,
                threshold_sigma=config.disturbance_threshold_sigma,
                arw=errors.arw,
                bias_instability=errors.bias_instability,
                tilt_change=math.radians(config.disturbance_tilt_change_deg),
            ),
        )

    # -- input ------------------------------------------------------------------------------

    def feed_joint(self, t: float, angle: float, motion: int = JOINT_UNKNOWN) -> None:
        """A turntable joint state (stamp s, angle rad, what its velocity says of the controller:
        core.types.joint_motion), in stamp order (the live path: no arrays for one message)."""
        if self._closed:
            raise SegmentationError("joint state fed after close()")
        if not (math.isfinite(t) and math.isfinite(angle)):
            raise SegmentationError(f"non-finite joint state t={t!r} angle={angle!r}")
        if self.stamps.joint.keep_one(t):
            self._add_joints([float(t)], [float(angle)], [int(motion)])

    def feed_joints(
        self, t: ArrayLike, angle: ArrayLike, motion: ArrayLike | None = None
    ) -> None:
        """Turntable joint states (stamps s, angles rad, motions as in :meth:`feed_joint`, None:
        all unknown) in arrival order."""
        if self._closed:
            raise SegmentationError("joint state fed after close()")
        ts = np.asarray(t, dtype=float).ravel()
        angles = np.asarray(angle, dtype=float).ravel()
        motions = (
            np.full(ts.shape, JOINT_UNKNOWN, dtype=np.int8)
            if motion is None
            else np.asarray(motion, dtype=np.int8).ravel()
        )
        if not ts.shape == angles.shape == motions.shape:
            raise ValueError("t, angle and motion must have the same length")
        bad = np.flatnonzero(~(np.isfinite(ts) & np.isfinite(angles)))
        if bad.size:
            i = int(bad[0])
            raise SegmentationError(f"non-finite joint state t={ts[i]!r} angle={angles[i]!r}")
        keep = self.stamps.joint.keep(ts)
        if keep.any():
            self._add_joints(ts[keep].tolist(), angles[keep].tolist(), motions[keep].tolist())

    def _add_joints(self, ts: list[float], angles: list[float], motions: list[int]) -> None:
        """Joint states that passed the stamp check, in order: a segment goes on while the angle
        stays within tolerance of its first, and ends before a state in motion that follows
        one at rest (the controller accepted a move: the state at rest is the last still one)."""
        segments, tolerance = self._segments, self.tolerance
        # A segment closed shorter than this can never be a dwell (a dwell's duration is at
        # most twice its samples' span) nor worth a word: it is dropped, and its samples with
        # it. The joint states of a move are such segments: one each, mostly never built.
        shortest = self.min_dwell / 2.5
        opened = segments[-1] if segments and not segments[-1].closed else None
        start = end = current = math.nan  # the open segment, while not built (opened None)
        if opened is not None:
            start, end, current = opened.t_start, opened.t_end, opened.angle
        resting = self._joint_at_rest  # the latest state fed was at rest
        for ti, ai, mi in zip(ts, angles, motions, strict=True):
            moved = resting and mi == JOINT_IN_MOTION  # a move began (the angle may not show it)
            resting = mi == JOINT_AT_REST
            if not moved and abs(ai - current) <= tolerance:
                end = ti
                continue
            if end - start >= shortest:  # NaN (no open segment) compares false
                if opened is None:
                    opened = self._new_segment(start, current)
                    segments.append(opened)
                opened.t_end, opened.closed = end, True
            elif opened is not None:
                segments.pop()
            opened, start, end, current = None, ti, ti, ai
        if opened is None:
            opened = self._new_segment(start, current)
            segments.append(opened)
        opened.t_end = end
        self._joint_at_rest = resting
        self._latest_joint = ts[-1]
        self._drain_pending()
        self._finalize_ready()

    def _new_segment(self, t: float, angle: float) -> _Segment:
        return _Segment(
            t, angle, self.settle_time, self.settle_from_data, self.disturbance,
            lambda: self._tilt_routed, self.noise_after_settle_window, self.settle_block_time,
            self.settle_variance_ratio,
        )  # fmt: skip

    def feed_rate(self, t: float, rate: float) -> None:
        """One gyro sample (stamp s, rate rad/s), in arrival order."""
        self.feed_rates((t,), (rate,))

    def feed_rates(self, t: ArrayLike, rate: ArrayLike) -> None:
        """Gyro samples (stamps s, rates rad/s) in arrival order: routed in bulk where joint
        states cover them, the rest wait for one."""
        ts = np.asarray(t, dtype=float).ravel()
        rs = np.asarray(rate, dtype=float).ravel()
        if ts.shape != rs.shape:
            raise ValueError("t and rate must have the same length")
        keep = self.stamps.gyro.keep(ts)
        if not keep.all():
            ts, rs = ts[keep], rs[keep]
        if ts.size == 0:
            return
        previous = self._latest_rate
        if ts.size > 1 or previous > -math.inf:  # the least step seen (hold_stamp's floor)
            step = float(np.diff(ts).min()) if ts.size > 1 else math.inf
            if previous > -math.inf and ts[0] > previous:
                step = min(step, float(ts[0]) - previous)
            if 0.0 < step < self._rate_spacing:
                self._rate_spacing = step
        self._latest_rate = max(previous, float(ts[-1]))
        self._take(ts, (rs,), self._pending_rates, _Segment.offer_rates)

    def feed_tilt(self, t: float, roll: float, pitch: float) -> None:
        """One inclinometer sample (stamp s, roll and pitch rad), in arrival order."""
        self.feed_tilts((t,), (roll,), (pitch,))

    def feed_tilts(self, t: ArrayLike, roll: ArrayLike, pitch: ArrayLike) -> None:
        """Inclinometer samples (stamps s, roll and pitch rad) in arrival order."""
        ts = np.asarray(t, dtype=float).ravel()
        rl = np.asarray(roll, dtype=float).ravel()
        pt = np.asarray(pitch, dtype=float).ravel()
        if not ts.shape == rl.shape == pt.shape:
            raise ValueError("t, roll and pitch must have the same length")
        keep = self.stamps.tilt.keep(ts)
        if not keep.all():
            ts, rl, pt = ts[keep], rl[keep], pt[keep]
        if ts.size == 0:
            return
        previous = () if self._latest_tilt is None else (self._latest_tilt,)
        steps = np.diff(np.concatenate((previous, ts)))
        steps = steps[steps > 0.0]
        if steps.size:
            least, known = float(steps.min()), self._tilt_spacing
            self._tilt_spacing = least if known == 0.0 else min(known, least)
        latest = float(ts[-1])
        self._latest_tilt = latest if self._latest_tilt is None else max(self._latest_tilt, latest)
        self._take(ts, (rl, pt), self._pending_tilt, _Segment.offer_tilt)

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

    def _open_segment(self) -> _Segment | None:
        if not self._segments or self._segments[-1].closed:
            return None
        segment = self._segments[-1]
        segment.flush()
        return segment

    @property
    def open_dwell_duration(self) -> float:
        """Seconds of samples counted so far in the open segment's dwell (0 when none); the
        samples the disturbance test still holds count unless a verdict cut them."""
        segment = self._open_segment()
        return segment.counted_duration() if segment is not None else 0.0

    @property
    def open_dwell_uncovered(self) -> float:
        """Seconds of gyro samples received past the latest joint state while a segment is open
        and counting (0 else): the open dwell holds them too once a joint state covers them, if
        the table has not moved. The orchestrator, which alone moves it, decides a dwell's end
        on them; the joint states (polled at a few tens of Hz) lag the 1 kHz stream."""
        segment = self._open_segment()
        if segment is None or segment.settled_at is None or self._latest_joint is None:
            return 0.0
        return max(0.0, self._latest_rate - max(self._latest_joint, segment.settled_at))

    def hold_stamp(self, duration: float) -> float | None:
        """The stamp a joint state must have for the open dwell to hold ``duration`` s once it
        ends there (the table still until then): the latest gyro stamp plus what the dwell
        still lacks through it, plus a sample spacing (the dwell counts the samples up to the
        joint state: the last may lie up to a spacing before it). None while no dwell counts.

        The spacing is the dwell's mean one, what each sample adds to its duration: the least
        step seen is less after one short step (a device clock's re-anchoring: 3.3 ms among
        4 ms steps in a CI run), and a dwell held by it came out short of its plan."""
        segment = self._open_segment()
        counted = segment.counted_duration() if segment is not None else 0.0
        if segment is None or segment.settled_at is None or counted <= 0.0:
            return None
        held = counted + self.open_dwell_uncovered
        spacing = counted / max(segment.counted_samples(), 1)
        if math.isfinite(self._rate_spacing):
            spacing = max(spacing, self._rate_spacing)
        return self._latest_rate + max(duration - held, 0.0) + spacing

    def snapshot_open_dwell(self) -> Dwell | None:
        """The open segment's dwell as it stands (None when too short); it stays open."""
        segment = self._open_segment()
        return segment.snapshot(self._arw_floor) if segment is not None else None

    @property
    def open_disturbances(self) -> list[Disturbance]:
        """The disturbed spans cut out of the open segment's dwell so far."""
        segment = self._open_segment()
        return segment.disturbances if segment is not None else []

    @property
    def open_dwell_start(self) -> float | None:
        """Stamp from which the open segment's samples count (settled from the data, or t_s +
        settle_time at the latest), None when there is no open segment or it is settling."""
        segment = self._open_segment()
        return segment.settled_at if segment is not None else None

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
        segment = self._open_segment()
        if segment is None or segment.count < 2:
            return math.nan
        return segment.accumulator.std

    @property
    def latest_joint_stamp(self) -> float | None:
        """Stamp of the latest joint state fed."""
        return self._latest_joint

    @property
    def pending_count(self) -> int:
        """Samples waiting for a joint state that covers them."""
        return self._pending_rates.count + self._pending_tilt.count

    # -- internals --------------------------------------------------------------------------

    def _take(
        self,
        t: np.ndarray,
        values: tuple[np.ndarray, ...],
        pending: _Queue,
        offer: Callable[..., None],
    ) -> None:
        """Route the samples joint states cover (when none wait before them), queue the rest."""
        covered = 0
        if self._latest_joint is not None and not pending.count:
            covered = int(np.searchsorted(t, self._latest_joint, side="right"))
            self._route(t[:covered], tuple(v[:covered] for v in values), offer)
        if not self._closed:
            pending.push(t[covered:], *(v[covered:] for v in values))
            self._check_pending()
        self._finalize_ready()

    def _route(
        self, t: np.ndarray, values: tuple[np.ndarray, ...], offer: Callable[..., None]
    ) -> None:
        """Hand each segment the samples stamped within it (t in order)."""
        if t.size == 0:
            return
        if offer is _Segment.offer_tilt:  # before the offers: their tests wait for the tilt
            last = float(t[-1])
            self._tilt_routed = last if self._tilt_routed is None else max(self._tilt_routed, last)
        first = t[0]
        reached = []  # the segments the samples can reach: the last ones
        for segment in reversed(self._segments):
            if segment.t_end < first:
                break
            reached.append(segment)
        if not reached:
            return
        reached.reverse()
        starts = np.fromiter((s.t_start for s in reached), float, len(reached))
        ends = np.fromiter((s.t_end for s in reached), float, len(reached))
        lo = np.searchsorted(t, starts, side="left").tolist()
        hi = np.searchsorted(t, ends, side="right").tolist()
        for segment, a, b in zip(reached, lo, hi, strict=True):
            if b > a:
                offer(segment, t[a:b], *(v[a:b] for v in values))

    def _drain_pending(self) -> None:
        latest = self._latest_joint
        assert latest is not None
        rates = self._pending_rates.take_until(latest)
        if rates is not None:
            self._route(rates[0], rates[1:], _Segment.offer_rates)
        tilt = self._pending_tilt.take_until(latest)
        if tilt is not None:
            self._route(tilt[0], tilt[1:], _Segment.offer_tilt)

    def _check_pending(self) -> None:
        if self.pending_count > self.max_pending:
            raise SegmentationError(
                f"{self.pending_count} samples wait for a turntable joint state: "
                "the turntable stream has stalled"
            )

    def streams_past(self, stamp: float) -> bool:
        """Have the gyro stream (and the tilt stream, once one was seen) passed ``stamp``: is
        every sample stamped up to it in?"""
        if self._latest_rate <= stamp:
            return False
        if self._latest_tilt is None:
            return True
        return self._latest_tilt + TILT_NEXT_SHARE * self._tilt_spacing > stamp

    def _finalize_ready(self, force: bool = False) -> None:
        while self._segments and self._segments[0].closed:
            segment = self._segments[0]
            if not (force or self.streams_past(segment.t_end)):
                return
            self._segments.popleft()
            self._finish(segment)

    def _finish(self, segment: _Segment) -> None:
        long_enough = segment.t_end - segment.t_start >= self.settle_time + self.min_dwell
        if segment.offered < 2 and not long_enough:
            return  # a joint state of a move: no dwell, nothing to say
        segment.settle_now()
        where = f"segment at {math.degrees(segment.angle):.3f} deg"
        if segment.count < 2:
            if long_enough:
                self._skipped.append(f"{where}: {segment.count} gyro samples")
            return
        dwell = segment.accumulator.finish(self._arw_floor)
        if dwell.duration < self.min_dwell:
            self._skipped.append(f"{where}: dwell {dwell.duration:.3f} s < {self.min_dwell} s")
            return
        self._dwells.append(dwell)
