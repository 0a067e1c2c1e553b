"""Streaming statistics of one dwell in O(1) memory.

The variance of the mean uses batch means: the samples are grouped in consecutive batches
(between ``batch_count`` and ``2·batch_count`` of them; two neighbours merge when the list is
full, so the batch length doubles as the dwell grows). Correlated noise (bias instability,
rate random walk) makes batch means scatter more than white noise would, which the estimate
then includes. No bias-instability floor is added here: the estimator models the drifting bias
once, as the covariance of the dwell means (core.model.bias_mean_covariance).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from nfs_ros.core.types import Dwell
from nfs_ros.errors import EstimationError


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
        self._batches: list[float] = []  # sums of complete batches
        self._batch_len = 1
        self._partial_sum = 0.0
        self._partial_n = 0
        self._n = 0
        self._mean = 0.0
        self._m2 = 0.0
        self._t_first = math.nan
        self._t_last = math.nan
        self._tilt_n = 0
        self._roll_mean = 0.0
        self._roll_m2 = 0.0
        self._pitch_mean = 0.0
        self._pitch_m2 = 0.0

    def add(self, t: float, rate: float) -> None:
        """Add one gyro sample (time in s, rate in rad/s); NaN/inf are refused."""
        if not (math.isfinite(t) and math.isfinite(rate)):
            raise EstimationError(f"non-finite gyro sample t={t!r} rate={rate!r}")
        if self._n == 0:
            self._t_first = t
        self._t_last = t
        self._n += 1
        delta = rate - self._mean
        self._mean += delta / self._n
        self._m2 += delta * (rate - self._mean)
        self._partial_sum += rate
        self._partial_n += 1
        if self._partial_n == self._batch_len:
            self._batches.append(self._partial_sum)
            self._partial_sum = 0.0
            self._partial_n = 0
            if len(self._batches) == 2 * self._batch_count:
                b = self._batches
                self._batches = [b[i] + b[i + 1] for i in range(0, len(b), 2)]
                self._batch_len *= 2

    def add_many(self, t: ArrayLike, rate: ArrayLike) -> None:
        """Add many samples (same result as repeated add(), vectorised)."""
        ts = np.asarray(t, dtype=float).ravel()
        rs = np.asarray(rate, dtype=float).ravel()
        if ts.shape != rs.shape:
            raise ValueError("t and rate must have the same length")
        if ts.size == 0:
            return
        if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(rs))):
            raise EstimationError("non-finite gyro sample in batch")
        if self._n == 0:
            self._t_first = float(ts[0])
        self._t_last = float(ts[-1])
        # Chan et al. merge of (count, mean, M2)
        n_b = rs.size
        mean_b = float(rs.mean())
        m2_b = float(((rs - mean_b) ** 2).sum())
        n_tot = self._n + n_b
        delta = mean_b - self._mean
        self._mean += delta * n_b / n_tot
        self._m2 += m2_b + delta * delta * self._n * n_b / n_tot
        self._n = n_tot
        i = 0
        while i < n_b:
            need = self._batch_len - self._partial_n
            if self._partial_n or n_b - i < self._batch_len:
                take = min(need, n_b - i)
                self._partial_sum += float(rs[i : i + take].sum())
                self._partial_n += take
                i += take
                if self._partial_n == self._batch_len:
                    self._batches.append(self._partial_sum)
                    self._partial_sum = 0.0
                    self._partial_n = 0
            else:
                room = 2 * self._batch_count - len(self._batches)
                k = min(room, (n_b - i) // self._batch_len)
                chunk = rs[i : i + k * self._batch_len].reshape(k, self._batch_len)
                self._batches.extend(chunk.sum(axis=1).tolist())
                i += k * self._batch_len
            if len(self._batches) == 2 * self._batch_count:
                b = self._batches
                self._batches = [b[j] + b[j + 1] for j in range(0, len(b), 2)]
                self._batch_len *= 2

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
        """Many dwells at once: row r holds what add_many(t[r], rate[r]) and add_tilt() of each
        (roll[r, j], pitch[r, j]) would have accumulated (same batches; sums to rounding).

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
        # add() merges neighbours whenever 2·batch_count batches are complete: the batch length
        # ends as the smallest power of two leaving fewer complete batches than that
        batch_len = 1
        while n // batch_len >= 2 * batch_count:
            batch_len *= 2
        k = n // batch_len
        sums = rs[:, : k * batch_len].reshape(rows, k, batch_len).sum(axis=2)
        mean = rs.mean(axis=1)
        m2 = ((rs - mean[:, None]) ** 2).sum(axis=1)
        partial = rs[:, k * batch_len :].sum(axis=1)
        tilt: tuple[np.ndarray, np.ndarray] | None = None
        if roll is not None and pitch is not None:
            rl = np.atleast_2d(np.asarray(roll, dtype=float))
            pt = np.atleast_2d(np.asarray(pitch, dtype=float))
            if not (np.all(np.isfinite(rl)) and np.all(np.isfinite(pt))):
                raise EstimationError("non-finite tilt sample in batch")
            tilt = rl, pt
        out = []
        for r in range(rows):
            acc = cls(float(angles[r]), batch_count, role)
            acc._n, acc._mean, acc._m2 = n, float(mean[r]), float(m2[r])
            acc._batches, acc._batch_len = sums[r].tolist(), batch_len
            acc._partial_sum, acc._partial_n = float(partial[r]), n - k * batch_len
            if n:
                acc._t_first, acc._t_last = float(ts[r, 0]), float(ts[r, -1])
            if tilt is not None and tilt[0].shape[1]:
                rl, p = tilt[0][r], tilt[1][r]
                acc._tilt_n = p.size
                acc._roll_mean, acc._pitch_mean = float(rl.mean()), float(p.mean())
                acc._roll_m2 = float(((rl - acc._roll_mean) ** 2).sum())
                acc._pitch_m2 = float(((p - acc._pitch_mean) ** 2).sum())
            out.append(acc)
        return out

    def add_tilt(self, roll: float, pitch: float) -> None:
        """Add one inclinometer sample (rad)."""
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            raise EstimationError(f"non-finite tilt sample roll={roll!r} pitch={pitch!r}")
        self._tilt_n += 1
        dr = roll - self._roll_mean
        self._roll_mean += dr / self._tilt_n
        self._roll_m2 += dr * (roll - self._roll_mean)
        d = pitch - self._pitch_mean
        self._pitch_mean += d / self._tilt_n
        self._pitch_m2 += d * (pitch - self._pitch_mean)

    @property
    def count(self) -> int:
        """Number of gyro samples so far."""
        return self._n

    @property
    def mean(self) -> float:
        """Mean rate so far (rad/s), NaN when empty."""
        return self._mean if self._n else math.nan

    @property
    def std(self) -> float:
        """Per-sample standard deviation so far (rad/s), NaN with fewer than 2 samples."""
        return math.sqrt(self._m2 / (self._n - 1)) if self._n > 1 else math.nan

    def finish(self, arw_floor: float = 0.0) -> Dwell:
        """Close the dwell.

        Args:
            arw_floor: configured ARW N (rad/√s): the variance of the mean is at least N²/T.

        Returns:
            The Dwell; ``mean_rate_variance`` = max(batch-means estimate, N²/T).

        Raises:
            EstimationError: fewer than 2 samples.
        """
        if self._n < 2:
            raise EstimationError(
                f"dwell at {math.degrees(self.angle):.3f} deg has "
                f"{self._n} gyro samples, need >= 2"
            )
        span = self._t_last - self._t_first
        duration = span * self._n / (self._n - 1)
        if not duration > 0.0:
            raise EstimationError("dwell samples do not advance in time")
        batches = np.asarray(self._batches) / self._batch_len
        if batches.size >= 2:
            var_mean = float(np.var(batches, ddof=1)) * self._batch_len / self._n
        else:
            var_mean = self._m2 / (self._n - 1) / self._n
        var_mean = max(var_mean, arw_floor**2 / duration)
        roll, pitch = self._roll_mean, self._pitch_mean
        k = self._tilt_n
        roll_var = self._roll_m2 / (k - 1) / k if k > 1 else 0.0
        tilt_var = self._pitch_m2 / (k - 1) / k if k > 1 else 0.0
        return Dwell(
            angle=self.angle,
            mean_rate=self._mean,
            mean_rate_variance=var_mean,
            duration=duration,
            t_start=self._t_first,
            t_end=self._t_last,
            sample_count=self._n,
            roll=roll,
            pitch=pitch,
            tilt_variance=tilt_var,
            rate_std=self.std,
            role=self.role,
            roll_variance=roll_var,
        )
