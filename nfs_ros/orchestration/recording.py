"""The bag of one fix: the raw streams as received, the NavSatFix and the `heading` result.

Each topic is declared with the QoS its publishers offered, so `ros2 bag play` offers the same.
The bag also records the parameters, request, version and plan of the fix (custom_data, see
nfs_ros/bag/provenance.py), so that `./nfs replay BAG` reproduces it without `--params`.
"""

from __future__ import annotations

import math
import threading
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rclpy.node import Node

from nfs_ros.core.config import OrchestratorConfig
from nfs_ros.core.demand import DemandPlanner
from nfs_ros.core.schemes import plan
from nfs_ros.errors import NfsError
from nfs_ros.nodes.qos import LATCHED_QOS, STREAM_QOS
from nfs_ros.orchestration.requests import FixRequest
from nfs_ros.orchestration.run import FixRun
from nfs_ros.orchestration.streams import StreamInputs


def prepare_recording(config: OrchestratorConfig, name: str) -> None:
    """With `record` on: what the first bag needs is built in the background now (configure),
    not in the first fix (nfs_ros.bag.recorder.prepare)."""
    if not config.record:
        return

    def prepare() -> None:
        from nfs_ros.bag.recorder import prepare

        prepare()

    threading.Thread(target=prepare, name=name, daemon=True).start()


def open_recorder(
    node: Node,
    streams: StreamInputs,
    heading_topic: str,
    config: OrchestratorConfig,
    request: FixRequest,
) -> Any:
    """A new open bag for the fix, or None when `record` is off."""
    if not config.record:
        return None
    from nfs_ros.bag import provenance
    from nfs_ros.bag.recorder import BagRecorder

    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S_%f")
    path = Path(config.bag_dir) / f"nfs_fix_{stamp}_{request.scheme}"
    path.parent.mkdir(parents=True, exist_ok=True)
    demand = request.demand
    if demand is not None:
        planned = DemandPlanner(
            demand, latitude=request.latitude, errors=config.error_model(),
            min_dwell=config.min_dwell,
        ).coarse_plan()  # fmt: skip
    else:
        planned = [] if config.passive else plan(
            request.scheme, request.dwell_time,
            resolve_quadrant=config.resolve_quadrant, positions=config.multi_position_count,
        )  # fmt: skip
    custom = provenance.custom_data(
        config, scheme=request.scheme, dwell_time=request.dwell_time, latitude=request.latitude,
        latitude_source=request.latitude_source, scheme_given=request.scheme_given, plan=planned,
        demand=None if demand is None else (math.degrees(demand.target), demand.budget),
    )  # fmt: skip
    recorder = BagRecorder(path, custom_data=custom).open()
    for subscription, msgtype in streams.raw_subscriptions():
        topic = subscription.topic_name
        offered = [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]
        recorder.add_topic(topic, msgtype, qos=offered or [STREAM_QOS])
    navsat_topic = streams.navsat_sub.topic_name
    recorder.add_topic(navsat_topic, "sensor_msgs/msg/NavSatFix", qos=[STREAM_QOS])
    recorder.add_topic(heading_topic, "nfs_interfaces/msg/NorthFix", qos=[LATCHED_QOS])
    return recorder


def close_recorder(node: Node, run: FixRun) -> None:
    """Close the run's bag (once; the streams stop writing to it). Errors are logged."""
    with run.lock:
        recorder, run.recorder = run.recorder, None
        if recorder is None:
            return
        try:
            recorder.close()
        except NfsError as exc:
            node.get_logger().error(f"closing bag {recorder.path}: {exc}")
