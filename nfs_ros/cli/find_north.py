"""`./nfs find-north [--scheme S] [--dwell S] [--json]`: ask a running system for a fix."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from nfs_ros.errors import ConfigError, FixAbortedError, NfsError
from nfs_ros.nodes.system import DEFAULT_NAMESPACE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scheme", default="", help="scheme ('' = the configured default)")
    parser.add_argument("--dwell", type=float, default=0.0, help="s per position (0 = default)")
    parser.add_argument("--latitude", type=float, default=None, help="deg, overrides the node's")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--action", action="store_true", help="use the action (progress, cancel)")
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="namespace of the system")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID to use")
    parser.add_argument("--timeout", type=float, default=1800.0, help="s to wait for the fix")


def _request_fields(args: argparse.Namespace) -> dict[str, Any]:
    if not math.isfinite(args.dwell) or args.dwell < 0:
        raise ConfigError(f"--dwell must be a finite number >= 0, got {args.dwell}")
    fields: dict[str, Any] = {"scheme": args.scheme, "dwell_time": float(args.dwell)}
    if args.latitude is not None:
        if not (math.isfinite(args.latitude) and abs(args.latitude) <= 90.0):
            raise ConfigError(f"--latitude must be within [-90, 90] deg, got {args.latitude}")
        fields.update(use_latitude=True, latitude=math.radians(args.latitude))
    return fields


def run(args: argparse.Namespace) -> int:
    from nfs_interfaces.action import FindNorth as FindNorthAction
    from nfs_interfaces.srv import FindNorth
    from rclpy.action import ActionClient
    from rclpy.node import Node

    from nfs_ros.nodes.fix_messages import format_fix, north_fix_summary
    from nfs_ros.nodes.system import init_context

    fields = _request_fields(args)
    context = init_context(args.domain_id)
    node = Node("nfs_find_north_client", namespace=args.namespace, context=context)
    try:
        if args.action:
            client: Any = ActionClient(node, FindNorthAction, "find_north")
            if not client.wait_for_server(timeout_sec=10.0):
                raise NfsError(f"no find_north action server in /{args.namespace}")
            goal_future = client.send_goal_async(
                FindNorthAction.Goal(**fields), feedback_callback=_progress
            )
            goal = _spin_until(node, goal_future, 10.0)
            if not goal.accepted:
                raise FixAbortedError("goal rejected (a fix is already in progress?)")
            try:
                result = _spin_until(node, goal.get_result_async(), args.timeout).result
            except KeyboardInterrupt:
                _spin_until(node, goal.cancel_goal_async(), 10.0)
                raise FixAbortedError("cancelled: the turntable returns home") from None
            print(file=sys.stderr)
        else:
            service = node.create_client(FindNorth, "find_north")
            if not service.wait_for_service(timeout_sec=10.0):
                raise NfsError(f"no find_north service in /{args.namespace}")
            request = FindNorth.Request(**fields)
            result = _spin_until(node, service.call_async(request), args.timeout)
        if not result.success:
            raise FixAbortedError(result.message)
        summary = north_fix_summary(result.fix)
        print(json.dumps(summary) if args.json else format_fix(summary))
        return 0
    finally:
        node.destroy_node()
        context.try_shutdown()


def _spin_until(node: Any, future: Any, timeout: float) -> Any:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    # the node's own context: rclpy's global executor belongs to the default one
    executor = SingleThreadedExecutor(context=node.context)
    rclpy.spin_until_future_complete(node, future, executor=executor, timeout_sec=timeout)
    if not future.done():
        raise NfsError(f"no answer within {timeout:.0f} s")
    return future.result()


def _progress(message: Any) -> None:
    feedback = message.feedback
    width = 30
    filled = round(width * max(0.0, min(1.0, feedback.progress)))
    bar = "#" * filled + "-" * (width - filled)
    sys.stderr.write(
        f"\r[{bar}] {100 * feedback.progress:5.1f}% {feedback.phase:<10} "
        f"position {feedback.position_index + 1}/{feedback.position_count}"
    )
    sys.stderr.flush()
