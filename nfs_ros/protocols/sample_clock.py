"""Sample times from a device's frame counter and its configured rate, anchored to the host clock.

Pure code (no rclpy, no serial). A serial device samples on its own crystal; the host only sees
when the bytes arrive, late by a latency that varies (USB polling, the tty, a busy reader). The
clock here stamps sample ``k`` at ``T0 + k·P``: evenly spaced by the device's period ``P``, so a
dropped frame (its counter skips) leaves a gap of whole periods instead of shifting the stamps.

Arrival = sample time + latency, and the latency is never below the link's floor; a late arrival
says nothing about the sample time. So the anchor is the *lower envelope* of the arrivals: over
each window (``window_s``) the earliest arrival against the nominal grid is one point, and the
lower convex hull of the last ``history`` windows' points gives the line ``T0 + k·P`` that no
arrival precedes (its slope: the crystal's error, bounded by ``max_drift_ppm``; the hull edge under
the points' mean, the line closest to them from below). The stamps follow that line smoothly:

- acquisition (the first 2 s): the phase steps to its earliest arrival; the stamps
  of that window are not yet evenly spaced (``locked`` turns true after it);
- then the stamps are only ever *slewed* toward the line (at most ``max_slew_ppm`` of the period
  per sample) and their period follows the line's slope (by at most ``_TRIM_PPM`` per window). A
  late arrival lies above the hull and moves nothing; an arrival earlier than its stamp lowers the
  hull, and the stamps slew back to it: no spacing differs from the period by more than those
  bounds;
- dropped frames: the counter says how many; stamps leave that gap, the spacing is unchanged;
- an outage longer than the counter's cycle (128 frames for the KVH's 0..127) where the counter
  jumped: the lost frames are the counter's largest alias whose stamp is not after the arrival
  (by more than ``reanchor_s``); a counter that continues without a jump is no loss, however late
  the frames come;
- a device without a counter (``counter_modulus`` 0): the index is the elapsed host time in whole
  periods, rounded down (with ``reanchor_s`` of tolerance): a report late by up to a period less
  that tolerance is late, not a loss;
- a silence is no reason to move the stamps (the reader may have been starved): a device that
  restarted is the caller's to see (the KVH flags its first frames after a power-up invalid) and
  to reset() the clock for;
- a gross error (a device that restarted its counter, a wrong alias): a chunk arriving more than
  ``reanchor_s`` before its stamp, or ``_LATE_WINDOWS`` windows in a row whose earliest arrival is
  later than the stamps by more, re-anchor the clock (one phase step, counted; the hull starts
  anew).

Host clock steps are not seen here: feed monotonic arrival times and map them to the wall clock
outside (the drivers do, and count the steps).
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class SampleClockConfig:
    """How to reconstruct the sample times of one stream.

    Attributes:
        rate_hz: the device's configured sample rate.
        counter_modulus: the frame counter's cycle (128 for the KVH's 0..127); 0: no counter.
        window_s: how often the envelope gets a point and the stamps are corrected (device
            time; the acquisition takes 2 s).
        history: windows whose earliest arrivals make the envelope (the slope's baseline).
        max_drift_ppm: bound on the period's correction around the nominal (crystal tolerance).
        max_slew_ppm: bound on the phase correction per sample, in ppm of the period.
        reanchor_s: a phase error beyond this is gross: the clock re-anchors (steps) instead of
            slewing (at once when the stamps run ahead of the arrivals, after 30 windows when
            behind); also the tolerance of the index inferred from the elapsed time.
    """

    rate_hz: float
    counter_modulus: int = 0
    window_s: float = 1.0
    history: int = 120
    max_drift_ppm: float = 500.0
    max_slew_ppm: float = 100.0
    reanchor_s: float = 0.005

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"sample clock rate {self.rate_hz} Hz must be > 0")
        if self.counter_modulus < 0 or self.counter_modulus == 1:
            raise ValueError(f"counter modulus {self.counter_modulus} must be 0 or >= 2")
        if not (self.window_s > 0 and self.reanchor_s > 0 and self.history >= 2):
            raise ValueError("sample clock window_s, reanchor_s must be > 0, history >= 2")


#: The stamp of a sample that must not be published (see SampleClock.stamp).
NO_STAMP = -1
#: Windows in a row with every arrival late by more than reanchor_s before the clock steps ahead
#: (a loaded reader delays every arrival of many windows: that is no reason to move the stamps).
_LATE_WINDOWS = 30
#: The anchor chunk's stamp is put this much before its arrival (more than its latency can be).
_ANCHOR_LEAD_NS = 5e6
#: The acquisition window, s (in samples and in host time).
_ACQUIRE_NS = 2e9
#: Margin of the index inferred from the elapsed time, beyond the stamps' lead seen lately.
_INDEX_MARGIN_NS = 1e6
#: Fraction of the phase error slewed out per window (within max_slew_ppm).
_GAIN_PHASE = 0.5
#: The period moves toward the envelope's slope by at most this much per window, ppm.
_TRIM_PPM = 10.0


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
        self._locked = False
        self._settled = False  # a chunk was stamped since the acquisition's step
        self._anchor_ns = 0  # arrival of the acquisition's first chunk
        self._counter = 0
        self._period = self._nominal
        self._slew = 0.0  # ns added to every sample step while the phase is being corrected
        self._restart_window(count=False)

    @property
    def locked(self) -> bool:
        """Whether the acquisition is over: the stamps handed out from the chunk being stamped
        (or the next) on are evenly spaced (its step is behind them)."""
        return self._anchored and self._locked and self._settled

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
        self._settled = self._locked
        steps = self._steps(counters, arrival_ns)
        if last is not None:
            self._counter = last
        total = sum(steps)
        residual = (arrival_ns - self._base_ns) - (self._t + total * (self._period + self._slew))
        if residual < -self.config.reanchor_s * 1e9:
            # the last frame would be stamped well after it arrived: a gross error (a device
            # that restarted, a wrong alias); slewing would take too long
            self._t += residual
            self._restart_window(count=self._locked)
            residual = 0.0
        out = []
        for s in steps:
            if s > 1:
                self.gaps += 1
                self.lost += s - 1
            self._t += s * (self._period + self._slew)
            out.append(self._hand_out(self._base_ns + round(self._t)))
        self._k += total
        self._track(residual, arrival_ns, total)
        return out

    # ---- internals ----

    def _anchor(self, arrival_ns: int, counter: int | None) -> None:
        # a lead on the first arrival, so that the acquisition step is forward (monotonic)
        self._base_ns, self._t = arrival_ns, -_ANCHOR_LEAD_NS
        self._anchor_ns = arrival_ns
        self._counter = counter if counter is not None else 0
        self._anchored = True
        self._locked = False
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
        # periods from the last stamp to the latest stamp the chunk's last frame can have: its
        # arrival, plus how far the stamps were lately seen ahead of the arrivals and a margin
        # (as small as that: a frame the device sent later than that before its next slot would
        # be taken for the next one)
        ahead = max(0.0, -self.offset_ns, -self._win_min)
        tolerance = min(ahead + _INDEX_MARGIN_NS, self.config.reanchor_s * 1e9)
        most = (arrival_ns - self._base_ns - self._t + tolerance) / self._period
        if isinstance(counters, int):
            total = max(counters, math.floor(most))
            return [total - counters + 1] + [1] * (counters - 1)
        m = self.config.counter_modulus
        steps, prev = [], self._counter
        for c in counters:
            d = (c - prev) % m if m else 1
            steps.append(d or m)  # the same counter again: a whole cycle lost
            prev = c
        # whole counter cycles lost where the counter jumped: the largest alias not after the
        # arrival (a contiguous counter is taken as no loss: a late device, not a lost cycle)
        at = next((i for i, s in enumerate(steps) if s != 1), None)
        extra = math.floor((most - sum(steps)) / m) if m and at is not None else 0
        if at is not None and extra > 0:
            steps[at] += extra * m
        return steps

    def _restart_window(self, *, count: bool) -> None:
        """Start the envelope anew at the current phase (the anchor, or a re-anchor step)."""
        if count:
            self.reanchors += 1
        self._slew = 0.0
        self._k = 0  # index of the last frame since the envelope's origin
        self._origin = self._base_ns + self._t  # ns: the envelope's k = 0 (float, ns)
        self._hull_points: deque[tuple[int, float]] = deque(maxlen=self.config.history)
        self._win_min = math.inf
        self._win_point = (0, math.inf)
        self._win_samples = 0
        self._late_windows = 0

    def _track(self, residual: float, arrival_ns: int, samples: int) -> None:
        """Accumulate the window's earliest arrival; correct at the window's end."""
        self._win_min = min(self._win_min, residual)
        # the earliest arrival against the nominal grid from the origin (the envelope's point)
        y = self._ordinate(self._k, arrival_ns)
        if y < self._win_point[1]:
            self._win_point = (self._k, y)
        self._win_samples += samples
        cfg = self.config
        if self._locked:
            if self._win_samples * self._nominal < cfg.window_s * 1e9:
                return
        elif min(self._win_samples * self._nominal, arrival_ns - self._anchor_ns) < _ACQUIRE_NS:
            return  # (in host time too: a backlog queued before the driver opened comes at once)
        e = self._win_min
        self.offset_ns = e
        point = self._win_point
        self._win_min, self._win_point, self._win_samples = math.inf, (0, math.inf), 0
        # arrivals late by more than reanchor_s for LATE_WINDOWS windows in a row: the model fell
        # behind (a stall that delays every arrival of a few windows is not enough: the frames
        # were late, the counter was right)
        self._late_windows = self._late_windows + 1 if e > cfg.reanchor_s * 1e9 else 0
        if not self._locked or self._late_windows >= _LATE_WINDOWS:
            # acquisition (the phase: onto the window's earliest arrival), or an error too big
            # to slew: one step, and the envelope starts from this window's point
            k, y = point
            arrival = y + self._origin + k * self._nominal
            k -= self._k
            self._t += e
            self._restart_window(count=self._locked)
            self._hull_points.append((k, self._ordinate(k, arrival)))
            self._locked = True
            return
        if self._late_windows:
            # every arrival of the window late by more than reanchor_s: a loaded reader (or the
            # model fell behind, see above); either way no point for the envelope, no correction
            self._slew = 0.0
            return
        self._hull_points.append(point)
        slope, intercept = self._envelope()
        # the period toward the envelope's slope, a little per window (a smooth trim)
        trim = _TRIM_PPM * 1e-6 * self._nominal
        target = self._nominal + slope
        self._period += min(max(target - self._period, -trim), trim)
        # the phase toward the envelope, slewed
        error = (self._origin + self._k * self._nominal + intercept + slope * self._k) - (
            self._base_ns + self._t
        )
        bound = cfg.max_slew_ppm * 1e-6 * self._nominal
        self._slew = min(max(_GAIN_PHASE * error / self._win_n(), -bound), bound)
        # keep the float part small (ns resolution over days)
        whole = int(self._t)
        self._base_ns += whole
        self._t -= whole

    def _ordinate(self, k: int, arrival: float) -> float:
        """The arrival of index ``k`` against the nominal grid from the envelope's origin."""
        return (arrival - self._origin) - k * self._nominal

    def _win_n(self) -> float:
        """Samples in one window."""
        return max(1.0, self.config.window_s * 1e9 / self._nominal)

    def _envelope(self) -> tuple[float, float]:
        """(slope ns per sample against the nominal, intercept ns) of the line under every
        window's earliest arrival: the lower hull's edge under the points' mean index (the line
        below every point whose mean distance to them is least); with one point, the current
        period's slope through it."""
        pts = list(self._hull_points)
        bound = self.config.max_drift_ppm * 1e-6 * self._nominal
        current = self._period - self._nominal
        if len(pts) < 2:
            return current, min(y - current * k for k, y in pts)
        hull: list[tuple[int, float]] = []
        for p in pts:  # monotone chain, lower hull (the indices increase)
            while len(hull) >= 2 and _cross(hull[-2], hull[-1], p) <= 0:
                hull.pop()
            hull.append(p)
        mean = sum(k for k, _ in pts) / len(pts)
        slope = current
        for (k0, y0), (k1, y1) in itertools.pairwise(hull):
            if k1 >= mean:
                slope = (y1 - y0) / (k1 - k0)
                break
        slope = min(max(slope, -bound), bound)
        return slope, min(y - slope * k for k, y in pts)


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


def _cross(o: tuple[int, float], a: tuple[int, float], b: tuple[int, float]) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
