"""What a bag records about the fix it holds, so that the bag alone reproduces it.

Written by the recorder into rosbag2's ``custom_data`` (metadata.yaml) and into the MCAP metadata
record ``nfs_ros``; string values, JSON inside:

- ``nfs_ros.version``: the nfs_ros version that recorded;
- ``nfs_ros.params``: the orchestrator's effective parameters, dotted ROS names -> value
  (a NaN latitude_deg as null);
- ``nfs_ros.request``: the validated request: ``scheme``, ``dwell_time`` (s), ``latitude``
  (rad, null while pending), ``latitude_source``, ``scheme_given``; for a fix on demand also
  ``target_sigma_deg`` (0: none) and ``max_time`` (s, the budget used);
- ``nfs_ros.plan``: the planned positions, ``[{"angle_deg", "dwell_s", "role"}, ...]`` (for
  adaptive and a fix on demand: the coarse stage; the rest is planned from the data).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from nfs_ros.core.config import BEFORE_PARAMETER, PARAM_SPECS, OrchestratorConfig
from nfs_ros.core.schemes import PlannedPosition
from nfs_ros.errors import BagError

METADATA_RECORD = "nfs_ros"  # the MCAP metadata record holding these keys
RECORDING_KEY = "nfs_ros.recording"  # "in progress" until the recorder closes, then "complete"
VERSION_KEY = "nfs_ros.version"
PARAMS_KEY = "nfs_ros.params"
REQUEST_KEY = "nfs_ros.request"
PLAN_KEY = "nfs_ros.plan"


def package_version() -> str:
    """The installed nfs_ros version ("unknown" when run from a tree that is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("nfs_ros")
    except PackageNotFoundError:
        return "unknown"


def _finite_or_none(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def custom_data(
    params: OrchestratorConfig,
    *,
    scheme: str,
    dwell_time: float,
    latitude: float,
    latitude_source: str,
    scheme_given: bool,
    plan: Sequence[PlannedPosition],
    demand: tuple[float, float] | None = None,
) -> dict[str, str]:
    """The custom_data of a fix's bag.

    Args:
        params: the orchestrator's parameters in effect for the fix.
        scheme, dwell_time, latitude, latitude_source, scheme_given: the validated request
            (latitude in rad; NaN while it is still pending).
        plan: the planned positions.
        demand: (target σ deg, budget s) of a fix on demand, None for a plan.
    """
    request = {
        "scheme": scheme,
        "dwell_time": float(dwell_time),
        "latitude": _finite_or_none(float(latitude)),
        "latitude_source": latitude_source,
        "scheme_given": bool(scheme_given),
    }
    if demand is not None:
        request["target_sigma_deg"], request["max_time"] = float(demand[0]), float(demand[1])
    positions = [
        {"angle_deg": math.degrees(p.angle), "dwell_s": p.dwell, "role": p.role} for p in plan
    ]
    values = {k: _finite_or_none(v) for k, v in params.to_mapping().items()}
    return {
        VERSION_KEY: package_version(),
        PARAMS_KEY: json.dumps(values, sort_keys=True, allow_nan=False),
        REQUEST_KEY: json.dumps(request, sort_keys=True, allow_nan=False),
        PLAN_KEY: json.dumps(positions, allow_nan=False),
    }


@dataclass(frozen=True)
class Provenance:
    """What a bag says about its fix (each part None when the bag does not record it).

    Attributes:
        version: nfs_ros version that recorded.
        params: recorded orchestrator parameters, dotted names (NaN restored).
        request: the recorded request (see the module docstring).
        plan: the recorded plan.
        ignored: recorded parameter names this version does not know (left out of ``params``).
    """

    version: str | None = None
    params: dict[str, Any] | None = None
    request: dict[str, Any] | None = None
    plan: list[dict[str, Any]] | None = None
    ignored: tuple[str, ...] = ()

    @property
    def latitude(self) -> float | None:
        """The request's latitude, rad (None when not recorded or pending)."""
        value = (self.request or {}).get("latitude")
        return float(value) if isinstance(value, int | float) else None

    @property
    def scheme(self) -> str | None:
        """The request's scheme (None when not recorded)."""
        value = (self.request or {}).get("scheme")
        return value if isinstance(value, str) and value else None

    def config(self, overrides: Mapping[str, Any] | None = None) -> OrchestratorConfig:
        """The recorded parameters with ``overrides`` (dotted names) on top; defaults for the rest,
        except a parameter added since (BEFORE_PARAMETER): the value that replays the bag as
        recorded.

        Raises:
            nfs_ros.errors.ConfigError: a recorded or overriding value this version refuses.
        """
        merged = {**BEFORE_PARAMETER, **(self.params or {}), **(overrides or {})}
        return OrchestratorConfig.from_mapping(merged)


def _json(custom: Mapping[str, str], key: str, kind: type, where: str) -> Any:
    text = custom.get(key)
    if text is None:
        return None
    try:
        value = json.loads(text)
    except ValueError as exc:
        raise BagError(f"{where}: custom_data {key} is not JSON ({exc})") from exc
    if not isinstance(value, kind):
        raise BagError(f"{where}: custom_data {key} is not a JSON {kind.__name__}")
    return value


def parse(custom: Mapping[str, str], where: str = "bag") -> Provenance:
    """The provenance in a bag's custom_data (keys absent: those parts None).

    Raises:
        BagError: a present key whose value is not the JSON it should be.
    """
    params = _json(custom, PARAMS_KEY, dict, where)
    ignored: tuple[str, ...] = ()
    if params is not None:
        ignored = tuple(sorted(k for k in params if k not in PARAM_SPECS))
        params = {k: (math.nan if v is None else v) for k, v in params.items() if k in PARAM_SPECS}
    return Provenance(
        version=custom.get(VERSION_KEY),
        params=params,
        request=_json(custom, REQUEST_KEY, dict, where),
        plan=_json(custom, PLAN_KEY, list, where),
        ignored=ignored,
    )
