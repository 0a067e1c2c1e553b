"""Guards that decide, from the data, that a dwell cannot be trusted (pure, O(1) memory)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from nfs_ros.core.model import FLICKER_ALLAN_FACTOR


@dataclass(frozen=True)
class Disturbance:
    """Why a dwell was rejected: the stamp and a sentence for the user."""

    t: float
    reason: str


class DisturbanceMonitor:
    """Flags a bump during a dwell: a chunk mean far from the other chunks' mean.

    The Earth rate is constant during a dwell, so consecutive chunk means of length τ scatter by
    σ_c = sqrt(N²/τ + σ_sample²/(f·τ)) + 0.664·B at most (white noise plus the bias-instability
    floor). A bump of a vehicle moves one chunk by far more than that. Comparing each finished
    chunk with the mean of all the others so far catches a bump at any point of the dwell.
    The tilt is watched the same way: a change beyond ``tilt_change`` means the platform moved.
    """

    def __init__(
        self,
        *,
        chunk_time: float,
        threshold_sigma: float,
        arw: float,
        bias_instability: float,
        tilt_change: float,
    ) -> None:
        self.chunk_time = chunk_time
        self.threshold_sigma = threshold_sigma
        self._arw = arw
        self._bias_instability = bias_instability
        self._tilt_change = tilt_change
        self.reset()

    def reset(self) -> None:
        """Start a new dwell."""
        self._chunk_start = math.nan
        self._chunk_sum = 0.0
        self._chunk_n = 0
        self._chunks = 0
        self._chunk_mean_sum = 0.0
        self._tilt_ref: tuple[float, float] | None = None
        self.disturbance: Disturbance | None = None

    def add_rate(self, t: float, rate: float, sample_variance: float = 0.0) -> Disturbance | None:
        """One gyro sample of the dwell; returns the disturbance once one is seen."""
        if self.disturbance is not None:
            return self.disturbance
        if math.isnan(self._chunk_start):
            self._chunk_start = t
        if t - self._chunk_start >= self.chunk_time and self._chunk_n >= 2:
            self._close_chunk(t, sample_variance)
            self._chunk_start = t
        self._chunk_sum += rate
        self._chunk_n += 1
        return self.disturbance

    def add_tilt(self, t: float, roll: float, pitch: float) -> Disturbance | None:
        """One tilt sample of the dwell; the first one is the reference."""
        if self.disturbance is not None:
            return self.disturbance
        if self._tilt_ref is None:
            self._tilt_ref = (roll, pitch)
            return None
        change = max(abs(roll - self._tilt_ref[0]), abs(pitch - self._tilt_ref[1]))
        if self._tilt_change > 0.0 and change > self._tilt_change:
            self.disturbance = Disturbance(
                t,
                f"platform tilt changed by {math.degrees(change):.4f} deg during the dwell "
                f"(limit {math.degrees(self._tilt_change):.4f} deg): the vehicle moved",
            )
        return self.disturbance

    def _close_chunk(self, t: float, sample_variance: float) -> None:
        n = self._chunk_n
        mean = self._chunk_sum / n
        span = t - self._chunk_start
        rate_hz = n / span if span > 0 else math.inf
        if self._chunks >= 2:
            others = self._chunk_mean_sum / self._chunks
            white = self._arw**2 / span + sample_variance / max(rate_hz * span, 1.0)
            # the other chunks' mean is itself uncertain: σ of a difference
            sigma = math.sqrt(white * (1.0 + 1.0 / self._chunks))
            sigma += FLICKER_ALLAN_FACTOR * self._bias_instability
            z = abs(mean - others) / sigma if sigma > 0 else math.inf
            if z > self.threshold_sigma:
                self.disturbance = Disturbance(
                    t,
                    f"gyro rate jumped by {z:.1f} sigma during the dwell "
                    f"({math.degrees(mean - others) * 3600:.3f} deg/h over {span:.2f} s): "
                    "the vehicle moved",
                )
        self._chunk_mean_sum += mean
        self._chunks += 1
        self._chunk_sum = 0.0
        self._chunk_n = 0
