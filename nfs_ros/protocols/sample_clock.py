"""Sample times from a device's frame counter and its configured rate, anchored to the host clock.

Pure code (no rclpy, no serial). A serial device samples on its own crystal; the host only sees
when the bytes arrive, late by a latency that varies (USB polling, the tty, a busy reader). The
clock here stamps sample ``k`` at ``T0 + k·P``: evenly spaced by the device's period ``P``, so a
dropped frame (its counter skips) leaves a gap instead of shifting the following stamps.

The model is anchored to the host by the *earliest* arrivals: over each window (``window_s``) the
smallest residual ``arrival − stamp`` of a read chunk's last frame (the frame read closest to its
writing) is the model's phase error against the link's minimum latency. A second-order loop
corrects it: the phase is slewed (at most ``max_slew_ppm`` of the period per sample, so the
spacing never jumps) and the period is trimmed (the device's crystal error, bounded by
``max_drift_ppm`` around the nominal period). The stamps therefore track the device's sample
times plus the link's minimum latency (at least the frame's transmission time), with a bounded
error:

- acquisition (two windows of at most 1 s): the phase steps to the first window's earliest
  arrival, then the period is set from the second window's phase error (and the phase steps
  again); the stamps of these first seconds are not yet evenly spaced;
- dropped frames: the counter says how many; stamps leave that gap, the spacing is unchanged;
- an outage longer than half the counter's cycle (64 frames for the KVH's 0..127) where the
  counter jumped: the number of lost frames is the counter's alias nearest to the elapsed host
  time (a counter that continues without a jump is no loss, however late the frames come);
- a chunk that arrives before its stamp by more than ``reanchor_s``, or ten windows in a row whose
  earliest arrival is later than the stamps by more: the clock re-anchors (one phase step,
  counted); smaller errors are slewed;
- a device without a counter (``counter_modulus`` 0): the index comes from the elapsed host time
  rounded to whole periods, which is right while the latency varies by less than half a period.

Host clock steps are not seen here: feed monotonic arrival times and map them to the wall clock
outside (the drivers do, and count the steps).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SampleClockConfig:
    """How to reconstruct the sample times of one stream.

    Attributes:
        rate_hz: the device's configured sample rate.
        counter_modulus: the frame counter's cycle (128 for the KVH's 0..127); 0: no counter.
        window_s: how often the phase and period are re-estimated (device time; the first
            window, the acquisition, is at most 1 s).
        max_drift_ppm: bound on the period's correction around the nominal (crystal tolerance).
        max_slew_ppm: bound on the phase correction per sample, in ppm of the period.
        reanchor_s: a phase error beyond this makes the clock re-anchor (step) instead of slew
            (at once when the stamps run ahead of the arrivals, after ten windows when behind).
    """

    rate_hz: float
    counter_modulus: int = 0
    window_s: float = 1.0
    max_drift_ppm: float = 500.0
    max_slew_ppm: float = 100.0
    reanchor_s: float = 0.001

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"sample clock rate {self.rate_hz} Hz must be > 0")
        if self.counter_modulus < 0 or self.counter_modulus == 1:
            raise ValueError(f"counter modulus {self.counter_modulus} must be 0 or >= 2")
        if not (self.window_s > 0 and self.reanchor_s > 0):
            raise ValueError("sample clock window_s and reanchor_s must be > 0")


#: The stamp of a sample that must not be published (see SampleClock.stamp).
NO_STAMP = -1
#: Stages: acquire the phase (one window), then the period (one window), then track.
_PHASE, _PERIOD, _TRACKING = 0, 1, 2
#: Windows in a row with every arrival late by more than reanchor_s before the clock steps ahead.
_LATE_WINDOWS = 10
#: The anchor chunk's stamp is put this much before its arrival (more than its latency can be).
_ANCHOR_LEAD_NS = 5e6
#: Loop gains per window (a critically damped second-order loop: double pole at 0.75).
_GAIN_PHASE = 0.5
_GAIN_PERIOD = 0.0625
#: Gain on the measured frequency error while the phase slew saturates (see SampleClock._track).
_GAIN_FREQUENCY = 0.125


class SampleClock:
    """Stamps for the frames of one stream, read chunk by read chunk.

    Attributes:
        gaps: times the index skipped (frames lost on the link or flagged by the device).
        lost: frames those gaps span.
        reanchors: phase steps after acquisition (outages, a device that restarted, ...).
        overlapped: samples given NO_STAMP: after a phase step back their stamps would not
            have been after ones already handed out.
        offset_ns: the last window's earliest residual (arrival − stamp): the phase error.
    """

    def __init__(self, config: SampleClockConfig) -> None:
        """A clock that anchors on its first chunk."""
        self.config = config
        self._nominal = 1e9 / config.rate_hz
        self.gaps = 0
        self.lost = 0
        self.reanchors = 0
        self.offset_ns = 0.0
        self.overlapped = 0
        self._last_out = -(2**62)  # the last stamp handed out (kept across resets)
        self.reset()

    def reset(self) -> None:
        """Forget the anchor (after a reconnect or reconfiguration: the counter restarts)."""
        self._base_ns = 0  # integer ns: stamps are base + round(t)
        self._t = 0.0  # ns since base: stamp of the last index
        self._anchored = False
        self._stage = _PHASE
        self._counter = 0
        self._period = self._nominal
        self._slew = 0.0  # ns added to every sample step while the phase is being corrected
        self._win_min = math.inf
        self._win_samples = 0

    @property
    def locked(self) -> bool:
        """Whether the acquisition is over: from here on the stamps are evenly spaced."""
        return self._anchored and self._stage == _TRACKING

    @property
    def drift_ppm(self) -> float:
        """The device clock's estimated rate error, ppm (positive: the device runs slow)."""
        return (self._period / self._nominal - 1.0) * 1e6

    def stamp(self, counters: Sequence[int] | int, arrival_ns: int) -> list[int]:
        """Stamps (integer ns) for one chunk of frames.

        Args:
            counters: each frame's counter value, in order; or, for a device without a
                counter, the number of frames.
            arrival_ns: when the chunk's last byte arrived (a monotonic clock).

        Returns:
            One stamp per frame, increasing; a gap where the counter skipped; NO_STAMP (not to
            be published) for a frame that would not come after the stamps already handed out.
        """
        n = counters if isinstance(counters, int) else len(counters)
        if n <= 0:
            return []
        last = None if isinstance(counters, int) else counters[-1]
        if not self._anchored:
            self._anchor(arrival_ns, last)
            return self._backdate([1] * (n - 1) + [0])
        steps = self._steps(counters, arrival_ns)
        if last is not None:
            self._counter = last
        step = self._period + self._slew
        residual = (arrival_ns - self._base_ns) - (self._t + sum(steps) * step)
        if residual < -self.config.reanchor_s * 1e9:
            # the last frame would be stamped after it arrived: the model ran ahead
            self._t += residual
            self._restart_window(count=True)
            residual = 0.0
        out = []
        for s in steps:
            if s > 1:
                self.gaps += 1
                self.lost += s - 1
            self._t += s * (self._period + self._slew)
            out.append(self._hand_out(self._base_ns + round(self._t)))
        self._track(residual, sum(steps))
        return out

    # ---- internals ----

    def _anchor(self, arrival_ns: int, counter: int | None) -> None:
        # a lead on the first arrival, so that the acquisition step is forward (monotonic)
        self._base_ns, self._t = arrival_ns, -_ANCHOR_LEAD_NS
        self._counter = counter if counter is not None else 0
        self._anchored = True
        self._stage = _PHASE
        self._restart_window(count=False)

    def _backdate(self, steps_after: list[int]) -> list[int]:
        """Stamps of a chunk whose last frame is at ``_t``, earlier ones one period apart each."""
        remaining = sum(steps_after)
        out = []
        for s in steps_after:
            out.append(self._hand_out(self._base_ns + round(self._t - remaining * self._period)))
            remaining -= s
        return out

    def _hand_out(self, stamp: int) -> int:
        """``stamp``, or NO_STAMP when it is not after the last one handed out (after a phase
        step back: those samples overlap stamps already given; dropped, never squeezed)."""
        if stamp <= self._last_out:
            self.overlapped += 1
            return NO_STAMP
        self._last_out = stamp
        return stamp

    def _steps(self, counters: Sequence[int] | int, arrival_ns: int) -> list[int]:
        """Index increments of every frame of the chunk (each >= 1)."""
        elapsed = (arrival_ns - self._base_ns - self._t) / self._period  # in periods
        if isinstance(counters, int):
            total = max(counters, round(elapsed))
            return [total - counters + 1] + [1] * (counters - 1)
        m = self.config.counter_modulus
        steps, prev = [], self._counter
        for c in counters:
            d = (c - prev) % m if m else 1
            steps.append(d or m)  # the same counter again: a whole cycle lost
            prev = c
        # whole counter cycles lost where the counter jumped: the alias nearest to the elapsed
        # host time (a contiguous counter is taken as no loss: a late device, not a lost cycle)
        at = next((i for i, s in enumerate(steps) if s != 1), None)
        extra = round((elapsed - sum(steps)) / m) if m and at is not None else 0
        if at is not None and extra > 0:
            steps[at] += extra * m
        return steps

    def _restart_window(self, *, count: bool) -> None:
        if count:
            self.reanchors += 1
        self._slew = 0.0
        self._prev_e = 0.0  # the phase was just put on the earliest arrival
        self._win_min = math.inf
        self._win_samples = 0
        self._late_windows = 0

    def _track(self, residual: float, samples: int) -> None:
        """Accumulate the window's earliest residual; correct at the window's end."""
        self._win_min = min(self._win_min, residual)
        self._win_samples += samples
        cfg = self.config
        window = cfg.window_s if self._stage == _TRACKING else min(1.0, cfg.window_s)
        if self._win_samples * self._nominal < window * 1e9:
            return
        e, n = self._win_min, self._win_samples
        self.offset_ns = e
        bound = cfg.max_drift_ppm * 1e-6 * self._nominal
        # arrivals late by more than reanchor_s for LATE_WINDOWS windows in a row: the model fell
        # behind (a stall that delays every arrival of a few windows is not enough: the frames
        # were late, the counter was right)
        self._late_windows = self._late_windows + 1 if e > cfg.reanchor_s * 1e9 else 0
        if self._stage != _TRACKING or self._late_windows >= _LATE_WINDOWS:
            # acquisition: the phase (the anchor chunk's own latency), then the period from the
            # phase error of one window; or, later, an error too big to slew
            if self._stage == _PERIOD:
                period = self._period + e / n
                self._period = min(max(period, self._nominal - bound), self._nominal + bound)
            self._t += e
            self._restart_window(count=self._stage == _TRACKING)
            self._stage = min(self._stage + 1, _TRACKING)
            return
        slew_bound = cfg.max_slew_ppm * 1e-6 * self._nominal
        # the period's error, seen in how the phase error moved beyond what the slew explains
        freq_error = (e - self._prev_e) / n + self._slew
        slew = _GAIN_PHASE * e / n
        self._slew = min(max(slew, -slew_bound), slew_bound)
        # Saturated, integrating the phase error would wind up (a phase offset being slewed out
        # is no period error), and not trimming at all would trap a period error beyond the
        # slew's bound (a rough acquisition: the phase runs off to a step). So trim by the
        # measured frequency error then (zero for a pure phase offset).
        saturated = abs(slew) > slew_bound
        trim = _GAIN_FREQUENCY * freq_error if saturated else _GAIN_PERIOD * e / n
        self._period = min(max(self._period + trim, self._nominal - bound), self._nominal + bound)
        self._prev_e = e
        self._win_min = math.inf
        self._win_samples = 0
        # keep the float part small (ns resolution over days)
        whole = int(self._t)
        self._base_ns += whole
        self._t -= whole


class WallClockMap:
    """Monotonic ns -> the node's clock (ROS time), following that clock's steps.

    The wall clock minus the monotonic one is constant except when the wall clock is set (a
    step: NTP slews both clocks alike). It is read for every chunk, between two monotonic
    readings; a reading whose bracket is wider than ``bracket_ns`` (the thread was preempted
    between the reads) is not used. A change beyond ``step_ns`` seen in two readings in a row is
    a step, applied at once and counted (stamps jump with the clock, as a user of that clock
    expects); smaller differences are the jitter of reading two clocks and are ignored.

    Attributes:
        steps: wall-clock steps seen.
    """

    def __init__(self, step_ns: int = 1_000_000, bracket_ns: int = 100_000) -> None:
        """A map that takes its offset from the first good reading."""
        self.step_ns = step_ns
        self.bracket_ns = bracket_ns
        self.steps = 0
        self._offset: int | None = None
        self._candidate: int | None = None

    def observe(self, mono_before_ns: int, wall_ns: int, mono_after_ns: int) -> None:
        """One reading of the wall clock between two readings of the monotonic one."""
        offset = wall_ns - (mono_before_ns + mono_after_ns) // 2
        if self._offset is None:
            self._offset = offset  # the first reading in any case (refined by a step if off)
        elif mono_after_ns - mono_before_ns > self.bracket_ns:
            return
        elif abs(offset - self._offset) <= self.step_ns:
            self._candidate = None
        elif self._candidate is not None and abs(offset - self._candidate) <= self.step_ns:
            self._offset, self._candidate = offset, None
            self.steps += 1
        else:
            self._candidate = offset

    def to_wall(self, mono_ns: Sequence[int]) -> list[int]:
        """``mono_ns`` on the wall clock (call observe() first)."""
        offset = self._offset or 0
        return [t + offset if t != NO_STAMP else NO_STAMP for t in mono_ns]


def clock_values(clock: SampleClock | None, wall: WallClockMap) -> dict[str, object]:
    """The stamping counters a driver puts in /diagnostics."""
    if clock is None:
        return {}
    return {
        "clock_locked": clock.locked,
        "stamp_gaps": clock.gaps,
        "stamp_gap_samples": clock.lost,
        "clock_offset_us": round(clock.offset_ns / 1e3, 1),
        "clock_drift_ppm": round(clock.drift_ppm, 2),
        "clock_reanchors": clock.reanchors,
        "stamp_overlap_dropped": clock.overlapped,
        "wall_clock_steps": wall.steps,
    }
