"""Disturbances inside a dwell, found in the samples and cut out (pure; run by the segmenter).

A bump of the vehicle shows in the gyro as a jump of the mean rate over a short block of time,
and a shove that tilts the platform shows in the inclinometer. The Earth rate is constant over
a dwell, so the means of consecutive blocks of ``chunk_time`` s scatter by
σ_b = sqrt(max(s²/n, N²/τ)) (white noise: s² the blocks' own per-sample scatter, pooled by the
median; N the configured ARW) plus 0.664·B (the bias-instability floor). A block whose mean
lies more than ``threshold_sigma`` σ_b from the median of the dwell's block means so far is
disturbed, as is a block holding a tilt sample further than ``tilt_change`` from the dwell's
first one. A disturbed block and MARGIN_BLOCKS blocks either side (the knock's onset and its
ringing) are cut out of the dwell; the dwell goes on.

Samples are held until their block and the margin after it are judged, then counted (handed to
the dwell's accumulator) or dropped. Every verdict is a function of the samples and their
stamps alone (blocks on the samples' clock from the settled stamp, each block summed once it
is complete, judged in block order), so live and replay, whatever the chunking, cut the same
samples. The one exception: the tilt verdict of a block waits for tilt samples only once a
tilt stream was seen (as the segmenter's segments do).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nfs_ros.core.accumulator import DwellAccumulator
from nfs_ros.core.model import FLICKER_ALLAN_FACTOR

#: blocks cut either side of a disturbed one
MARGIN_BLOCKS = 1
#: complete blocks before the first verdict: the median needs a majority of quiet blocks, so a
#: bump over two blocks at the start of a dwell is still told from the rest ...
FIRST_VERDICT_BLOCKS = 5
#: ... and a dwell that ends with fewer is judged at its end if it has at least this many
LEAST_VERDICT_BLOCKS = 3
#: variance of a median of n means against that of one mean, for large n: π/2
_MEDIAN_EFFICIENCY = math.pi / 2.0


@dataclass(frozen=True)
class DisturbanceRule:
    """How disturbances are told from the data (the ``disturbance.*`` parameters, in SI)."""

    chunk_time: float  # s, block length
    threshold_sigma: float
    arw: float  # rad/√s, floor of a block mean's white noise
    bias_instability: float  # rad/s
    tilt_change: float  # rad; 0: the tilt is not watched


@dataclass(frozen=True)
class Disturbance:
    """A span cut out of a dwell: [t_from, t_to) s (the margins included), why, whether it
    still goes on, and for how long the data were disturbed (s, the margins not included)."""

    t_from: float
    t_to: float
    reason: str
    ongoing: bool = False
    disturbed: float = 0.0


class _Block:
    __slots__ = ("index", "mean", "n", "off", "rate", "t", "within")

    def __init__(self, index: int, t: np.ndarray, rate: np.ndarray) -> None:
        self.index = index
        self.t, self.rate = t, rate
        self.n = int(t.size)
        d = rate - rate[0]  # shifted: the variance without cancellation
        s1 = float(np.add.reduce(d))
        self.mean = float(rate[0]) + s1 / self.n
        self.within = float(np.add.reduce(d * d) - s1 * s1 / self.n) / (self.n - 1) if (
            self.n > 1
        ) else math.nan  # fmt: skip
        self.off: str | None = None  # the rate's verdict: None quiet (or not yet judged)


class DisturbanceCut:
    """The disturbance test of one dwell: holds its samples, cuts the disturbed spans, counts
    the rest into ``accumulator``.

    ``tilt_clock`` gives the stamp up to which tilt samples have reached the segments (None:
    no tilt stream seen); a block is released once the gyro and the tilt have passed the end
    of the margin after it.
    """

    def __init__(
        self,
        rule: DisturbanceRule,
        t0: float,
        accumulator: DwellAccumulator,
        tilt_clock: Callable[[], float | None],
    ) -> None:
        self.rule = rule
        self.t0 = t0  # the dwell's first counted stamp: block k is [t0 + k·τ, t0 + (k+1)·τ)
        self.accumulator = accumulator
        self._tilt_clock = tilt_clock
        self._blocks: list[_Block] = []  # complete blocks, every one (their means and scatter)
        self._means: list[float] = []
        self._rate_off: list[int] = []  # indices of the blocks the rate's verdict cut
        self._within: list[float] = []
        self._judged = 0  # blocks with the rate's verdict
        self._released = 0  # blocks counted or cut
        self._open_index = -1
        self._open: list[tuple[np.ndarray, np.ndarray]] = []
        self._tilt: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # held
        self._tilt_ref: tuple[float, float] | None = None
        self._tilt_off: dict[int, str] = {}  # block index: the first tilt change in it
        self._cut_since_counted = False
        self._last_counted = -1
        self._tilt_through = -(1 << 62)
        self.cut_samples = 0
        self._finished = False

    # -- input ------------------------------------------------------------------------------

    def _index(self, t: np.ndarray) -> np.ndarray:
        return np.floor((t - self.t0) / self.rule.chunk_time).astype(np.int64)

    def offer_rates(self, t: np.ndarray, rate: np.ndarray) -> None:
        """Gyro samples of the dwell (stamps ≥ t0, in order)."""
        if t.size == 0:
            return
        index = self._index(t)
        cuts = np.flatnonzero(np.diff(index)) + 1
        starts = [0, *cuts.tolist()]
        ends = [*cuts.tolist(), t.size]
        for a, b in zip(starts, ends, strict=True):
            k = int(index[a])
            if k != self._open_index:
                self._close_open()
                self._open_index = k
            self._open.append((t[a:b], rate[a:b]))
        self._judge()
        self.release()

    def offer_tilt(self, t: np.ndarray, roll: np.ndarray, pitch: np.ndarray) -> None:
        """Tilt samples of the dwell (stamps ≥ t0, in order)."""
        if t.size == 0:
            return
        if self.rule.tilt_change > 0.0:
            if self._tilt_ref is None:
                self._tilt_ref = (float(roll[0]), float(pitch[0]))
            ref_roll, ref_pitch = self._tilt_ref
            change = np.maximum(np.abs(roll - ref_roll), np.abs(pitch - ref_pitch))
            moved = np.flatnonzero(change > self.rule.tilt_change)
            for i, k in zip(moved.tolist(), self._index(t[moved]).tolist(), strict=True):
                self._tilt_off.setdefault(
                    int(k),
                    f"platform tilt changed by {math.degrees(float(change[i])):.4f} deg "
                    f"(limit {math.degrees(self.rule.tilt_change):.4f} deg)",
                )
        self._tilt.append((t, roll, pitch))
        self.release()

    def finish(self) -> None:
        """The dwell ends: judge what is left (the last block too) and release every sample."""
        if self._finished:
            return
        self._finished = True
        self._close_open()
        self._judge(final=True)
        self.release(final=True)

    # -- verdicts ---------------------------------------------------------------------------

    def _close_open(self) -> None:
        if not self._open:
            return
        t = np.concatenate([c[0] for c in self._open]) if len(self._open) > 1 else self._open[0][0]
        r = np.concatenate([c[1] for c in self._open]) if len(self._open) > 1 else self._open[0][1]
        block = _Block(self._open_index, t, r)
        self._blocks.append(block)
        self._means.append(block.mean)
        self._within.append(block.within)
        self._open = []

    def _judge(self, final: bool = False) -> None:
        """The rate's verdict of the complete blocks not judged yet, in order: block j against
        the median of blocks 0..j (the first ones against the first FIRST_VERDICT_BLOCKS, or
        all there are when the dwell ends before)."""
        blocks = self._blocks
        if len(blocks) < FIRST_VERDICT_BLOCKS and not final:
            return
        if len(blocks) < LEAST_VERDICT_BLOCKS:  # too short to tell a jump: the tilt decides
            self._judged = len(blocks)
            return
        while self._judged < len(blocks):
            j = self._judged
            self._judged += 1
            reason = self._verdict(j, max(j + 1, min(len(blocks), FIRST_VERDICT_BLOCKS)))
            if reason:
                self._rate_off.append(blocks[j].index)
                blocks[j].off = reason

    def _verdict(self, j: int, upto: int) -> str | None:
        """Block j against the median of blocks 0..upto-1: why it is disturbed, or None."""
        rule, block = self.rule, self._blocks[j]
        within = np.asarray(self._within[:upto])
        within = within[np.isfinite(within)]
        if within.size == 0 or block.n < 2:
            return None
        centre = float(np.median(np.asarray(self._means[:upto])))
        white = max(float(np.median(within)) / block.n, rule.arw**2 / rule.chunk_time)
        sigma = math.sqrt(white * (1.0 + _MEDIAN_EFFICIENCY / upto))
        sigma += FLICKER_ALLAN_FACTOR * rule.bias_instability
        z = abs(block.mean - centre) / sigma if sigma > 0.0 else math.inf
        if z <= rule.threshold_sigma:
            return None
        return (
            f"gyro rate jumped by {z:.1f} sigma "
            f"({math.degrees(block.mean - centre) * 3600:.3f} deg/h over {rule.chunk_time:g} s)"
        )

    def _suspected(self) -> dict[int, str]:
        """Blocks not judged yet (the dwell's first ones) that look disturbed against the
        median of every complete block: for the live sequence's decisions only (to extend the
        dwell in time); the verdicts that cut are :meth:`_judge`'s."""
        blocks = self._blocks
        if self._judged >= len(blocks) or len(blocks) < LEAST_VERDICT_BLOCKS:
            return {}
        out = {}
        for j in range(self._judged, len(blocks)):
            reason = self._verdict(j, len(blocks))
            if reason:
                out[blocks[j].index] = reason + " (provisional)"
        return out

    def _off(self, k: int) -> str | None:
        """Why block k is disturbed (the rate first, then the tilt), None when it is not."""
        blocks = self._blocks
        lo, hi = 0, len(blocks)
        while lo < hi:
            mid = (lo + hi) // 2
            if blocks[mid].index < k:
                lo = mid + 1
            else:
                hi = mid
        rate = blocks[lo].off if lo < len(blocks) and blocks[lo].index == k else None
        return rate or self._tilt_off.get(k)

    def _near_off(self, k: int, suspected: dict[int, str] | None = None) -> bool:
        near = range(k - MARGIN_BLOCKS, k + MARGIN_BLOCKS + 1)
        return any(self._off(j) or (suspected and j in suspected) for j in near)

    def _decided_through(self, final: bool) -> int:
        """Blocks up to this index have every verdict they will get."""
        if final:
            return 1 << 62
        judged = self._blocks[self._judged - 1].index if self._judged else -1
        tilt = self._tilt_clock()
        if tilt is not None:  # the tilt samples of a block are in once the tilt passed its end
            passed = math.floor((tilt - self.t0) / self.rule.chunk_time) - 1
            judged = min(judged, passed)
        return judged

    def release(self, final: bool = False) -> None:
        """Count (or drop) the held blocks whose margin is judged, and their tilt samples."""
        through = self._decided_through(final) - MARGIN_BLOCKS
        blocks = self._blocks
        while self._released < len(blocks) and blocks[self._released].index <= through:
            block = blocks[self._released]
            self._released += 1
            if self._near_off(block.index):
                self.cut_samples += block.n
                self._cut_since_counted = True
                block.t = block.rate = np.empty(0)
                continue
            new_part = self._cut_since_counted and self._last_counted >= 0
            self.accumulator.add_many(block.t, block.rate, new_part=new_part)
            self._cut_since_counted = False
            self._last_counted = block.index
            block.t = block.rate = np.empty(0)  # the statistics stay, the samples go
        if final or through != self._tilt_through:
            self._tilt_through = through
            self._release_tilt(through)

    def _release_tilt(self, through: int) -> None:
        if not self._tilt:
            return
        t = np.concatenate([c[0] for c in self._tilt])
        roll = np.concatenate([c[1] for c in self._tilt])
        pitch = np.concatenate([c[2] for c in self._tilt])
        index = self._index(t)
        ready = int(np.searchsorted(index, through, side="right"))
        if ready == 0:
            self._tilt = [(t, roll, pitch)]
            return
        keep = np.array([not self._near_off(int(k)) for k in index[:ready].tolist()], dtype=bool)
        if keep.any():
            self.accumulator.add_tilt_many(roll[:ready][keep], pitch[:ready][keep])
        self._tilt = [(t[ready:], roll[ready:], pitch[ready:])] if ready < t.size else []

    # -- state ------------------------------------------------------------------------------

    def provisional(self) -> list[tuple[np.ndarray, np.ndarray, bool]]:
        """Held gyro samples no verdict cut (yet) nor looks disturbed (``_suspected``), as
        (t, rate, after a cut): what the dwell will count unless a later verdict cuts them."""
        out = []
        gap = self._cut_since_counted
        suspected = self._suspected()
        for block in self._blocks[self._released :]:
            if self._near_off(block.index, suspected):
                gap = True
                continue
            out.append((block.t, block.rate, gap))
            gap = False
        if self._open and not self._near_off(self._open_index, suspected):
            for t, rate in self._open:
                out.append((t, rate, gap))
                gap = False
        return out

    @property
    def disturbances(self) -> list[Disturbance]:
        """The spans cut so far (disturbed blocks with their margins, merged), in order, with
        the dwell's first blocks that look disturbed before their verdict."""
        suspected = self._suspected()
        off = sorted(set(self._rate_off) | set(self._tilt_off) | set(suspected))
        spans: list[Disturbance] = []
        tau, m = self.rule.chunk_time, MARGIN_BLOCKS
        first = last = None
        reason = ""
        latest = self._blocks[-1].index if self._blocks else -1
        for k in [*off, None]:
            if k is not None and last is not None and k - last <= 2 * m + 1:
                last = k
                continue
            if first is not None and last is not None:
                spans.append(
                    Disturbance(
                        self.t0 + max(first - m, 0) * tau,
                        self.t0 + (last + 1 + m) * tau,
                        reason,
                        ongoing=last >= latest and not self._finished,
                        disturbed=(last - first + 1) * tau,
                    )
                )
            if k is not None:
                first = last = k
                reason = self._off(k) or suspected.get(k, "")
        return spans
