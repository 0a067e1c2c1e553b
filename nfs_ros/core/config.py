"""The orchestrator's parameters in one place: names, defaults, ranges, descriptions.

The node declares exactly these (with their descriptions and ranges), `./nfs replay --params`
checks the same YAML with rcl's section rules (``nfs_ros.params.files.orchestrator_values``),
and both build the frozen :class:`OrchestratorConfig` from them, so live and replay cannot
disagree on a default.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from nfs_ros.core.types import NOISE_TEST_CHI2, NOISE_TEST_NORMAL, NOISE_TESTS, SCHEMES, ErrorModel
from nfs_ros.errors import ConfigError

NODE_NAME = "orchestrator"


@dataclass(frozen=True)
class ParamSpec:
    """One ROS parameter: name (dotted), default, inclusive range (None: open), description;
    the type is the default's; ``choices`` the values it may take (empty: any in the range)."""

    name: str
    default: float | int | bool | str
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] | tuple[int, ...] = ()


NAN = math.nan

ORCHESTRATOR_PARAMS: tuple[ParamSpec, ...] = (
    # -- the error model (CONTRACT.md section 4); each a 1-sigma value where an uncertainty
    ParamSpec("latitude_deg", NAN, "latitude in deg (NaN: from the NavSatFix topic)", -90.0, 90.0),
    # absolute by default: where nmea_navsat_driver and most GNSS drivers publish
    ParamSpec(
        "navsat_topic",
        "/fix",
        "sensor_msgs/NavSatFix topic giving the latitude when latitude_deg is NaN",
        read_only=True,
    ),
    ParamSpec("latitude_sigma_deg", 0.01, "1-sigma error of the latitude used, deg", 0.0, 10.0),
    ParamSpec("gyro.arw_deg_per_sqrt_h", 0.012, "gyro angle random walk, deg/sqrt(h)", 0.0, 10.0),
    ParamSpec("gyro.bias_instability_deg_per_h", 0.05, "gyro bias instability, deg/h", 0.0, 100.0),
    ParamSpec(
        "gyro.rate_random_walk_deg_per_h_per_sqrt_h",
        0.0,
        "gyro rate random walk, deg/h/sqrt(h)",
        0.0,
        100.0,
    ),
    ParamSpec(
        "gyro.drift_rate_sigma_deg_per_h_per_h",
        0.0,
        "1-sigma linear bias drift over a fix (e.g. thermal), deg/h per hour",
        0.0,
        100.0,
    ),
    ParamSpec(
        "gyro.bias_sigma_deg_per_h",
        0.5,
        "1-sigma constant (turn-on) gyro bias, deg/h: every fix solves it; the adaptive scheme "
        "takes it as zero to place its pair after two coarse stops where 2 sigma of it moves "
        "the pair by < 15 deg, else it makes three",
        0.0,
        1000.0,
    ),
    ParamSpec(
        "gyro.noise_test",
        NOISE_TEST_CHI2,
        "when the data's gyro noise replaces the ARW: chi2, the dwells' own estimates pooled, "
        "where white noise at the ARW would exceed them 0.135 % of the time (3 sigma, the "
        "pool's distribution from its weights and degrees of freedom); normal: the test of "
        "bags recorded before this parameter (the estimates floored at the ARW, above "
        "1 + 3 sqrt(2/nu)), which white noise exceeds about 4x as often",
        choices=NOISE_TESTS,
    ),
    ParamSpec("gyro.scale_factor_error_ppm", 100.0, "1-sigma scale-factor error, ppm", 0.0, 1e5),
    ParamSpec(
        "tilt.sigma_deg",
        0.005,
        "1-sigma error of the mean roll and pitch per position, deg",
        0.0,
        5.0,
    ),
    ParamSpec(
        "tilt.bias_sigma_deg",
        0.05,
        "1-sigma inclinometer bias per axis, deg (prior; estimated with the tilt)",
        0.0,
        10.0,
    ),
    ParamSpec(
        "tilt.scale_factor_error_ppm",
        2000.0,
        "1-sigma inclinometer scale-factor error, ppm",
        0.0,
        1e5,
    ),
    ParamSpec(
        "tilt.misalignment_deg",
        0.1,
        "1-sigma inclinometer axes vs gyro axis, about the turntable axis, deg",
        0.0,
        10.0,
    ),
    ParamSpec(
        "turntable.index_sigma_deg",
        0.005,
        "1-sigma error of the turntable angle per position, deg",
        0.0,
        5.0,
    ),
    ParamSpec(
        "turntable.zero_sigma_deg",
        0.0,
        "1-sigma error of the encoder zero vs the vehicle axis (boresight), deg",
        0.0,
        10.0,
    ),
    ParamSpec(
        "boresight_offset_deg",
        0.0,
        "vehicle axis azimuth minus sensitive-axis azimuth at theta=0, deg",
        -360.0,
        360.0,
    ),
    # -- the sequence
    ParamSpec("scheme", "four_position", f"default scheme: {', '.join(SCHEMES)}", choices=SCHEMES),
    ParamSpec("dwell_time", 30.0, "measuring time per main position, s", 0.5, 3600.0),
    ParamSpec(
        "settle_time",
        2.0,
        "wait after a move before samples count, s (the upper bound with settle_from_data)",
        0.0,
        600.0,
    ),
    ParamSpec(
        "settle_from_data",
        True,
        "samples count once the gyro shows the platform settled (a test on the data)",
    ),
    ParamSpec(
        "settle_block_time",
        0.025,
        "settle test: its 0.4 s windows are cut in blocks this long, s (0.05: the test of bags "
        "recorded before this parameter)",
        0.02,
        0.1,
    ),
    ParamSpec(
        "settle_variance_ratio",
        3.0,
        "settle test: a window passes when its block means scatter by less than this many "
        "times white noise's variance (2.0: the test of bags recorded before this parameter)",
        1.2,
        10.0,
    ),
    ParamSpec(
        "noise_after_settle_window",
        True,
        "a dwell settled by the data estimates its noise from the samples after the settle "
        "test's 0.4 s window (its mean: from all; false: the noise from all, as before)",
    ),
    ParamSpec("resolve_quadrant", True, "two-position schemes: add a short 90 deg position"),
    ParamSpec("multi_position.count", 6, "positions of multi_position", 3, 72),
    ParamSpec(
        "min_dwell", 0.5, "stationary segments with a shorter dwell are ignored, s", 0.0, 600.0
    ),
    ParamSpec(
        "stationary_tolerance_deg",
        0.001,
        "turntable angle change that ends a stationary segment, deg",
        0.0,
        1.0,
    ),
    ParamSpec("rotate_timeout", 60.0, "timeout of one turntable move, s", 0.1, 3600.0),
    ParamSpec(
        "max_fix_time",
        3600.0,
        "longest a fix may take, s (a longer plan is refused, a longer run aborted)",
        10.0,
        86400.0,
    ),
    # -- accuracy on demand (nfs_ros/orchestration/demand.py)
    ParamSpec(
        "target_sigma_deg",
        0.0,
        "accuracy on demand: measure (adaptive re-planning) until the predicted 1-sigma heading "
        "error reaches this, deg (0: off, the scheme's plan; a request's own value wins)",
        0.0,
        10.0,
    ),
    ParamSpec(
        "max_time",
        0.0,
        "budget of an on-demand fix, moves included, s: when spent, solve with the data so far "
        "(0: max_fix_time; a request's own value wins)",
        0.0,
        86400.0,
    ),
    ParamSpec(
        "startup_wait",
        20.0,
        "a request before every required stream was seen waits this long for them, s",
        0.0,
        600.0,
    ),
    # -- guards
    # 2 s: a loaded 2-core machine was seen to stall a whole in-process bringup for over 1 s
    ParamSpec("stream_timeout", 2.0, "a stream silent this long fails the fix, s", 0.01, 60.0),
    ParamSpec(
        "gyro.expected_rate_hz",
        0.0,
        "expected gyro sample rate (0: not checked); below 90 % fails the fix",
        0.0,
        100000.0,
    ),
    ParamSpec("tilt.required", True, "refuse a fix without inclinometer data"),
    ParamSpec("tilt.limit_deg", 3.0, "largest platform roll/pitch accepted, deg", 0.0, 45.0),
    ParamSpec(
        "disturbance.chunk_time",
        1.0,
        "length of the chunks whose means are compared within a dwell, s (a disturbed chunk "
        "and one either side are cut out)",
        0.05,
        60.0,
    ),
    ParamSpec(
        "disturbance.threshold_sigma",
        6.0,
        "a chunk mean this many sigma from the median of the dwell's chunks is disturbed",
        2.0,
        1000.0,
    ),
    ParamSpec(
        "disturbance.tilt_change_deg",
        0.02,
        "a tilt change within a dwell beyond this is disturbed, deg (0: not watched)",
        0.0,
        10.0,
    ),
    ParamSpec(
        "disturbance.retries",
        3,
        "disturbed spans cut out of one dwell, each extending it to its planned time; one more "
        "fails the fix",
        0,
        100,
    ),
    # -- passive mode: observe the streams (bag playback), never move the turntable
    ParamSpec(
        "passive",
        False,
        "observe instead of drive: a fix from whatever dwells the streams show (bag playback)",
    ),
    ParamSpec(
        "passive_idle_time",
        2.0,
        "passive: the observation ends once the streams are silent this long, s",
        0.1,
        600.0,
    ),
    ParamSpec(
        "passive_start_timeout",
        30.0,
        "passive: fail when no data arrives within this long of the request, s",
        0.1,
        3600.0,
    ),
    # -- output
    ParamSpec(
        "frame_id", "base_link", "frame_id of the published fix (vehicle frame)", read_only=True
    ),
    ParamSpec(
        "world_frame_id",
        "map",
        "frame_id of heading/pose: world-fixed, ENU-aligned (x east, y north, z up; REP-105 map)",
        read_only=True,
    ),
    ParamSpec("record", True, "record every fix as a rosbag2 MCAP bag"),
    ParamSpec("bag_dir", "bags", "directory of the recorded bags"),
)

PARAM_SPECS: dict[str, ParamSpec] = {spec.name: spec for spec in ORCHESTRATOR_PARAMS}


@dataclass(frozen=True)
class OrchestratorConfig:
    """The orchestrator's parameters, validated, in the units of their names."""

    latitude_deg: float
    navsat_topic: str
    latitude_sigma_deg: float
    arw_deg_per_sqrt_h: float
    bias_instability_deg_per_h: float
    rate_random_walk_deg_per_h_per_sqrt_h: float
    drift_rate_sigma_deg_per_h_per_h: float
    bias_sigma_deg_per_h: float
    noise_test: str
    scale_factor_error_ppm: float
    tilt_sigma_deg: float
    tilt_bias_sigma_deg: float
    tilt_scale_factor_error_ppm: float
    tilt_misalignment_deg: float
    index_sigma_deg: float
    zero_sigma_deg: float
    boresight_offset_deg: float
    scheme: str
    dwell_time: float
    settle_time: float
    settle_from_data: bool
    settle_block_time: float
    settle_variance_ratio: float
    noise_after_settle_window: bool
    resolve_quadrant: bool
    multi_position_count: int
    min_dwell: float
    stationary_tolerance_deg: float
    rotate_timeout: float
    max_fix_time: float
    target_sigma_deg: float
    max_time: float
    startup_wait: float
    stream_timeout: float
    expected_rate_hz: float
    tilt_required: bool
    tilt_limit_deg: float
    disturbance_chunk_time: float
    disturbance_threshold_sigma: float
    disturbance_tilt_change_deg: float
    disturbance_retries: int
    passive: bool
    passive_idle_time: float
    passive_start_timeout: float
    frame_id: str
    world_frame_id: str
    record: bool
    bag_dir: str

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> OrchestratorConfig:
        """Build from dotted parameter names; missing names take their defaults.

        Raises:
            ConfigError: an unknown name, a wrong type, or a value out of its range.
        """
        unknown = sorted(set(values) - set(PARAM_SPECS) - IGNORED_KEYS)
        if unknown:
            raise ConfigError(f"unknown orchestrator parameter(s): {', '.join(unknown)}")
        merged: dict[str, Any] = {
            spec.name: _checked(spec, values.get(spec.name, spec.default))
            for spec in ORCHESTRATOR_PARAMS
        }
        return cls(**{_field_name(name): value for name, value in merged.items()})

    def to_mapping(self) -> dict[str, float | int | bool | str]:
        """The parameters by their dotted ROS names (the inverse of ``from_mapping``)."""
        return {spec.name: getattr(self, _field_name(spec.name)) for spec in ORCHESTRATOR_PARAMS}

    def error_model(self) -> ErrorModel:
        """The error model of these parameters, in SI."""
        return ErrorModel.from_params(
            latitude_sigma_deg=self.latitude_sigma_deg,
            arw_deg_per_sqrt_h=self.arw_deg_per_sqrt_h,
            bias_instability_deg_per_h=self.bias_instability_deg_per_h,
            scale_factor_error_ppm=self.scale_factor_error_ppm,
            tilt_sigma_deg=self.tilt_sigma_deg,
            index_sigma_deg=self.index_sigma_deg,
            rate_random_walk_deg_per_h_per_sqrt_h=self.rate_random_walk_deg_per_h_per_sqrt_h,
            tilt_bias_sigma_deg=self.tilt_bias_sigma_deg,
            tilt_scale_factor_error_ppm=self.tilt_scale_factor_error_ppm,
            tilt_misalignment_deg=self.tilt_misalignment_deg,
            zero_sigma_deg=self.zero_sigma_deg,
            drift_rate_sigma_deg_per_h_per_h=self.drift_rate_sigma_deg_per_h_per_h,
            bias_sigma_deg_per_h=self.bias_sigma_deg_per_h,
            noise_test=self.noise_test,
        )

    @property
    def latitude(self) -> float | None:
        """Configured latitude (rad), None when not set."""
        return math.radians(self.latitude_deg) if math.isfinite(self.latitude_deg) else None


def _field_name(param: str) -> str:
    """Dataclass field of a parameter: the dotted name with the group dropped where the rest
    says it already (gyro.arw_deg_per_sqrt_h -> arw_deg_per_sqrt_h), else dots as underscores."""
    group, _, rest = param.rpartition(".")
    if group in ("gyro", "turntable") and rest != "expected_rate_hz":
        return rest
    if param == "gyro.expected_rate_hz":
        return "expected_rate_hz"
    return param.replace(".", "_")


#: Parameters added after bags were recorded, with the value that replays such a bag as it was
#: recorded (what the code did before the parameter existed): a bag that lacks one gets it.
BEFORE_PARAMETER: dict[str, float | int | bool | str] = {
    "settle_block_time": 0.05,
    "noise_after_settle_window": False,
    "settle_variance_ratio": 2.0,
    "gyro.noise_test": NOISE_TEST_NORMAL,
}

# Keys the drivers' or the simulator's parameters may share in a `/**` file.
IGNORED_KEYS = frozenset({"use_sim_time", "autostart"})  # node-level, not the fix's


def _checked(spec: ParamSpec, value: Any) -> float | int | bool | str:
    kind = type(spec.default)
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{spec.name} must be true or false, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{spec.name} must be a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            known = ", ".join(str(c) for c in spec.choices)
            raise ConfigError(f"{spec.name} {value!r} unknown; known: {known}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{spec.name} must be a number, got {value!r}")
    number: float | int = int(value) if kind is int else float(value)
    if kind is int and number != value:
        raise ConfigError(f"{spec.name} must be a whole number, got {value!r}")
    if math.isnan(number) and spec.name == "latitude_deg":
        return number  # NaN means "not set" for the latitude only
    if not math.isfinite(number):
        raise ConfigError(f"{spec.name} must be finite, got {value!r}")
    if (spec.low is not None and number < spec.low) or (
        spec.high is not None and number > spec.high
    ):
        raise ConfigError(f"{spec.name}={number} outside [{spec.low}, {spec.high}]")
    return number
