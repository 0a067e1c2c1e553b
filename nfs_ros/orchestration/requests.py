"""A FindNorth request (service or action) validated against the configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass

from nfs_ros.core.config import PARAM_SPECS, OrchestratorConfig
from nfs_ros.core.fix_time import FixTime, fix_time
from nfs_ros.core.schemes import plan
from nfs_ros.core.types import SCHEMES
from nfs_ros.errors import ConfigError

NO_LATITUDE = (
    "no latitude: set parameter latitude_deg, pass use_latitude and latitude, "
    "or publish sensor_msgs/NavSatFix on the topic of parameter navsat_topic (default /fix)"
)
NAVSAT_SOURCE = "the NavSatFix topic (parameter navsat_topic)"


@dataclass(frozen=True)
class FixRequest:
    """A validated request: scheme, dwell time, and where the latitude comes from."""

    scheme: str
    dwell_time: float
    latitude: float
    latitude_source: str
    scheme_given: bool = True  # False: the configured default was taken


def validate_request(
    scheme: str,
    dwell_time: float,
    use_latitude: bool,
    latitude: float,
    config: OrchestratorConfig,
    navsat_latitude: float | None,
) -> FixRequest:
    """The request with the configured defaults filled in.

    Raises:
        ConfigError: an unknown scheme, a bad dwell or latitude, or no latitude at all.
    """
    given = bool(scheme)
    scheme = scheme or config.scheme
    if scheme not in SCHEMES:
        raise ConfigError(f"unknown scheme '{scheme}'; known: {', '.join(SCHEMES)}")
    if not math.isfinite(dwell_time) or dwell_time < 0.0:
        raise ConfigError(f"dwell_time must be a finite number >= 0 s, got {dwell_time}")
    spec = PARAM_SPECS["dwell_time"]  # a request obeys the parameter's own range
    if dwell_time and not (spec.low or 0.0) <= dwell_time <= (spec.high or math.inf):
        raise ConfigError(
            f"dwell_time {dwell_time:g} s outside the parameter's range [{spec.low:g}, "
            f"{spec.high:g}] s (0 = the configured {config.dwell_time:g} s)"
        )
    dwell = dwell_time or config.dwell_time
    shortest = min(
        p.dwell
        for p in plan(
            scheme,
            dwell,
            resolve_quadrant=config.resolve_quadrant,
            positions=config.multi_position_count,
        )
    )
    if shortest < config.min_dwell:
        raise ConfigError(
            f"{scheme} with dwell_time {dwell:g} s has a {shortest:g} s position, below "
            f"min_dwell {config.min_dwell:g} s: give a longer dwell_time"
        )
    needs = planned_time(scheme, dwell, config)
    if needs.measuring > config.max_fix_time:
        raise ConfigError(
            f"{scheme} with dwell_time {dwell:g} s needs {needs.measuring:g} s at "
            f"{needs.positions} positions (dwells and settling), beyond max_fix_time "
            f"{config.max_fix_time:g} s"
        )
    if use_latitude:
        if not math.isfinite(latitude) or abs(latitude) > math.pi / 2:
            raise ConfigError(f"latitude must be finite and within +-pi/2 rad, got {latitude}")
        return FixRequest(scheme, dwell, latitude, "request", given)
    if config.latitude is not None:
        return FixRequest(scheme, dwell, config.latitude, "parameter latitude_deg", given)
    if navsat_latitude is not None:
        return FixRequest(scheme, dwell, navsat_latitude, NAVSAT_SOURCE, given)
    if config.passive:  # the observed streams may bring a NavSatFix: decided at the end
        return FixRequest(scheme, dwell, math.nan, "pending", given)
    raise ConfigError(NO_LATITUDE)


def planned_time(scheme: str, dwell: float, config: OrchestratorConfig) -> FixTime:
    """The time the plan of a request needs under ``config`` (nfs_ros/core/fix_time.py)."""
    return fix_time(
        scheme,
        dwell,
        settle_time=config.settle_time,
        rotate_timeout=config.rotate_timeout,
        resolve_quadrant=config.resolve_quadrant,
        positions=config.multi_position_count,
    )
