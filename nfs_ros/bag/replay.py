"""Recompute a fix offline from a bag: the same segmentation and the same solver as live.

The bag's joint states, gyro and tilt samples go, by header stamp, into the one
``DwellSegmenter`` the orchestrator uses (nfs_ros/core/segmenter.py); its dwells are solved with
``nfs_ros.core.estimators.solve`` under the scheme of the bag's recorded NorthFix (so an
orchestrator's own bag reproduces its live fix), or with ``solve_positions`` for bags from other
recorders. Parameters are the orchestrator's (nfs_ros/core/config.py): those recorded in the bag
(``provenance``), with a parameter file's keys on top; defaults where the bag records none.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nfs_ros.bag.reader import (
    FIX_SUFFIX,
    GYRO_SUFFIX,
    HEADING_SUFFIX,
    JOINT_SUFFIX,
    TILT_SUFFIX,
    BagContents,
    read_bag,
)
from nfs_ros.bag.typestore import (
    IMU_TYPE,
    JOINT_STATE_TYPE,
    NAV_SAT_FIX_TYPE,
    NORTH_FIX_TYPE,
    nfs_typestore,
)
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.estimators import solve, solve_positions
from nfs_ros.core.segmenter import DwellSegmenter
from nfs_ros.core.stamps import StampError
from nfs_ros.core.types import BUDGET_KEYS, Dwell, Fix, vehicle_azimuths
from nfs_ros.core.units import azimuth_to_yaw_enu
from nfs_ros.errors import BagError, ConfigError, EstimationError

ReplayParams = OrchestratorConfig  # the orchestrator's parameters; one set of defaults


@dataclass(frozen=True)
class RecordedFix:
    """The NorthFix the orchestrator recorded in the bag (the last one)."""

    azimuth: float  # rad, vehicle axis
    variance: float  # rad²
    scheme: str
    latitude: float  # rad
    variances: dict[str, float] = field(default_factory=dict)  # every variance* field, rad²


@dataclass(frozen=True)
class ReplayResult:
    """A fix recomputed from a bag.

    Attributes:
        fix: the core's solution (azimuth = γ0 of the sensitive axis).
        azimuth: vehicle axis azimuth, γ0 + boresight_offset, [0, 2π).
        azimuth_alternative: mirror solution of the vehicle axis when ambiguous, else NaN.
        yaw_enu: REP-103 yaw of ``azimuth``.
        latitude_source: where the latitude came from.
        scheme_source: "recorded NorthFix", "recorded request" or "inferred from the positions".
        dwells: the dwells found.
        topics: the topics used, by role (gyro, joints, tilt, fix, heading).
        recorded: the bag's own NorthFix, if any.
        bag_complete: false when the bag was read up to its last chunk only.
        warning: why the bag is incomplete, or "".
        skipped: why stationary segments were not used as dwells.
        params_source: where the parameters came from (recorded, overridden, defaults, given).
        params: the parameters used.
    """

    fix: Fix
    azimuth: float
    azimuth_alternative: float
    yaw_enu: float
    latitude_source: str
    scheme_source: str
    dwells: tuple[Dwell, ...]
    topics: dict[str, str]
    recorded: RecordedFix | None
    bag_complete: bool = True
    warning: str = ""
    skipped: tuple[str, ...] = field(default=())
    params_source: str = "given"
    params: OrchestratorConfig | None = None

    def to_json(self) -> dict[str, Any]:
        """The `./nfs replay --json` object (CONTRACT.md section 5), degrees where named."""
        fix = self.fix
        out: dict[str, Any] = {
            "azimuth_deg": math.degrees(self.azimuth),
            "sigma_deg": math.degrees(math.sqrt(fix.variance)),
            "yaw_enu_deg": math.degrees(self.yaw_enu),
            "scheme": fix.scheme,
            "ambiguous": bool(fix.ambiguous),
            "azimuth_alternative_deg": (
                math.degrees(self.azimuth_alternative) if fix.ambiguous else None
            ),
            "latitude_deg": math.degrees(fix.latitude),
            "latitude_source": self.latitude_source,
            "scheme_source": self.scheme_source,
            "positions_deg": [math.degrees(p) for p in fix.positions],
            "budget_deg": {k: math.degrees(math.sqrt(fix.budget[k])) for k in BUDGET_KEYS},
            "variance_rad2": fix.variance,
            "gyro_bias_deg_per_h": math.degrees(fix.gyro_bias) * 3600.0,
            "measuring_time_s": fix.measuring_time,
            "dwell_count": len(self.dwells),
            "reliable": bool(fix.reliable),
            "warning": fix.warning,
            "topics": dict(self.topics),
            "bag_complete": self.bag_complete,
            "bag_warning": self.warning,
            "params_source": self.params_source,
            "recorded": None,
        }
        if self.recorded is not None:
            out["recorded"] = {
                "azimuth_deg": math.degrees(self.recorded.azimuth),
                "sigma_deg": math.degrees(math.sqrt(max(self.recorded.variance, 0.0))),
                "scheme": self.recorded.scheme,
                "latitude_deg": math.degrees(self.recorded.latitude),
            }
        return out


def _roll_pitch(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Roll and pitch (rad) of (n, 4) x, y, z, w quaternions; the orchestrator's formula."""
    x, y, z, w = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def _finite(name: str, topic: str, values: np.ndarray) -> None:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise BagError(f"{topic}: non-finite {name} in message {int(bad[0])}")


def _recorded_fix(contents: BagContents, topic: str | None) -> RecordedFix | None:
    if topic is None or not contents.raw.get(topic):
        return None
    _, data = max(contents.raw[topic], key=lambda m: m[0])
    try:
        msg: Any = nfs_typestore().deserialize_cdr(data, NORTH_FIX_TYPE)
    except Exception as exc:  # rosbags raises assorted errors on bad CDR
        raise BagError(f"{topic}: recorded NorthFix cannot be decoded ({exc})") from exc
    variances = {
        name: float(getattr(msg, name)) for name in vars(msg) if name.startswith("variance")
    }
    return RecordedFix(
        float(msg.azimuth), float(msg.variance), str(msg.scheme), float(msg.latitude), variances
    )


def _latitude(
    override_deg: float | None,
    contents: BagContents,
    fix_topic: str | None,
    recorded: RecordedFix | None,
    params: OrchestratorConfig,
    overrides: Mapping[str, Any],
) -> tuple[float, str]:
    """The latitude and its source: the override, a parameter file's latitude_deg, what the
    live fix used (its NorthFix, else its request), the NavSatFix mean, the parameter."""
    if override_deg is not None:
        if not (math.isfinite(override_deg) and abs(override_deg) <= 90.0):
            raise ConfigError(
                f"--latitude must be finite within [-90, 90] deg, got {override_deg}"
            )
        return math.radians(override_deg), "--latitude"
    if "latitude_deg" in overrides and params.latitude is not None:
        return params.latitude, "--params latitude_deg"
    if recorded is not None and math.isfinite(recorded.latitude):
        return recorded.latitude, "recorded NorthFix"
    provenance = contents.provenance
    if provenance.latitude is not None:
        source = (provenance.request or {}).get("latitude_source", "")
        return (
            provenance.latitude,
            f"recorded request ({source})" if source else "recorded request",
        )
    if fix_topic is not None:
        lat = contents.navsat[fix_topic].latitude_deg
        good = lat[np.isfinite(lat) & (np.abs(lat) <= 90.0)]
        if good.size:
            return math.radians(float(np.mean(good))), f"{fix_topic} (mean of {good.size})"
    if params.latitude is not None:
        return params.latitude, "parameter latitude_deg"
    raise EstimationError(
        "no latitude: the bag has no NavSatFix 'fix' nor NorthFix; give --latitude DEG "
        "or latitude_deg in --params"
    )


def find_dwells(
    contents: BagContents, params: OrchestratorConfig
) -> tuple[DwellSegmenter, dict[str, str]]:
    """Feed the bag's streams into a DwellSegmenter configured as the orchestrator's, close it.

    Returns:
        The closed segmenter (``.dwells``, ``.skipped``) and the topics used by role.

    Raises:
        BagError: missing topics, wrong types, empty topics, non-finite values.
    """
    gyro_topic = contents.find_topic(GYRO_SUFFIX, IMU_TYPE, required=True)
    joint_topic = contents.find_topic(JOINT_SUFFIX, JOINT_STATE_TYPE, required=True)
    tilt_topic = contents.find_topic(TILT_SUFFIX, IMU_TYPE, required=False)
    assert gyro_topic is not None and joint_topic is not None
    topics = {"gyro": gyro_topic, "joints": joint_topic}
    gyro = contents.imu[gyro_topic]
    joints = contents.joints[joint_topic]
    for topic, size in ((gyro_topic, gyro.stamp.size), (joint_topic, joints.stamp.size)):
        if size == 0:
            raise BagError(f"{contents.path}: topic {topic} has no messages")
    _finite("stamp", gyro_topic, gyro.stamp)
    _finite("angular_velocity.x", gyro_topic, gyro.angular_velocity_x)
    _finite("stamp", joint_topic, joints.stamp)
    _finite("position", joint_topic, joints.position)
    segmenter = DwellSegmenter.for_config(params)
    # Every stream in the bag's (receive) order, as live: the segmenter's stamp check drops and
    # counts what is stamped out of order (nfs_ros/core/stamps.py). Joint states first, then the
    # samples in bulk: segments stay open for samples until the streams pass them (the
    # segmenter's rule), and the dwells do not depend on how the samples are chunked.
    segmenter.feed_joints(joints.stamp, joints.position, joints.motion)
    last_joint = segmenter.latest_joint_stamp
    if tilt_topic is not None and contents.imu[tilt_topic].stamp.size:
        topics["tilt"] = tilt_topic
        tilt = contents.imu[tilt_topic]
        assert tilt.orientation is not None
        _finite("orientation", tilt_topic, tilt.orientation)
        roll, pitch = _roll_pitch(tilt.orientation)
        # up to the first sample stamped after the last joint state: the rest is never covered
        beyond = np.flatnonzero(tilt.stamp > (last_joint if last_joint is not None else -math.inf))
        fed = int(beyond[0]) if beyond.size else tilt.stamp.size
        segmenter.feed_tilts(tilt.stamp[:fed], roll[:fed], pitch[:fed])
    covered = gyro.stamp <= (last_joint if last_joint is not None else -math.inf)
    segmenter.feed_rates(gyro.stamp[covered], gyro.angular_velocity_x[covered])  # later: dropped
    segmenter.close()
    return segmenter, topics


def resolve_params(
    contents: BagContents,
    overrides: Mapping[str, Any] | None = None,
    overrides_name: str = "--params",
) -> tuple[OrchestratorConfig, str]:
    """The parameters to replay a bag with, and a line saying where they came from.

    The bag's recorded parameters (defaults when it records none), with ``overrides`` (dotted
    names, e.g. a parameter file's keys) on top.

    Raises:
        ConfigError: a recorded or overriding value out of range or unknown.
        BagError: recorded parameters that are not valid JSON.
    """
    provenance = contents.provenance
    overrides = dict(overrides or {})
    try:
        params = provenance.config(overrides)
    except ConfigError as exc:
        raise ConfigError(f"{contents.path}: parameters: {exc}") from exc
    if provenance.params is None:
        source = "defaults (the bag records no parameters)"
    else:
        source = f"recorded in the bag (nfs_ros {provenance.version or 'unknown'})"
        if provenance.ignored:
            source += f", unknown here and ignored: {', '.join(provenance.ignored)}"
    if overrides:
        source += f"; {overrides_name} overrides {', '.join(sorted(overrides))}"
    return params, source


def replay(
    bag_path: str | Path,
    *,
    params: OrchestratorConfig | None = None,
    overrides: Mapping[str, Any] | None = None,
    overrides_name: str = "--params",
    latitude_override_deg: float | None = None,
    allow_truncated: bool = False,
    contents: BagContents | None = None,
) -> ReplayResult:
    """Recompute the fix of a bag.

    Args:
        bag_path: rosbag2 bag directory, or a bare .mcap/.db3 file.
        params: use exactly these parameters (None: the bag's recorded ones, else defaults,
            with ``overrides`` on top); see nfs_ros/core/config.py.
        overrides: parameter values (dotted names) over the recorded ones.
        overrides_name: what the overrides are called in ``params_source`` (e.g. the file).
        latitude_override_deg: latitude in deg, overriding every source in the bag.
        allow_truncated: replay a killed recording up to its last complete chunk.
        contents: the bag already read (``read_bag``), to avoid reading it again.

    Returns:
        The fix with its budget, and where the parameters, scheme and latitude came from.

    Raises:
        BagError: missing/incomplete/corrupt bag, missing topics, wrong types.
        EstimationError: no dwells found, no latitude, or data that cannot support a fix.
        ConfigError: a bad latitude override or parameter.
    """
    if contents is None:
        contents = read_bag(bag_path, allow_truncated=allow_truncated)
    if params is not None:
        if overrides:
            raise ValueError("give params or overrides, not both")
        params_source = "given"
    else:
        params, params_source = resolve_params(contents, overrides, overrides_name)
    segmenter, topics = find_dwells(contents, params)
    refusal = segmenter.stamps.refusal()
    if refusal:
        raise StampError(f"{contents.path}: {refusal}; no fix")
    dwells = segmenter.dwells
    if not dwells:
        skipped = "; ".join(segmenter.skipped[:3]) or "the turntable never stood still long enough"
        raise EstimationError(
            f"{contents.path}: no dwells found (settle_time {params.settle_time} s, min_dwell "
            f"{params.min_dwell} s): {skipped}"
        )
    fix_topic = contents.find_topic(FIX_SUFFIX, NAV_SAT_FIX_TYPE, required=False)
    heading_topic = contents.find_topic(HEADING_SUFFIX, NORTH_FIX_TYPE, required=False)
    recorded = _recorded_fix(contents, heading_topic)
    if fix_topic is not None and contents.navsat[fix_topic].latitude_deg.size:
        topics["fix"] = fix_topic
    if recorded is not None and heading_topic is not None:
        topics["heading"] = heading_topic
    latitude, latitude_source = _latitude(
        latitude_override_deg, contents, topics.get("fix"), recorded, params, overrides or {}
    )
    errors = params.error_model()
    requested = contents.provenance.scheme
    if recorded is not None and recorded.scheme:
        fix = solve(recorded.scheme, dwells, latitude=latitude, errors=errors)
        scheme_source = "recorded NorthFix"
    elif requested is not None:
        fix = solve(requested, dwells, latitude=latitude, errors=errors)
        scheme_source = "recorded request"
    else:
        fix = solve_positions(dwells, latitude=latitude, errors=errors)
        scheme_source = "inferred from the positions"
    fix = segmenter.stamps.apply(fix)
    azimuth, alternative = vehicle_azimuths(fix, math.radians(params.boresight_offset_deg))
    return ReplayResult(
        fix=fix,
        azimuth=azimuth,
        azimuth_alternative=alternative,
        yaw_enu=float(azimuth_to_yaw_enu(azimuth)),
        latitude_source=latitude_source,
        scheme_source=scheme_source,
        dwells=tuple(dwells),
        topics=topics,
        recorded=recorded,
        bag_complete=contents.complete,
        warning=contents.warning,
        skipped=tuple(segmenter.skipped),
        params_source=params_source,
        params=params,
    )
