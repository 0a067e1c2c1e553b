"""Statistics of one dwell, the same to the last bit however its samples arrive.

Sums are taken along a fixed binary tree of the samples' indices (left + right at every node, a
node of 2^j samples aligned at a multiple of 2^j), over d = x − x₀ (x₀ the first sample): a
batch of a whole dwell (replay), many small batches (the live orchestrator) or one sample at a
time add exactly the same numbers in the same order. That is what lets `./nfs replay --check`
demand the live fix bit for bit, and what lets the sums be vectorised.

The variance of the mean uses batch means: the samples are grouped in consecutive batches
(between ``batch_count`` and ``2·batch_count`` of them; two neighbours merge when the list is
full, so the batch length doubles as the dwell grows). Correlated noise (bias instability,
rate random walk) makes batch means scatter more than white noise would, which the estimate
then includes. No bias-instability floor is added here: the estimator models the drifting bias
once, as the covariance of the dwell means (core.model.bias_mean_covariance). Memory is
O(batch_count + log n).

A dwell can take its batch means from its later samples only (``noise_after``): every sample
counts in the mean, the variance of the mean is the later part's noise density over the whole
dwell's duration. The segmenter uses it to keep the stage's leftover ringing, which decays from
the dwell's start, out of the noise estimate (core/segmenter.py, SettleTest).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.core.types import Dwell
from nfs_ros.errors import EstimationError

#: No batches for a stream that only needs its mean and variance (the tilt).
_UNBATCHED = 1 << 62


def _tree(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sums over the last axis (2^j long) along the perfect binary tree: pairs, pairs of pairs.

    Element-wise additions only, so a row's sum does not depend on the other rows.
    """
    while d.shape[-1] > 1:
        d = d[..., 0::2] + d[..., 1::2]
    return d[..., 0]


def _binary_pieces(count: int) -> list[int]:
    """``count`` as powers of two, largest first: the aligned subtrees of a partial batch."""
    return [1 << j for j in range(count.bit_length() - 1, -1, -1) if count >> j & 1]


class TreeSums:
    """Σd and Σd² of d = x − x₀ over a stream's samples, summed along the binary tree.

    Complete subtrees of ``batch_len`` samples are the batches (``batches``, in order); with
    ``max_batches`` set, two neighbours merge when that many are complete and ``batch_len``
    doubles. The incomplete last batch is a stack of aligned subtrees, sizes decreasing (a
    binary counter). Everything is a function of the samples alone, not of their chunking.
    """

    __slots__ = ("_stack", "batch_len", "batches", "max_batches", "n", "shift")

    def __init__(self, batch_len: int = _UNBATCHED, max_batches: int = 0) -> None:
        self.shift = math.nan  # x₀
        self.n = 0
        self.batch_len = batch_len
        self.max_batches = max_batches  # 0: never merge
        self.batches: list[tuple[float, float]] = []  # (Σd, Σd²) of complete batches
        self._stack: list[list[float]] = []  # [size, Σd, Σd²], sizes decreasing

    def add(self, x: NDArray[np.float64]) -> None:
        """Add samples in order (finite, 1-D)."""
        if x.size == 0:
            return
        if self.n == 0:
            self.shift = float(x[0])
        d = x - self.shift
        i, m = 0, d.size
        while i < m:
            size = self.batch_len
            partial = self.n - len(self.batches) * size
            rest = m - i
            if partial == 0 and rest >= size:  # whole batches at once
                q = rest // size
                if self.max_batches:
                    q = min(q, self.max_batches - len(self.batches))
                block = d[i : i + q * size].reshape(q, size)
                sums = zip(_tree(block).tolist(), _tree(block * block).tolist(), strict=True)
                self.batches.extend(sums)
                self.n += q * size
                i += q * size
                self._merge_if_full()
                continue
            # the next aligned subtree: as large as the partial batch's smallest one, or smaller
            need = partial & -partial if partial else size
            take = need if rest >= need else 1 << (rest.bit_length() - 1)
            if take == 1:
                s1 = float(d[i])
                s2 = s1 * s1
            else:
                piece = d[i : i + take]
                s1, s2 = float(_tree(piece)), float(_tree(piece * piece))
            self.n += take
            i += take
            self._push(take, s1, s2)

    def _push(self, size: int, s1: float, s2: float) -> None:
        stack = self._stack
        stack.append([size, s1, s2])
        while len(stack) >= 2 and stack[-1][0] == stack[-2][0]:
            right = stack.pop()
            left = stack[-1]
            left[0] *= 2
            left[1] += right[1]
            left[2] += right[2]
        if stack[0][0] == self.batch_len:  # then it is the only one
            _, s1, s2 = stack.pop()
            self.batches.append((s1, s2))
            self._merge_if_full()

    def _merge_if_full(self) -> None:
        b = self.batches
        if self.max_batches and len(b) == self.max_batches:
            self.batches = [
                (b[j][0] + b[j + 1][0], b[j][1] + b[j + 1][1]) for j in range(0, len(b), 2)
            ]
            self.batch_len *= 2

    @classmethod
    def of_rows(
        cls, x: NDArray[np.float64], batch_len: int = _UNBATCHED, max_batches: int = 0
    ) -> list[TreeSums]:
        """Row r of (R, n) ``x`` as ``add(x[r])`` on a new instance: vectorised over rows."""
        rows, n = x.shape
        size = batch_len
        while max_batches and n // size >= max_batches:
            size *= 2
        k = n // size
        out = [cls(size, max_batches) for _ in range(rows)]
        if n == 0:
            return out
        shift = x[:, :1]
        d = x - shift
        batch_s1 = batch_s2 = np.empty((rows, 0))
        if k:
            block = d[:, : k * size].reshape(rows, k, size)
            batch_s1, batch_s2 = _tree(block), _tree(block * block)
        pieces, at = [], k * size
        for piece in _binary_pieces(n - k * size):
            part = d[:, at : at + piece]
            pieces.append((piece, _tree(part).tolist(), _tree(part * part).tolist()))
            at += piece
        for r, sums in enumerate(out):
            sums.shift, sums.n = float(shift[r, 0]), n
            sums.batches = list(zip(batch_s1[r].tolist(), batch_s2[r].tolist(), strict=True))
            sums._stack = [[p, s1[r], s2[r]] for p, s1, s2 in pieces]
        return out

    def totals(self) -> tuple[float, float]:
        """(Σd, Σd²) of every sample: the batches, then the partial one, folded in order."""
        s1 = s2 = 0.0
        for a, b in self.batches:
            s1 += a
            s2 += b
        for _, a, b in self._stack:
            s1 += a
            s2 += b
        return s1, s2

    def mean_m2(self) -> tuple[float, float]:
        """Mean and Σ(x − mean)² (NaN, 0 when empty)."""
        if self.n == 0:
            return math.nan, 0.0
        s1, s2 = self.totals()
        return self.shift + s1 / self.n, max(s2 - s1 * s1 / self.n, 0.0)


class DwellAccumulator:
    """Accumulates gyro (and tilt) samples taken while the turntable stands at ``angle``."""

    def __init__(self, angle: float, batch_count: int = 16, role: str = "") -> None:
        """Start an empty dwell.

        Args:
            angle: encoder angle θ of the dwell (rad).
            batch_count: minimum number of batches for the variance of the mean (≥ 2).
            role: the planned role of the position (copied into the Dwell).
        """
        if batch_count < 2:
            raise ValueError("batch_count must be >= 2")
        if not math.isfinite(angle):
            raise EstimationError(f"dwell angle must be finite, got {angle!r}")
        self.angle = float(angle)
        self.role = role
        self._batch_count = batch_count
        self._rate = TreeSums(1, 2 * batch_count)
        # batch means of the samples stamped from ``noise_from`` on (None: of every sample)
        self._noise: TreeSums | None = None
        self.noise_from = -math.inf
        self._roll = TreeSums()
        self._pitch = TreeSums()
        self._t_first = math.nan
        self._t_last = math.nan
        # a dwell in parts (a disturbed span cut out, core.guards): (first, last, n) of the
        # parts before the current one, and where the current one starts
        self._parts: list[tuple[float, float, int]] = []
        self._part_first = math.nan
        self._part_n0 = 0  # samples before the current part
        self.cut_samples = 0  # samples cut out (core.guards), for the dwell's cut_time

    def noise_after(self, t: float) -> None:
        """Take the variance of the mean from the samples stamped at ``t`` or later (before any
        sample is added): with fewer than ``batch_count`` of them, from every sample."""
        if self._rate.n:
            raise EstimationError("noise_after: samples were already added")
        self.noise_from = float(t)
        self._noise = TreeSums(1, 2 * self._batch_count)

    def add(self, t: float, rate: float) -> None:
        """Add one gyro sample (time in s, rate in rad/s); NaN/inf are refused."""
        if not (math.isfinite(t) and math.isfinite(rate)):
            raise EstimationError(f"non-finite gyro sample t={t!r} rate={rate!r}")
        self.add_many(np.array([t]), np.array([rate]))

    def add_many(self, t: ArrayLike, rate: ArrayLike, *, new_part: bool = False) -> None:
        """Add many samples in order: the same bits as add() of each. ``new_part``: a span
        was cut out before these (the dwell's duration counts the parts only)."""
        ts = np.asarray(t, dtype=float).ravel()
        rs = np.asarray(rate, dtype=float).ravel()
        if ts.shape != rs.shape:
            raise ValueError("t and rate must have the same length")
        if ts.size == 0:
            return
        if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(rs))):
            raise EstimationError("non-finite gyro sample in batch")
        if self._rate.n == 0:
            self._t_first = self._part_first = float(ts[0])
        elif new_part:
            self._parts.append((self._part_first, self._t_last, self._rate.n - self._part_n0))
            self._part_first, self._part_n0 = float(ts[0]), self._rate.n
        self._t_last = float(ts[-1])
        self._rate.add(rs)
        if self._noise is not None:
            self._noise.add(rs[int(np.searchsorted(ts, self.noise_from, side="left")) :])

    def add_tilt(self, roll: float, pitch: float) -> None:
        """Add one inclinometer sample (rad)."""
        self.add_tilt_many(np.array([roll]), np.array([pitch]))

    def add_tilt_many(self, roll: ArrayLike, pitch: ArrayLike) -> None:
        """Add inclinometer samples in order (rad): the same bits as add_tilt() of each."""
        rl = np.asarray(roll, dtype=float).ravel()
        pt = np.asarray(pitch, dtype=float).ravel()
        if rl.shape != pt.shape:
            raise ValueError("roll and pitch must have the same length")
        if not (np.all(np.isfinite(rl)) and np.all(np.isfinite(pt))):
            raise EstimationError("non-finite tilt sample")
        self._roll.add(rl)
        self._pitch.add(pt)

    @classmethod
    def from_arrays(
        cls,
        angle: ArrayLike,
        t: ArrayLike,
        rate: ArrayLike,
        *,
        roll: ArrayLike | None = None,
        pitch: ArrayLike | None = None,
        role: str = "",
        batch_count: int = 16,
    ) -> list[DwellAccumulator]:
        """Many dwells at once: row r holds exactly what add_many(t[r], rate[r]) and
        add_tilt_many(roll[r], pitch[r]) would have accumulated (vectorised over the rows).

        Args:
            angle: (R,) encoder angles.
            t: (R, m) sample times, s.
            rate: (R, m) rates, rad/s.
            roll: (R, k) tilt samples, rad (None: no tilt data).
            pitch: (R, k).
            role: the role of every row.
            batch_count: as in the constructor.

        Raises:
            EstimationError: a non-finite sample.
        """
        ts, rs = np.atleast_2d(np.asarray(t, dtype=float)), np.atleast_2d(np.asarray(rate, float))
        angles = np.broadcast_to(np.asarray(angle, dtype=float), rs.shape[:1])
        if ts.shape != rs.shape:
            raise ValueError("t and rate must have the same shape")
        if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(rs))):
            raise EstimationError("non-finite gyro sample in batch")
        rows, n = rs.shape
        rate_sums = TreeSums.of_rows(rs, 1, 2 * batch_count)
        tilt: tuple[list[TreeSums], list[TreeSums]] | None = None
        if roll is not None and pitch is not None:
            rl = np.atleast_2d(np.asarray(roll, dtype=float))
            pt = np.atleast_2d(np.asarray(pitch, dtype=float))
            if not (np.all(np.isfinite(rl)) and np.all(np.isfinite(pt))):
                raise EstimationError("non-finite tilt sample in batch")
            tilt = TreeSums.of_rows(rl), TreeSums.of_rows(pt)
        out = []
        for r in range(rows):
            acc = cls(float(angles[r]), batch_count, role)
            acc._rate = rate_sums[r]
            if n:
                acc._t_first, acc._t_last = float(ts[r, 0]), float(ts[r, -1])
            if tilt is not None:
                acc._roll, acc._pitch = tilt[0][r], tilt[1][r]
            out.append(acc)
        return out

    @property
    def count(self) -> int:
        """Number of gyro samples so far."""
        return self._rate.n

    @property
    def t_first(self) -> float:
        """Stamp of the first gyro sample (NaN when empty)."""
        return self._t_first

    @property
    def t_last(self) -> float:
        """Stamp of the latest gyro sample (NaN when empty)."""
        return self._t_last

    @property
    def mean(self) -> float:
        """Mean rate so far (rad/s), NaN when empty."""
        return self._rate.mean_m2()[0]

    @property
    def std(self) -> float:
        """Per-sample standard deviation so far (rad/s), NaN with fewer than 2 samples."""
        n = self._rate.n
        return math.sqrt(self._rate.mean_m2()[1] / (n - 1)) if n > 1 else math.nan

    @property
    def parts(self) -> list[tuple[float, float, int]]:
        """(first stamp, last stamp, samples) of each contiguous part, in order."""
        if self._rate.n == 0:
            return []
        return [*self._parts, (self._part_first, self._t_last, self._rate.n - self._part_n0)]

    def span_and_duration(self) -> tuple[float, float]:
        """(the samples' mean stamp, the counted duration), s; NaN, 0 when fewer than 2.

        One part of n samples over a span S lasts S·n/(n − 1) (n sample periods); a dwell in
        parts lasts the sum of its parts (a part of one sample: one period of the others), and
        its mean stamp is the duration-weighted mean of the parts' mid-stamps.
        """
        n = self._rate.n
        if n < 2:
            return math.nan, 0.0
        if not self._parts:
            span = self._t_last - self._t_first
            return math.nan, span * n / (n - 1)
        parts = self.parts
        spans = sum(last - first for first, last, k in parts if k > 1)
        intervals = sum(k - 1 for _, _, k in parts if k > 1)
        period = spans / intervals if intervals else 0.0
        lengths = [(last - first) * k / (k - 1) if k > 1 else period for first, last, k in parts]
        total = sum(lengths)
        mid = sum(
            w * 0.5 * (first + last) for w, (first, last, _) in zip(lengths, parts, strict=True)
        )
        return (mid / total if total > 0.0 else math.nan), total

    @property
    def duration(self) -> float:
        """Counted duration so far, s (0 with fewer than 2 samples)."""
        return self.span_and_duration()[1]

    def finish(self, arw_floor: float = 0.0) -> Dwell:
        """Close the dwell.

        Args:
            arw_floor: configured ARW N (rad/√s): the variance of the mean is at least N²/T.

        Returns:
            The Dwell; ``mean_rate_variance`` = max(batch-means estimate, N²/T), the batch
            means those of the samples from ``noise_from`` on when there are enough of them;
            ``batch_variance`` the estimate itself, ``batch_dof`` its degrees of freedom (the
            batches less one: 15 to 31).

        Raises:
            EstimationError: fewer than 2 samples.
        """
        n = self._rate.n
        if n < 2:
            raise EstimationError(
                f"dwell at {math.degrees(self.angle):.3f} deg has {n} gyro samples, need >= 2"
            )
        t_mid, duration = self.span_and_duration()
        if not duration > 0.0:
            raise EstimationError("dwell samples do not advance in time")
        mean, m2 = self._rate.mean_m2()
        sums = self._rate
        if self._noise is not None and self._noise.n >= self._batch_count:
            sums = self._noise  # its density, var(batch means)·batch_len·dt, over the whole T
        batch_len = sums.batch_len
        batches = np.array([s1 for s1, _ in sums.batches]) / batch_len
        if batches.size >= 2:
            var_mean = float(np.var(batches, ddof=1)) * batch_len / n
            dof = batches.size - 1
        else:
            var_mean = m2 / (n - 1) / n
            dof = n - 1
        estimated = var_mean
        var_mean = max(var_mean, arw_floor**2 / duration)
        k = self._roll.n
        roll, roll_m2 = self._roll.mean_m2() if k else (0.0, 0.0)
        pitch, pitch_m2 = self._pitch.mean_m2() if k else (0.0, 0.0)
        roll_var = roll_m2 / (k - 1) / k if k > 1 else 0.0
        tilt_var = pitch_m2 / (k - 1) / k if k > 1 else 0.0
        return Dwell(
            angle=self.angle,
            mean_rate=mean,
            mean_rate_variance=var_mean,
            duration=duration,
            t_start=self._t_first,
            t_end=self._t_last,
            sample_count=n,
            roll=roll,
            pitch=pitch,
            tilt_variance=tilt_var,
            rate_std=math.sqrt(m2 / (n - 1)),
            role=self.role,
            roll_variance=roll_var,
            parts=len(self._parts) + 1,
            t_mid=t_mid,
            cut_time=self.cut_samples * duration / n,
            batch_variance=estimated,
            batch_dof=dof,
        )
