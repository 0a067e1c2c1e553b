"""Position schedules of the north-finding schemes (what the turntable does)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from nfs_ros.core.types import SCHEMES
from nfs_ros.core.units import EARTH_RATE, angle_between, wrap_2pi
from nfs_ros.errors import ConfigError

#: Quadrant position dwell as a fraction of dwell_time: it resolves the east/west mirror and,
#: entering the fit with the other dwells, carries the heading near the main axis (γ ≈ θ, θ + π).
QUADRANT_FRACTION = 0.25
#: The adaptive coarse stage: a0 and a0 + 90°, dwell_time/4 each (dwell_time/2 in all). With the
#: gyro bias taken as zero (estimators.coarse_azimuth) the two give the axis's cosine and sine:
#: enough to place the east-west pair, 90° of travel. A bias b moves that placement by about
#: asin(√2·b/Ω_h) and, while that is small, costs σ up to 1/cos of it (the fix solves the bias
#: from every dwell). Where ADAPTIVE_BIAS_SIGMAS σ of the configured bias could move it by more
#: than ADAPTIVE_PLACEMENT_LIMIT (high latitude, a poor gyro) the stage makes a third stop,
#: a0 + 180° (dwell_time/6 each): the bias is then solved before the pair is placed. The
#: DSP-1760 class's 0.5 °/h takes two stops up to 68.7° of latitude.
ADAPTIVE_COARSE_POSITIONS = 2
ADAPTIVE_COARSE_MAX_POSITIONS = 3
ADAPTIVE_COARSE_SHARE = 0.5  # of dwell_time, over the coarse stops
ADAPTIVE_BIAS_SIGMAS = 2.0
ADAPTIVE_PLACEMENT_LIMIT = math.radians(15.0)
#: Positions the adaptive scheme adds after its coarse stage (east, west; dwell_time each).
ADAPTIVE_FINE_POSITIONS = 2


@dataclass(frozen=True)
class PlannedPosition:
    """One turntable stop: angle θ (rad, CCW), dwell (s), role ("main", "quadrant", "coarse",
    "fine")."""

    angle: float
    dwell: float
    role: str


def plan(
    scheme: str,
    dwell_time: float,
    *,
    resolve_quadrant: bool = True,
    positions: int = 4,
    start_angle: float = 0.0,
    coarse_positions: int = ADAPTIVE_COARSE_POSITIONS,
) -> list[PlannedPosition]:
    """The schedule of a scheme.

    Args:
        scheme: one of SCHEMES.
        dwell_time: dwell of each main position (s); the symmetric scheme splits its first
            position in two halves (0-180-0 with T/2, T, T/2); the adaptive coarse stage uses
            ``coarse_positions`` positions a0, a0 + 90° (, a0 + 180°) sharing dwell_time/2
            (its fine stage comes from plan_adaptive_fine).
        resolve_quadrant: add the short 90° position of the two-position schemes.
        positions: number of equally spaced positions of multi_position (≥ 3).
        start_angle: θ of the first position (rad).
        coarse_positions: the adaptive coarse stops, 2 or 3 (:func:`adaptive_coarse_positions`).

    Returns:
        The positions in the order to visit them (for adaptive: the coarse stage only).

    Raises:
        ConfigError: unknown scheme, non-positive dwell, too few positions.
    """
    if coarse_positions not in (ADAPTIVE_COARSE_POSITIONS, ADAPTIVE_COARSE_MAX_POSITIONS):
        raise ConfigError(f"the adaptive coarse stage has 2 or 3 stops, not {coarse_positions!r}")
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme {scheme!r}; known: {', '.join(SCHEMES)}")
    if not (math.isfinite(dwell_time) and dwell_time > 0.0):
        raise ConfigError(f"dwell_time must be > 0 s, got {dwell_time!r}")
    if not math.isfinite(start_angle):
        raise ConfigError("start_angle must be finite")
    a0 = start_angle
    quadrant = [
        PlannedPosition(wrap_2pi(a0 + math.pi / 2), QUADRANT_FRACTION * dwell_time, "quadrant")
    ]
    if scheme == "two_position":
        out = [
            PlannedPosition(wrap_2pi(a0), dwell_time, "main"),
            PlannedPosition(wrap_2pi(a0 + math.pi), dwell_time, "main"),
        ]
        return out + (quadrant if resolve_quadrant else [])
    if scheme == "symmetric_two_position":
        out = [
            PlannedPosition(wrap_2pi(a0), dwell_time / 2, "main"),
            PlannedPosition(wrap_2pi(a0 + math.pi), dwell_time, "main"),
            PlannedPosition(wrap_2pi(a0), dwell_time / 2, "main"),
        ]
        return out + (quadrant if resolve_quadrant else [])
    if scheme == "four_position":
        return _circle(a0, 4, dwell_time, "main")
    if scheme == "multi_position":
        if positions < 3:
            raise ConfigError(f"multi_position needs >= 3 positions, got {positions}")
        return _circle(a0, positions, dwell_time, "main")
    coarse = ADAPTIVE_COARSE_SHARE * dwell_time / coarse_positions
    return [
        PlannedPosition(wrap_2pi(a0 + k * math.pi / 2), coarse, "coarse")
        for k in range(coarse_positions)
    ]


def adaptive_coarse_positions(latitude: float, bias_sigma: float) -> int:
    """The adaptive coarse stops at ``latitude`` (rad) for a gyro whose constant bias has 1σ
    ``bias_sigma`` (rad/s): 2 where ADAPTIVE_BIAS_SIGMAS σ of it moves the placement of the pair
    by at most ADAPTIVE_PLACEMENT_LIMIT (√2·kσ ≤ sin(limit)·Ω_h), else 3; 3 for an unknown
    (NaN) latitude."""
    omega_h = EARTH_RATE * abs(math.cos(latitude)) if math.isfinite(latitude) else 0.0
    reach = math.sqrt(2.0) * ADAPTIVE_BIAS_SIGMAS * bias_sigma
    small = reach <= math.sin(ADAPTIVE_PLACEMENT_LIMIT) * omega_h and omega_h > 0.0
    return ADAPTIVE_COARSE_POSITIONS if small else ADAPTIVE_COARSE_MAX_POSITIONS


def planned_stops(
    scheme: str,
    dwell_time: float,
    *,
    resolve_quadrant: bool = True,
    positions: int = 4,
    coarse_positions: int = ADAPTIVE_COARSE_MAX_POSITIONS,
) -> tuple[int, float]:
    """How many stops the plan makes and how long it dwells in all (s), the adaptive fine stage
    included (arguments as for :func:`plan`; adaptive by default with the most coarse stops it
    makes, for a bound that holds at any latitude)."""
    stops = plan(
        scheme,
        dwell_time,
        resolve_quadrant=resolve_quadrant,
        positions=positions,
        coarse_positions=coarse_positions,
    )
    count, total = len(stops), sum(p.dwell for p in stops)
    if scheme == "adaptive":
        count += ADAPTIVE_FINE_POSITIONS
        total += ADAPTIVE_FINE_POSITIONS * dwell_time
    return count, total


def _circle(a0: float, n: int, dwell: float, role: str) -> list[PlannedPosition]:
    return [PlannedPosition(wrap_2pi(a0 + 2 * math.pi * k / n), dwell, role) for k in range(n)]


def plan_adaptive_fine(
    coarse_azimuth: float, dwell_time: float, here: float | None = None
) -> list[PlannedPosition]:
    """Stage 2 of the adaptive scheme: the axis east and west, dwell_time each; the one nearer
    to the table's angle ``here`` (rad, the last coarse position) first, else east first.

    ``coarse_azimuth`` (rad) is the coarse stage's heading (estimators.coarse_azimuth). At θ the
    axis points at azimuth γ0 − θ, so east (π/2) is θ = γ̂0 − π/2. East-west or
    west-east gives the same fix (the estimator does not depend on the order of the dwells);
    the travel differs by up to 180°.
    """
    if not (math.isfinite(dwell_time) and dwell_time > 0.0):
        raise ConfigError(f"dwell_time must be > 0 s, got {dwell_time!r}")
    if not math.isfinite(coarse_azimuth):
        raise ConfigError(f"the coarse heading must be finite, got {coarse_azimuth!r}")
    east = wrap_2pi(coarse_azimuth - math.pi / 2)
    pair = [
        PlannedPosition(east, dwell_time, "fine"),
        PlannedPosition(wrap_2pi(east + math.pi), dwell_time, "fine"),
    ]
    if here is not None:
        pair.sort(key=lambda p: angle_between(here, p.angle))  # stable: a tie keeps east first
    return pair
