"""Header stamps checked before dwells are built from them: one rule live and in replay.

Each stream (gyro, tilt, joint states) must be stamped in the order it arrives (a bag's order is
its receive order). A sample stamped before the latest one of its stream is out of order: it is
dropped and counted, since its true time is unknown and routing it by its stamp would put it in
the wrong dwell (a gyro block stamped 5 s early lands in another position). A step between
consecutive gyro or joint-state stamps longer than ``gap`` (the orchestrator's
``stream_timeout``, the silence that fails a live fix) is a gap: data missing, or a turntable
whose motion nobody saw. The tilt, averaged per dwell, is checked for order only.

Either makes the fix ``reliable = false`` with the reason. A stream whose stamps mostly run
backwards (time reversed), or with more than ``REFUSE_FRACTION`` of its samples out of order,
cannot be trusted at all: the fix is refused.

The check lives in front of :class:`nfs_ros.core.segmenter.DwellSegmenter`, so the orchestrator
and `./nfs replay` apply it without knowing it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from nfs_ros.core.types import Fix
from nfs_ros.errors import EstimationError

#: A stream with more than this fraction of its samples out of order is refused.
REFUSE_FRACTION = 0.1
#: Fewer samples than this are too few to call a stream reversed.
MIN_SAMPLES_FOR_REVERSAL = 10
#: Batches smaller than this are checked sample by sample (the same counts and verdicts).
FEW_SAMPLES = 32


class StampError(EstimationError):
    """The stamps of a stream cannot be trusted (time reversed, mostly out of order)."""


@dataclass
class StreamStamps:
    """The stamp check of one stream (streaming, O(1) memory)."""

    name: str
    gap: float  # s
    count: int = 0
    dropped: int = 0
    latest: float = -math.inf
    max_backward: float = 0.0  # s, the largest step back seen
    gaps: int = 0
    max_gap: float = 0.0  # s
    max_gap_at: float = math.nan  # stamp where the largest gap ends

    def keep(self, t: ArrayLike) -> NDArray[np.bool_]:
        """Mask of the samples of ``t`` (in arrival order) stamped no earlier than every one
        before them; counts the others and the gaps between the kept ones."""
        t = np.asarray(t, dtype=float).ravel()
        if t.size < FEW_SAMPLES:  # the live batches: numpy's per-call cost would dominate
            return np.fromiter(map(self.keep_one, t.tolist()), dtype=bool, count=t.size)
        before = np.maximum.accumulate(np.concatenate(([self.latest], t[:-1])))
        mask = t >= before
        self.count += int(t.size)
        dropped = int(t.size - np.count_nonzero(mask))
        if dropped:
            self.dropped += dropped
            self.max_backward = max(self.max_backward, float(np.max(before[~mask] - t[~mask])))
        kept = t[mask]
        if kept.size:
            steps = kept - np.concatenate(([self.latest], kept[:-1]))
            ends = kept
            if not math.isfinite(self.latest):  # the stream's first sample has no step
                steps, ends = steps[1:], kept[1:]
            wide = steps > self.gap
            if np.any(wide):
                self.gaps += int(np.count_nonzero(wide))
                widest = int(np.argmax(steps))
                if steps[widest] > self.max_gap:
                    self.max_gap, self.max_gap_at = float(steps[widest]), float(ends[widest])
            self.latest = float(kept[-1])
        return mask

    def keep_one(self, t: float) -> bool:
        """:meth:`keep` of a single sample (the scalar path: no arrays per sample)."""
        self.count += 1
        latest = self.latest
        if not t >= latest:
            self.dropped += 1
            self.max_backward = max(self.max_backward, latest - t)
            return False
        step = t - latest
        if step > self.gap and math.isfinite(latest):
            self.gaps += 1
            if step > self.max_gap:
                self.max_gap, self.max_gap_at = step, t
        self.latest = t
        return True

    @property
    def reversed(self) -> bool:
        """Most of the stream's samples stepped backwards: time runs the wrong way."""
        return self.count >= MIN_SAMPLES_FOR_REVERSAL and self.dropped > self.count // 2

    def refusal(self) -> str:
        """Why this stream's stamps cannot support a fix, or ''."""
        if self.reversed:
            return (
                f"{self.name} stamps run backwards ({self.dropped} of {self.count} samples "
                "stamped before the one received before them): time reversed"
            )
        if self.count and self.dropped > REFUSE_FRACTION * self.count:
            return (
                f"{self.name}: {self.dropped} of {self.count} samples out of stamp order "
                f"(up to {self.max_backward:.3f} s back), more than {REFUSE_FRACTION:.0%}"
            )
        return ""

    def warnings(self) -> list[str]:
        """What makes this stream's stamps doubtful (each one sentence)."""
        out = []
        if self.dropped:
            out.append(
                f"{self.name}: {self.dropped} samples stamped up to {self.max_backward:.3f} s "
                "before earlier ones were dropped (stamps out of order)"
            )
        if self.gaps:
            out.append(
                f"{self.name}: {self.gaps} gap(s) in the stamps longer than {self.gap:g} s "
                f"(largest {self.max_gap:.3f} s, ending at {self.max_gap_at:.3f} s)"
            )
        return out


class StampCheck:
    """The stamp checks of the streams a fix is built from."""

    def __init__(self, gap: float) -> None:
        if not gap > 0.0:  # inf: no gap check
            raise ValueError(f"gap must be > 0 s, got {gap!r}")
        self.gyro = StreamStamps("gyro/rate", gap)
        # the tilt is averaged per dwell and may pause while the table moves: order only
        self.tilt = StreamStamps("inclinometer/tilt", math.inf)
        self.joint = StreamStamps("turntable/joint_states", gap)

    @property
    def streams(self) -> tuple[StreamStamps, ...]:
        return (self.gyro, self.tilt, self.joint)

    def refusal(self) -> str:
        """The first stream's reason to refuse the fix, or ''."""
        return next((r for r in (s.refusal() for s in self.streams) if r), "")

    def warnings(self) -> list[str]:
        return [w for stream in self.streams for w in stream.warnings()]

    def apply(self, fix: Fix) -> Fix:
        """``fix`` as these stamps allow: refused, flagged unreliable with the reasons, or as is.

        Raises:
            StampError: a stream's stamps cannot be trusted.
        """
        refusal = self.refusal()
        if refusal:
            raise StampError(f"{refusal}; no fix")
        warnings = self.warnings()
        if not warnings:
            return fix
        text = "; ".join(([fix.warning] if fix.warning else []) + warnings)
        return replace(fix, reliable=False, warning=text)
