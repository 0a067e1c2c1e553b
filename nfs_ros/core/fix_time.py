"""How long a fix may take: its plan's measuring time and a bound on the whole run.

One formula for the orchestrator (refuses a request whose plan exceeds ``max_fix_time``) and for
the `./nfs find-north` client (its default timeout), so neither waits on a guess.
"""

from __future__ import annotations

from dataclasses import dataclass

from nfs_ros.core.schemes import planned_stops


@dataclass(frozen=True)
class FixTime:
    """The time a request's plan needs.

    Attributes:
        positions: turntable stops in the plan (the adaptive fine stage included, and the most
            coarse stops it makes: three).
        measuring: s, the dwells plus a settle time at each stop: the least a fix takes.
        worst_case: s, ``measuring`` plus every move (and the move home) at ``rotate_timeout``:
            the most a fix can take before a guard ends it.
    """

    positions: int
    measuring: float
    worst_case: float


def fix_time(
    scheme: str,
    dwell_time: float,
    *,
    settle_time: float,
    rotate_timeout: float,
    resolve_quadrant: bool = True,
    positions: int = 4,
) -> FixTime:
    """The time the plan of ``scheme`` with ``dwell_time`` s per main position needs.

    Raises:
        ConfigError: unknown scheme or a non-positive dwell (from :func:`plan`).
    """
    count, dwells = planned_stops(
        scheme, dwell_time, resolve_quadrant=resolve_quadrant, positions=positions
    )
    measuring = dwells + count * settle_time
    return FixTime(count, measuring, measuring + (count + 1) * rotate_timeout)
