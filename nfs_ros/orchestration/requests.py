"""A FindNorth request (service or action) validated against the configuration."""

from __future__ import annotations

import math
from dataclasses import dataclass

from nfs_ros.core.config import PARAM_SPECS, OrchestratorConfig
from nfs_ros.core.demand import END_MARGIN, Demand, DemandPlanner
from nfs_ros.core.demand import SCHEME as DEMAND_SCHEME
from nfs_ros.core.fix_time import FixTime, fix_time
from nfs_ros.core.schemes import PlannedPosition, adaptive_coarse_positions, plan
from nfs_ros.core.types import SCHEMES
from nfs_ros.errors import ConfigError

NO_LATITUDE = (
    "no latitude: set parameter latitude_deg, pass use_latitude and latitude, "
    "or publish sensor_msgs/NavSatFix on the topic of parameter navsat_topic (default /fix)"
)
NAVSAT_SOURCE = "the NavSatFix topic (parameter navsat_topic)"


@dataclass(frozen=True)
class FixRequest:
    """A validated request: scheme, dwell time, where the latitude comes from, and for a fix on
    demand its target and budget (None: the scheme's plan)."""

    scheme: str
    dwell_time: float
    latitude: float
    latitude_source: str
    scheme_given: bool = True  # False: the configured default was taken
    demand: Demand | None = None


def validate_request(
    scheme: str,
    dwell_time: float,
    use_latitude: bool,
    latitude: float,
    config: OrchestratorConfig,
    navsat_latitude: float | None,
    target_sigma_deg: float = 0.0,
    max_time: float = 0.0,
) -> FixRequest:
    """The request with the configured defaults filled in.

    A fix on demand (nfs_ros/core/demand.py) is asked by a target σ (the request's, else the
    parameter target_sigma_deg, for a request of scheme '' or adaptive) or by the request's own
    max_time; its budget is the request's max_time, else the parameter, else max_fix_time.

    Raises:
        ConfigError: an unknown scheme, a bad dwell, target, budget or latitude, or no latitude.
    """
    given = bool(scheme)
    demand = _demand(scheme, target_sigma_deg, max_time, config)
    scheme = DEMAND_SCHEME if demand is not None else scheme or config.scheme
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
    needs = planned_time(scheme, dwell, config)
    if demand is None and needs.measuring > config.max_fix_time:
        raise ConfigError(
            f"{scheme} with dwell_time {dwell:g} s needs {needs.measuring:g} s at "
            f"{needs.positions} positions (dwells and settling), beyond max_fix_time "
            f"{config.max_fix_time:g} s"
        )
    if use_latitude:
        if not math.isfinite(latitude) or abs(latitude) > math.pi / 2:
            raise ConfigError(f"latitude must be finite and within +-pi/2 rad, got {latitude}")
        found, source = latitude, "request"
    elif config.latitude is not None:
        found, source = config.latitude, "parameter latitude_deg"
    elif navsat_latitude is not None:
        found, source = navsat_latitude, NAVSAT_SOURCE
    elif config.passive:  # the observed streams may bring a NavSatFix: decided at the end
        found, source = math.nan, "pending"
    else:
        raise ConfigError(NO_LATITUDE)
    if demand is not None:
        _check_budget(demand, found, config)
    else:
        shortest = min(p.dwell for p in request_plan(scheme, dwell, found, config))
        if shortest < config.min_dwell:
            raise ConfigError(
                f"{scheme} with dwell_time {dwell:g} s has a {shortest:g} s position, below "
                f"min_dwell {config.min_dwell:g} s: give a longer dwell_time"
            )
    return FixRequest(scheme, dwell, found, source, given, demand)


def request_plan(
    scheme: str, dwell: float, latitude: float, config: OrchestratorConfig
) -> list[PlannedPosition]:
    """The positions of a fixed plan under ``config`` at ``latitude`` (rad; NaN: not known yet,
    the adaptive scheme then counts its three coarse stops: the shortest dwells)."""
    return plan(
        scheme,
        dwell,
        resolve_quadrant=config.resolve_quadrant,
        positions=config.multi_position_count,
        coarse_positions=adaptive_coarse_positions(latitude, config.error_model().bias_sigma),
    )


def _demand(
    scheme: str, target_sigma_deg: float, max_time: float, config: OrchestratorConfig
) -> Demand | None:
    """The target and budget of a fix on demand, None for the scheme's plan.

    Raises:
        ConfigError: a target or max_time that is not a finite number in its parameter's range,
            a scheme other than '' or adaptive with either, passive mode.
    """
    asked = (("target_sigma_deg", target_sigma_deg, "deg"), ("max_time", max_time, "s"))
    for name, value, unit in asked:
        spec = PARAM_SPECS[name]
        if not (math.isfinite(value) and (spec.low or 0.0) <= value <= (spec.high or math.inf)):
            raise ConfigError(
                f"{name} must be a number in [{spec.low:g}, {spec.high:g}] {unit} (0 = the "
                f"parameter {name}), got {value}"
            )
    own = target_sigma_deg > 0.0 or max_time > 0.0
    if scheme not in ("", DEMAND_SCHEME):
        if own:
            raise ConfigError(
                f"target_sigma_deg and max_time re-plan the way the adaptive scheme does: give "
                f"scheme '' or '{DEMAND_SCHEME}', not '{scheme}'"
            )
        return None  # an explicit scheme runs its plan, whatever the parameter target
    if config.passive:  # the parameter target does not apply: passive fixes have no plan
        if own:
            raise ConfigError("passive mode observes the streams: it cannot measure on demand")
        return None
    target = target_sigma_deg or config.target_sigma_deg
    if not (own or target > 0.0):
        return None
    budget = max_time or config.max_time or config.max_fix_time
    if budget > config.max_fix_time:
        raise ConfigError(
            f"max_time {budget:g} s beyond max_fix_time {config.max_fix_time:g} s"
        )
    return Demand(math.radians(target), budget)


def _check_budget(demand: Demand, latitude: float, config: OrchestratorConfig) -> None:
    """Refuse a budget that cannot hold the coarse stage and one fine pair (settling included;
    moves come on top)."""
    planner = DemandPlanner(demand, latitude=latitude, errors=config.error_model())
    coarse = planner.coarse_plan()
    least = sum(p.dwell for p in coarse) + (len(coarse) + 2) * config.settle_time + END_MARGIN
    if demand.budget < least:
        raise ConfigError(
            f"max_time {demand.budget:g} s cannot hold the coarse stage and a fine pair: they "
            f"need {least:.0f} s plus the moves"
        )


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
