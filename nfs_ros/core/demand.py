"""Accuracy on demand: how long to measure and where, until the predicted σ reaches a target.

A fix on demand starts with three short coarse stops (0°, 90°, 180°: enough to place the axis),
then measures with the sensitive axis east and west: the schedule whose white-noise error is the
Cramér–Rao minimum N/(Ω_h·√T) (THEORY.md), with the scale-factor and latitude errors (∝ cot γ)
vanishing there. The fine stage runs in legs of pairs A B | B A | A B ... (a repeated side extends
the dwell in place, without a move; the order cancels a linear drift as 0-180-180-0 does).

At the start of every pair the heading and its predicted σ (estimators.solve over the dwells so
far, with the gyro noise pooled from the data as the fix itself is solved) re-plan the pair: the
side angles from the latest heading, the length from the white-noise time the σ still needs. The
driver (the orchestrator's sequence, or a simulation) asks :meth:`DemandPlanner.stop` every
CHECK_PERIOD s of measuring; the fix ends with one of the STOP_* reasons:

- ``target``: the predicted σ is at or below the target;
- ``max_time``: the budget leaves no room for more measuring (moves and settling included);
- ``floor``: the sources that time does not reduce (tilt, indexing, latitude...) already
  exceed the target after a fine pair: more measuring cannot reach it.

Nothing here runs a clock or a device: the driver tells the planner what time it is and where
the table stands, so the same decisions run live, from a simulator and in the benchmark.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from nfs_ros.core.estimators import batch_input, noise_level, solve
from nfs_ros.core.schemes import PlannedPosition
from nfs_ros.core.types import Dwell, ErrorModel, Fix
from nfs_ros.core.units import EARTH_RATE, angle_between, wrap_2pi
from nfs_ros.errors import EstimationError

STOP_PLAN = "plan"  # a fixed scheme: its plan done
STOP_TARGET = "target"
STOP_MAX_TIME = "max_time"
STOP_FLOOR = "floor"
STOP_REASONS = (STOP_PLAN, STOP_TARGET, STOP_MAX_TIME, STOP_FLOOR)

#: s of measuring between two looks at the predicted σ within a dwell.
CHECK_PERIOD = 1.0
#: The next look comes at this share of the time the last one predicted the target to need,
#: and after LOOK_MAX_GAP s of measuring at the latest (the feedback's σ stays fresh).
LOOK_EARLY = 0.9
LOOK_MAX_GAP = 10.0
SIDE = math.radians(30.0)  # a dwell within this of east (west) counts as measured there
#: The coarse stops take this share of the white-noise time the target needs, COARSE_MIN_DWELL
#: at least (their data count in the fix, each second worth about half a fine one). They only
#: place the east-west axis: 3 x 1 s give the heading to a few degrees at KVH grade, and an axis
#: 5° off costs under 1 % of a fine dwell's worth (cos² 5°); the fine pairs re-plan from there.
COARSE_SHARE = 0.03
COARSE_MIN_DWELL = 1.0  # s per coarse position at least (the segmenter keeps ≥ min_dwell)
COARSE_MAX_DWELL = 60.0  # s per coarse position at most
LEG_MIN = 2.0  # s, the shortest fine leg planned
#: A pair measures this share of the time the target still needs: A B | B A | ... in legs of
#: a quarter each, a linear drift cancels (0-180-180-0) and the second pair re-plans the first.
PAIR_SHARE = 0.5
#: Stop this far (s) before the budget: the last samples in flight and the solve.
END_MARGIN = 3.0
#: Stop once σ ≤ target·(1 − STOP_MARGIN): the final solve over the closed dwells (its last
#: samples trimmed to the last joint state) must still meet the target.
STOP_MARGIN = 0.002
SCHEME = "adaptive"  # what an on-demand fix is solved and named as
#: The budget terms measuring longer reduces: the white noise and the drifting bias (bias
#: instability, rate random walk, drift: what the bias does between dwells is the more
#: uncertain the shorter and fewer they are); every other term is the floor.
TIME_REDUCED = ("noise", "drift")
#: Three coarse stops (the heading and the bias from the fewest), the first where the table
#: stands: 180° of travel, and the nearer fine side is at most 90° from the last.
COARSE_ANGLES = tuple(math.radians(a) for a in (0.0, 90.0, 180.0))
SAME_ANGLE = math.radians(1.0)  # the table within this of a side: measure there, no move


@dataclass(frozen=True)
class Demand:
    """What a request on demand asks: target σ (rad, 0 = none: the best within the budget) and
    the budget (s of the whole fix, moves and settling included)."""

    target: float
    budget: float


@dataclass(frozen=True)
class Prediction:
    """The fix the dwells so far give, and its σ split into what time reduces and what not.

    Attributes:
        fix: the fix (azimuth, variance, budget).
        sigma: predicted 1σ of the heading (rad).
        noise_sigma: the part measuring longer reduces (rad): white noise (as 1/√T) and the
            drifting bias (TIME_REDUCED).
        floor_sigma: every other source (rad).
        density: the white-noise density N² the fix used (estimators.noise_level: the
            configured ARW² unless the data show significantly more; (rad/s)²·s).
    """

    fix: Fix
    sigma: float
    noise_sigma: float
    floor_sigma: float
    density: float


def predict(dwells: Sequence[Dwell], latitude: float, errors: ErrorModel) -> Prediction | None:
    """The fix over ``dwells`` (the open one's snapshot included), None when it cannot be solved
    yet (too few positions, a misfit)."""
    try:
        fix = solve(SCHEME, dwells, latitude=latitude, errors=errors)
    except EstimationError:
        return None
    noise = sum(fix.budget.get(k, 0.0) for k in TIME_REDUCED)
    return Prediction(
        fix=fix,
        sigma=math.sqrt(fix.variance),
        noise_sigma=math.sqrt(noise),
        floor_sigma=math.sqrt(max(fix.variance - noise, 0.0)),
        # the fix's own: the configured ARW² unless the data show significantly more (a
        # density pooled from few batches scatters by tens of % and would plan legs too long)
        density=float(noise_level(batch_input(dwells, latitude), errors)[0]),
    )


def white_time(sigma: float, density: float, latitude: float) -> float:
    """s of east-west measuring whose white-noise σ is ``sigma``: (N/(Ω_h·σ))² (the Cramér–Rao
    minimum of every schedule)."""
    omh = EARTH_RATE * math.cos(latitude)
    return math.inf if sigma <= 0.0 or omh <= 0.0 else density / (omh * sigma) ** 2


@dataclass(frozen=True)
class Leg:
    """The next fine leg: turntable angle, seconds to add, and whether it extends the dwell the
    table stands at (no move) or starts a new one."""

    angle: float
    dwell: float
    extend: bool


class DemandPlanner:
    """The decisions of one fix on demand (see the module docstring)."""

    def __init__(
        self,
        demand: Demand,
        *,
        latitude: float,
        errors: ErrorModel,
        min_dwell: float = 0.0,
    ) -> None:
        self.demand = demand
        self.latitude = latitude
        self.errors = errors
        self.min_dwell = min_dwell
        self.prediction: Prediction | None = None  # the latest look
        self.pairs_done = 0  # fine pairs completed
        self._pairs_started = 0
        self._next_look = 0.0  # s of measuring at which stop() solves again
        self._leg_in_pair = 0  # 0: next leg starts a pair, 1: its second leg comes next
        self._pair_dwell = 0.0
        self._sides: tuple[float, float] = (0.0, math.pi)  # (A, B) of the pair under way

    # -- the plan ------------------------------------------------------------------------------

    def coarse_plan(self) -> list[PlannedPosition]:
        """The COARSE_ANGLES; each a share of the time the target needs (from the configured
        ARW), or of the budget when that is shorter or there is no target."""
        need = self.demand.budget
        if self.demand.target > 0.0:
            need = min(need, white_time(self.demand.target, self.errors.arw**2, self.latitude))
        each = COARSE_SHARE * need / len(COARSE_ANGLES)
        each = min(max(each, COARSE_MIN_DWELL, self.min_dwell), COARSE_MAX_DWELL)
        return [PlannedPosition(angle, each, "coarse") for angle in COARSE_ANGLES]

    def next_leg(
        self, dwells: Sequence[Dwell], here: float, remaining: float, move_cost: float
    ) -> Leg:
        """The leg after the dwells so far (the last one complete or its snapshot).

        Args:
            dwells: every dwell so far, in order.
            here: the turntable angle now (rad).
            remaining: s of budget left (END_MARGIN not yet taken off).
            move_cost: s a move to the other side plus settling takes (the worst seen so far).
        """
        left = remaining - END_MARGIN
        self._next_look = 0.0  # the first look in a leg solves (the side changed)
        if self._leg_in_pair == 1:  # the pair's second leg: the other side, as long as the first
            self._leg_in_pair = 0
            if left - move_cost >= LEG_MIN:
                return Leg(self._sides[1], min(self._pair_dwell, left - move_cost), False)
            return Leg(here, max(left, 0.0), True)  # no room for the move: stay and measure
        if self._pairs_started:
            self.pairs_done += 1
        prediction = predict(dwells, self.latitude, self.errors) or self.prediction
        if prediction is None:
            raise EstimationError("on demand: the coarse stage gives no heading to plan from")
        east = wrap_2pi(prediction.fix.azimuth - math.pi / 2)  # θ with the axis east
        west = wrap_2pi(east + math.pi)
        near_east = angle_between(here, east) <= angle_between(here, west)
        first, second = (east, west) if near_east else (west, east)
        # A B | B A: a pair after the first starts where the table stands (the side its last
        # leg measured), extending that dwell; so does the first one when the table is there
        extend = self._pairs_started > 0 or angle_between(here, first) < SAME_ANGLE
        if extend:
            first = here
        need = self._time_needed(prediction)
        room = left - (0.0 if extend else move_cost) - move_cost  # both legs and their moves
        if room / 2.0 < LEG_MIN:  # no room for a balanced pair: measure here to the end
            return Leg(here, max(left, 0.0), True)
        self._sides = (first, second)
        self._pair_dwell = min(max(LEG_MIN, PAIR_SHARE * need / 2.0), room / 2.0)
        self._leg_in_pair = 1
        self._pairs_started += 1
        return Leg(first, self._pair_dwell, extend)

    def _time_needed(self, prediction: Prediction) -> float:
        """Seconds of east-west measuring the target still needs (the rest of the budget when
        there is no target)."""
        target = self.demand.target * (1.0 - STOP_MARGIN)
        if target <= 0.0:
            return math.inf
        white = target**2 - prediction.floor_sigma**2
        if white <= 0.0:
            return LEG_MIN * 2.0  # the floor decides (stop() says so after this pair)
        # the configured ARW's density, not the data's: a short dwell just after a move scatters
        # more (the stage's ringing left after the settle test: 1.3-2x for 1-s dwells), and a
        # pair sized from that runs far too long; a truly higher density costs one more pair
        density = self.errors.arw**2 if self.errors.arw > 0.0 else prediction.density
        have = prediction.noise_sigma
        return max(
            white_time(math.sqrt(white), density, self.latitude)
            - white_time(have, density, self.latitude),
            0.0,
        )

    # -- the look within a dwell ---------------------------------------------------------------

    def stop(self, dwells: Sequence[Dwell], remaining: float, *, force: bool = False) -> str:
        """A STOP_* reason to end the fix now, or '' to go on measuring.

        The heading is solved again only when due (:meth:`_schedule`): at the time the last look
        predicts the target to be met at, and at least every LOOK_MAX_GAP s of measuring; and
        when ``force``d (the driver does at the end of every leg, before a move).

        Args:
            dwells: every dwell so far, the open one's snapshot last.
            remaining: s of budget left.
            force: look now.
        """
        measured = sum(d.duration for d in dwells)
        if force or measured >= self._next_look:
            prediction = predict(dwells, self.latitude, self.errors)
            if prediction is not None:
                self.prediction = prediction
                target = self.demand.target
                if target > 0.0 and prediction.sigma <= target * (1.0 - STOP_MARGIN):
                    return STOP_TARGET
                if target > 0.0 and self.pairs_done >= 1 and prediction.floor_sigma >= target:
                    return STOP_FLOOR
                self._schedule(prediction, dwells, measured)
        if remaining <= END_MARGIN:
            return STOP_MAX_TIME
        return ""

    def _schedule(self, prediction: Prediction, dwells: Sequence[Dwell], measured: float) -> None:
        """When to look next: the white-noise model of an east-west design (the noise variance
        N²/(Ω_h²·T_eff), T_eff = 4·a·b/(a + b) + c for a s east and b s west, c what the other
        dwells are worth, calibrated on this look) says when the dwell the table stands at meets
        the target; a little before that, and never later than LOOK_MAX_GAP."""
        wait = math.inf
        target = self.demand.target * (1.0 - STOP_MARGIN)
        white = target**2 - prediction.floor_sigma**2
        if target > 0.0 and white > 0.0 and dwells:
            east = wrap_2pi(prediction.fix.azimuth - math.pi / 2)
            a = sum(d.duration for d in dwells if angle_between(d.angle, east) < SIDE)
            b = sum(d.duration for d in dwells if angle_between(d.angle, east + math.pi) < SIDE)
            here = dwells[-1].angle
            if angle_between(here, east + math.pi) < SIDE:
                a, b = b, a  # a: the side the table stands at
            if angle_between(here, east) < SIDE or angle_between(here, east + math.pi) < SIDE:
                have = white_time(prediction.noise_sigma, prediction.density, self.latitude)
                other = have - (4.0 * a * b / (a + b) if a + b > 0.0 else 0.0)
                need = white_time(math.sqrt(white), prediction.density, self.latitude) - other
                if need <= 0.0:
                    wait = 0.0
                elif need < 4.0 * b:  # reachable by measuring on here
                    wait = max(need * b / (4.0 * b - need) - a, 0.0)
        self._next_look = measured + min(max(CHECK_PERIOD, LOOK_EARLY * wait), LOOK_MAX_GAP)

    def progress(self, measured: float) -> float:
        """0..1: measuring so far against measuring so far plus what the target still needs."""
        if self.demand.target <= 0.0 or self.prediction is None:
            return 0.0
        need = self._time_needed(self.prediction)
        return measured / (measured + need) if measured + need > 0.0 else 1.0


def describe_stop(reason: str, demand: Demand, sigma: float, elapsed: float) -> str:
    """The answer's sentence about what ended a fix on demand."""
    target = math.degrees(demand.target)
    got = math.degrees(sigma)
    if reason == STOP_TARGET:
        if got > target * (1.0 + 1e-9):
            # the look that stopped it saw fewer samples than the fix: the few that came in
            # between can tip the noise level over its significance test (estimators.noise_level)
            return (
                f"target {target:.3f} deg predicted at the stop after {elapsed:.0f} s, but the "
                f"fix's sigma is {got:.3f} deg: its last samples raised the noise estimate"
            )
        return f"target {target:.3f} deg reached in {elapsed:.0f} s"
    if reason == STOP_FLOOR:
        return (
            f"target {target:.3f} deg below what time can reach: the sources measuring does not "
            f"reduce (tilt, indexing, latitude) give {got:.3f} deg already"
        )
    if reason == STOP_MAX_TIME:
        if demand.target > 0.0:
            return (
                f"max_time {demand.budget:g} s spent before target {target:.3f} deg "
                f"(predicted {got:.3f} deg)"
            )
        return f"max_time {demand.budget:g} s spent"
    return "plan done"
