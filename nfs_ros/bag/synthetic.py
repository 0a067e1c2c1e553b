"""Bags of simulated fixes from the physics world, nfs_ros.sim.physics (tests, benchmarks, docs).

A scheme's plan is run through the rig's physics (turntable stage, gyro, inclinometer) sample by
sample;
the streams are written as the orchestrator records them (``BagRecorder``: namespaced topics,
offered QoS, a NavSatFix ``fix`` and the NorthFix solved live-style: every message fed one by
one, in arrival order, to the same DwellSegmenter), or as another recorder would (rosbags'
``Writer`` directly: no namespace, no QoS, no NorthFix; MCAP or SQLite3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from nfs_ros.bag import provenance
from nfs_ros.bag.cdr import encode_imu
from nfs_ros.bag.recorder import BagRecorder
from nfs_ros.bag.typestore import (
    IMU_TYPE,
    JOINT_STATE_TYPE,
    NAV_SAT_FIX_TYPE,
    NORTH_FIX_TYPE,
    nfs_typestore,
)
from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.estimators import solve
from nfs_ros.core.schemes import plan
from nfs_ros.core.types import JOINT_AT_REST, Fix, vehicle_azimuths
from nfs_ros.core.units import azimuth_to_yaw_enu
from nfs_ros.sim.physics import (
    DEFAULT_TURNTABLE,
    LEVEL,
    BaseTilt,
    FixRun,
    GyroSimConfig,
    InclinometerSimConfig,
    Rig,
    TurntableSimConfig,
)


def tactical_gyro(rate_hz: float) -> GyroSimConfig:
    """A KVH DSP-1760-class FOG (THEORY.md): ARW 0.012 °/√h, bias instability 0.05 °/h."""
    return GyroSimConfig(
        arw=math.radians(0.012) / 60.0,
        bias=math.radians(1.0) / 3600.0,
        bias_instability=math.radians(0.05) / 3600.0,
        rate_random_walk=0.0,
        scale_factor_error=0.0,
        quantization=0.0,
        rate_hz=rate_hz,
    )


@dataclass(frozen=True)
class SyntheticFix:
    """What to simulate and how to record it.

    Attributes:
        scheme: two_position, symmetric_two_position, four_position or multi_position.
        truth_azimuth: true γ0, rad.
        latitude: true latitude, rad.
        dwell_time: s per main position (schemes.plan).
        gyro: gyro grade (its rate_hz is the gyro/rate rate).
        settle_time: s of stillness after each move before the dwell (must match the replay).
        joint_hz: turntable joint state rate.
        tilt_hz: inclinometer rate (None: no tilt topic).
        base: base tilt under the turntable.
        inclinometer: inclinometer errors (default: 1 µrad noise, no bias).
        turntable: turntable model.
        frame_id: header frame_id of the gyro messages.
        seed: everything is deterministic from it.
        start_time: stamp of the first sample, s since the epoch.
        latency: s from stamp to log (receive) time.
        positions: multi_position count.
    """

    scheme: str
    truth_azimuth: float
    latitude: float
    dwell_time: float
    gyro: GyroSimConfig
    settle_time: float = 2.0
    joint_hz: float = 20.0
    tilt_hz: float | None = 10.0
    base: BaseTilt = LEVEL
    inclinometer: InclinometerSimConfig | None = None
    turntable: TurntableSimConfig = DEFAULT_TURNTABLE
    frame_id: str = "gyro_link"
    seed: int = 0
    start_time: float = 1_765_000_000.0
    latency: float = 0.0005
    positions: int = 4


@dataclass(frozen=True, eq=False)
class Streams:
    """Simulated stamped streams (stamps in ns since the epoch)."""

    gyro_ns: NDArray[np.int64]
    rate: NDArray[np.float64]
    joint_ns: NDArray[np.int64]
    angle: NDArray[np.float64]
    motion: NDArray[np.int8]  # the controller's, core.types.joint_motion
    tilt_ns: NDArray[np.int64]
    roll: NDArray[np.float64]
    pitch: NDArray[np.float64]


def simulate_streams(spec: SyntheticFix) -> Streams:
    """Run the scheme's plan through the physics; a joint state at every gyro tick while the
    table moves, at ``joint_hz`` while it stands and at the end of each stop; tilt at
    ``tilt_hz``. Each stop lasts settle_time + its dwell after arrival."""
    incl = spec.inclinometer or InclinometerSimConfig(1e-6, 0.0, 0.0, spec.tilt_hz or 1.0)
    if spec.tilt_hz:
        incl = replace(incl, rate_hz=spec.tilt_hz)
    run = FixRun(
        Rig(spec.truth_azimuth, spec.latitude, spec.base),
        spec.gyro,
        spec.seed,
        inclinometer=incl if spec.tilt_hz else None,
        turntable=spec.turntable,
        record=True,
        joint_hz=spec.joint_hz,
    )
    run.visit_plan(plan(spec.scheme, spec.dwell_time, positions=spec.positions),
                   settle=spec.settle_time)
    assert run.recording is not None
    rec = run.recording.arrays()
    start_ns = round(spec.start_time * 1e9)

    def ns(t: NDArray[np.float64]) -> NDArray[np.int64]:
        return start_ns + np.round(t * 1e9).astype(np.int64)

    return Streams(
        gyro_ns=ns(rec["gyro_t"]),
        rate=rec["rate"],
        joint_ns=ns(rec["joint_t"]),
        angle=rec["angle"],
        motion=rec["motion"].astype(np.int8),
        tilt_ns=ns(rec["tilt_t"]),
        roll=rec["roll"],
        pitch=rec["pitch"],
    )


def _templates(spec: SyntheticFix) -> tuple[bytes, bytes]:
    ts = nfs_typestore()
    t = ts.types
    header = t["std_msgs/msg/Header"](t["builtin_interfaces/msg/Time"](0, 0), spec.frame_id)
    quat, vec = t["geometry_msgs/msg/Quaternion"], t["geometry_msgs/msg/Vector3"]
    not_measured = np.zeros(9)
    not_measured[0] = -1.0
    per_sample = np.zeros(9)
    per_sample[0] = spec.gyro.arw**2 * spec.gyro.rate_hz
    gyro = t[IMU_TYPE](
        header,
        quat(0, 0, 0, 1),
        not_measured,
        vec(0, 0, 0),
        per_sample,
        vec(0, 0, 0),
        not_measured,
    )
    tilt_cov = np.diag([1e-10, 1e-10, 1e6]).ravel()
    tilt_header = t["std_msgs/msg/Header"](t["builtin_interfaces/msg/Time"](0, 0), "inclinometer")
    tilt = t[IMU_TYPE](
        tilt_header,
        quat(0, 0, 0, 1),
        tilt_cov,
        vec(0, 0, 0),
        not_measured,
        vec(0, 0, 0),
        not_measured,
    )
    return bytes(ts.serialize_cdr(gyro, IMU_TYPE)), bytes(ts.serialize_cdr(tilt, IMU_TYPE))


def _quaternions(roll: NDArray[np.float64], pitch: NDArray[np.float64]) -> NDArray[np.float64]:
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    return np.column_stack([sr * cp, cr * sp, -sr * sp, cr * cp])  # yaw 0


def _stamp(ts: Any, ns: int) -> Any:
    return ts.types["builtin_interfaces/msg/Time"](ns // 1_000_000_000, ns % 1_000_000_000)


def _joint_messages(ts: Any, streams: Streams) -> list[bytes]:
    t = ts.types
    out = []
    rows = zip(streams.joint_ns.tolist(), streams.angle.tolist(), streams.motion.tolist(),
               strict=True)  # fmt: skip
    for ns, angle, motion in rows:
        msg = t[JOINT_STATE_TYPE](
            t["std_msgs/msg/Header"](_stamp(ts, ns), "turntable_base"),
            ["nfs_turntable_joint"],
            np.array([angle]),
            np.array([0.0 if motion == JOINT_AT_REST else math.nan]),  # as the turntable does
            np.array([], dtype=np.float64),
        )
        out.append(bytes(ts.serialize_cdr(msg, JOINT_STATE_TYPE)))
    return out


def _navsat(ts: Any, ns: int, latitude_deg: float) -> bytes:
    t = ts.types
    status = t["sensor_msgs/msg/NavSatStatus"](0, 1)
    msg = t[NAV_SAT_FIX_TYPE](
        t["std_msgs/msg/Header"](_stamp(ts, ns), "gnss"),
        status,
        latitude_deg,
        10.0,
        100.0,
        np.zeros(9),
        0,
    )
    return bytes(ts.serialize_cdr(msg, NAV_SAT_FIX_TYPE))


def live_fix(spec: SyntheticFix, streams: Streams, params: OrchestratorConfig) -> Fix:
    """The fix the orchestrator would compute: every message fed one by one in log order."""
    from nfs_ros.core.segmenter import DwellSegmenter

    seg = DwellSegmenter.for_config(params)
    events: list[tuple[int, int, float, float]] = []
    events += [(int(n), 1, r, 0.0) for n, r in zip(streams.gyro_ns, streams.rate, strict=True)]
    events += [
        (int(n), 0, a, float(m))
        for n, a, m in zip(streams.joint_ns, streams.angle, streams.motion, strict=True)
    ]
    events += [
        (int(n), 2, r, p)
        for n, r, p in zip(streams.tilt_ns, streams.roll, streams.pitch, strict=True)
    ]
    events.sort(key=lambda e: (e[0], e[1]))
    for ns, kind, a, b in events:
        t = (ns // 1_000_000_000) + (ns % 1_000_000_000) * 1e-9  # the orchestrator's stamp
        if kind == 0:
            seg.feed_joint(t, a, int(b))
        elif kind == 1:
            seg.feed_rate(t, a)
        else:
            seg.feed_tilt(t, a, b)
    seg.close()
    return solve(spec.scheme, seg.dwells, latitude=spec.latitude, errors=params.error_model())


def write_synthetic_bag(
    path: str | Path,
    spec: SyntheticFix,
    *,
    recorder: Literal["nfs", "rosbags"] = "nfs",
    storage: Literal["mcap", "sqlite3"] = "mcap",
    compress: bool = False,
    namespace: str = "/nfs",
    params: OrchestratorConfig | None = None,
    navsat: bool = True,
    record_fix: bool = True,
    streams: Streams | None = None,
) -> Streams:
    """Simulate ``spec`` and write the bag.

    Args:
        path: bag directory to create.
        spec: the simulated fix.
        recorder: "nfs" (BagRecorder, as the orchestrator) or "rosbags" (a foreign recorder:
            rosbags' Writer, no QoS, no NorthFix).
        storage: for recorder="rosbags": MCAP or SQLite3.
        compress: zstd-compress the MCAP chunks (small committed bags).
        namespace: topic prefix ("" for none).
        params: parameters of the recorded NorthFix's solve (default: the orchestrator's, with
            ``settle_time`` of ``spec``).
        navsat: also write a NavSatFix ``fix`` topic at 1 Hz with the true latitude.
        record_fix: (nfs recorder) write the NorthFix the orchestrator would have published.
        streams: pre-simulated streams (default: ``simulate_streams(spec)``).

    Returns:
        The simulated streams.
    """
    streams = streams if streams is not None else simulate_streams(spec)
    ts = nfs_typestore()
    gyro_tpl, tilt_tpl = _templates(spec)
    lat_ns = round(spec.latency * 1e9)
    ns_ = namespace.rstrip("/")
    topics: list[tuple[str, str, list[bytes], NDArray[np.int64]]] = [
        (
            f"{ns_}/gyro/rate",
            IMU_TYPE,
            encode_imu(gyro_tpl, streams.gyro_ns, angular_velocity_x=streams.rate),
            streams.gyro_ns,
        ),
        (
            f"{ns_}/turntable/joint_states",
            JOINT_STATE_TYPE,
            _joint_messages(ts, streams),
            streams.joint_ns,
        ),
    ]
    if spec.tilt_hz:
        quat = _quaternions(streams.roll, streams.pitch)
        tilt = encode_imu(tilt_tpl, streams.tilt_ns, orientation=quat)
        topics.append((f"{ns_}/inclinometer/tilt", IMU_TYPE, tilt, streams.tilt_ns))
    if navsat:
        fix_ns = np.arange(streams.gyro_ns[0], streams.gyro_ns[-1], 1_000_000_000)
        lat = math.degrees(spec.latitude)
        topics.append(
            (f"{ns_}/fix", NAV_SAT_FIX_TYPE, [_navsat(ts, int(n), lat) for n in fix_ns], fix_ns)
        )
    # interleave by receive time, as a recorder sees them
    which = np.concatenate([np.full(len(m), i) for i, (_, _, m, _) in enumerate(topics)])
    index = np.concatenate([np.arange(len(m)) for _, _, m, _ in topics])
    log = np.concatenate([stamps for _, _, _, stamps in topics]) + lat_ns
    order = np.argsort(log, kind="stable")
    if recorder == "nfs":
        base = params or OrchestratorConfig.from_mapping({"settle_time": spec.settle_time})
        custom = provenance.custom_data(
            base, scheme=spec.scheme, dwell_time=spec.dwell_time, latitude=spec.latitude,
            latitude_source="simulated", scheme_given=True,
            plan=plan(spec.scheme, spec.dwell_time, positions=spec.positions),
        )  # fmt: skip
        with BagRecorder(path, flush_period=0.0, compress=compress, custom_data=custom) as bag:
            for name, msgtype, _, _ in topics:
                bag.add_topic(name, msgtype, qos=[_sensor_qos()])
            if record_fix:
                bag.add_topic(f"{ns_}/heading", NORTH_FIX_TYPE, qos=[_latched_qos()])
            for i in order.tolist():
                t = topics[which[i]]
                bag.write(t[0], t[2][index[i]], int(log[i]))
            if record_fix:
                fix = live_fix(spec, streams, base)
                bag.write(
                    f"{ns_}/heading",
                    _north_fix(ts, fix, base, int(streams.joint_ns[-1])),
                    int(log.max()) + 1_000_000,
                )
        return streams
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=plugin)
    if compress and storage == "mcap":
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        conns = [
            writer.add_connection(name, msgtype, typestore=ts) for name, msgtype, _, _ in topics
        ]
        for i in order.tolist():
            writer.write(conns[which[i]], int(log[i]), topics[which[i]][2][index[i]])
    return streams


def _sensor_qos() -> Any:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    from nfs_ros.bag.qos import INFINITE_NSEC, INFINITE_SEC

    inf = QosTime(INFINITE_SEC, INFINITE_NSEC)
    # What the drivers offer (nfs_ros/nodes/qos.py STREAM_QOS): reliable, deep history.
    return Qos(
        QosHistory.KEEP_LAST,
        2000,
        QosReliability.RELIABLE,
        QosDurability.VOLATILE,
        inf,
        inf,
        QosLiveliness.AUTOMATIC,
        inf,
        False,
    )


def _latched_qos() -> Any:
    from rosbags.interfaces import QosDurability, QosReliability

    return _sensor_qos()._replace(
        depth=1, reliability=QosReliability.RELIABLE, durability=QosDurability.TRANSIENT_LOCAL
    )


def _north_fix(ts: Any, fix: Fix, params: OrchestratorConfig, stamp_ns: int) -> bytes:
    t = ts.types
    azimuth = vehicle_azimuths(fix, math.radians(params.boresight_offset_deg))[0]
    msg = t[NORTH_FIX_TYPE](
        header=t["std_msgs/msg/Header"](_stamp(ts, stamp_ns), "base_link"),
        azimuth=azimuth,
        variance=fix.variance,
        yaw_enu=float(azimuth_to_yaw_enu(azimuth)),
        latitude=fix.latitude,
        scheme=fix.scheme,
        ambiguous=fix.ambiguous,
        azimuth_alternative=fix.azimuth_alternative,
        variance_noise=fix.budget["noise"],
        variance_drift=fix.budget["drift"],
        variance_scale_factor=fix.budget["scale_factor"],
        variance_tilt=fix.budget["tilt"],
        variance_indexing=fix.budget["indexing"],
        variance_latitude=fix.budget["latitude"],
        gyro_bias=fix.gyro_bias,
        duration=0.0,
        positions=np.asarray(fix.positions, dtype=np.float64),
        dwell_times=np.zeros(len(fix.positions)),
        measuring_time=fix.measuring_time,
        reliable=fix.reliable,
        warning=fix.warning,
    )
    return bytes(ts.serialize_cdr(msg, NORTH_FIX_TYPE))
