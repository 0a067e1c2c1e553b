"""`./nfs find-north [--scheme S] [--dwell S] [--target-sigma DEG] [--max-time S] [--json]`: ask a
running system for a fix (with --target-sigma/--max-time: a fix on demand, measured until the
predicted σ reaches the target or the time is spent; the answer says which).

The client always ends, and says why:
- Ctrl-C (or SIGTERM) cancels the action's goal at once (the orchestrator stops the turntable and
  returns it home) or, for the service, abandons the call (a service call cannot be cancelled:
  the orchestrator finishes the fix and publishes it on ``heading``).
- A server that vanishes is noticed within about SERVER_SILENCE s: its endpoints leave the graph
  (SIGTERM, a crash that closes its sockets) or its 2 Hz ``status`` falls silent (SIGKILL, where
  DDS only drops the participant after its 20 s lease; SIGSTOP).
- The default timeout is the request's plan at its worst case (every move at the orchestrator's
  ``rotate_timeout``, nfs_ros/core/fix_time.py), read from the orchestrator's own parameters.
The ROS waits are short ``spin_once`` rounds, so Python sees Ctrl-C within one round.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

from nfs_ros.errors import ConfigError, FixAbortedError, NfsError
from nfs_ros.nodes.context import DEFAULT_NAMESPACE

#: s a client waits for the server to appear (DDS discovery, a bringup still starting)
DEFAULT_WAIT = 5.0

#: s without a status message (published at 2 Hz and at every change) that means the server is
#: gone; 2.5 s leaves room for a loaded machine (stalls of 1.2 s were seen) within 5 s.
SERVER_SILENCE = 2.5
#: s of one spin round: how soon Ctrl-C is seen.
ROUND = 0.1
#: s between looks at the graph and the status's age.
GRAPH_CHECK = 0.25
#: s to wait for the orchestrator's parameters (for the default timeout) and a cancel's answer.
QUICK_ANSWER = 3.0
#: s added to the plan's worst case for the default timeout (solving, the bag's close).
TIMEOUT_MARGIN = 30.0
#: The orchestrator's node name: its parameters give the plan, its presence the liveness.
SERVER_NODE = "orchestrator"


class Interrupted(Exception):  # noqa: N818 (it is a signal, not an error)
    """Ctrl-C or SIGTERM while waiting."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scheme", default="", help="scheme ('' = the configured default)")
    parser.add_argument("--dwell", type=float, default=0.0, help="s per position (0 = default)")
    parser.add_argument("--latitude", type=float, default=None, help="deg, overrides the node's")
    parser.add_argument(
        "--target-sigma",
        type=float,
        default=0.0,
        help="deg: measure until the predicted 1-sigma reaches it (0 = the node's parameter)",
    )
    parser.add_argument(
        "--max-time",
        type=float,
        default=0.0,
        help="s: budget of a fix on demand, moves included (0 = the node's parameter)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--action", action="store_true", help="use the action (progress, cancel)")
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="namespace of the system")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID to use")
    parser.add_argument(
        "--timeout",
        type=float,
        default=None,
        help="s to wait for the fix (default: the request's plan at its worst case + 30 s)",
    )
    parser.add_argument(
        "--wait", type=float, default=DEFAULT_WAIT, help="s to wait for the server to appear"
    )


def _request_fields(args: argparse.Namespace) -> dict[str, Any]:
    if not math.isfinite(args.dwell) or args.dwell < 0:
        raise ConfigError(f"--dwell must be a finite number >= 0, got {args.dwell}")
    fields: dict[str, Any] = {"scheme": args.scheme, "dwell_time": float(args.dwell)}
    for option, name in (("target_sigma", "target_sigma_deg"), ("max_time", "max_time")):
        value = getattr(args, option)
        if not (math.isfinite(value) and value >= 0):
            flag = "--" + option.replace("_", "-")
            raise ConfigError(f"{flag} must be a finite number >= 0, got {value}")
        fields[name] = float(value)
    if args.latitude is not None:
        if not (math.isfinite(args.latitude) and abs(args.latitude) <= 90.0):
            raise ConfigError(f"--latitude must be within [-90, 90] deg, got {args.latitude}")
        fields.update(use_latitude=True, latitude=math.radians(args.latitude))
    for name in ("timeout", "wait"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"--{name} must be a finite number > 0 s, got {value}")
    return fields


def default_timeout(
    params: dict[str, Any],
    scheme: str,
    dwell: float,
    target_sigma_deg: float = 0.0,
    max_time: float = 0.0,
) -> float:
    """The client's timeout for a request, from the orchestrator's parameters (or defaults)."""
    from nfs_ros.core.config import PARAM_SPECS
    from nfs_ros.core.fix_time import fix_time

    def value(name: str) -> Any:
        return params.get(name, PARAM_SPECS[name].default if name in PARAM_SPECS else None)

    demand = max_time > 0 or (
        scheme in ("", "adaptive") and (target_sigma_deg or float(value("target_sigma_deg"))) > 0
    )
    if demand:  # its budget, then the move home
        budget = max_time or float(value("max_time")) or float(value("max_fix_time"))
        return budget + float(value("rotate_timeout")) + TIMEOUT_MARGIN
    scheme = scheme or str(value("scheme"))
    dwell = dwell or float(value("dwell_time"))
    rotate_timeout = float(value("rotate_timeout"))
    try:
        plan = fix_time(
            scheme,
            dwell,
            settle_time=float(value("settle_time")),
            rotate_timeout=rotate_timeout,
            resolve_quadrant=bool(value("resolve_quadrant")),
            positions=int(value("multi_position.count")),
        )
    except ConfigError:  # the server refuses such a request at once, with its reason
        return TIMEOUT_MARGIN
    bound = plan.worst_case
    max_fix_time = value("max_fix_time")
    if isinstance(max_fix_time, int | float) and max_fix_time > 0:  # aborted there, then home
        bound = min(bound, float(max_fix_time) + rotate_timeout)
    return bound + TIMEOUT_MARGIN


class FixClient:
    """The client node and its waits; every wait ends on its future, Ctrl-C, a dead server or
    its deadline."""

    def __init__(self, node: Any) -> None:
        from nfs_interfaces.msg import NorthFinderStatus
        from rclpy.executors import SingleThreadedExecutor

        self.node = node
        self.namespace = node.get_namespace().rstrip("/") or "/"
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.last_status = -math.inf
        self.progress_open = False
        self.quiet = False  # no more progress (the client is ending)
        node.create_subscription(NorthFinderStatus, "status", self._on_status, 10)

    def _on_status(self, _msg: Any) -> None:
        self.last_status = time.monotonic()

    def server_node_present(self) -> bool:
        names = self.node.get_node_names_and_namespaces()
        return any(
            name == SERVER_NODE and (ns.rstrip("/") or "/") == self.namespace for name, ns in names
        )

    def spin_until(
        self,
        future: Any,
        timeout: float,
        what: str,
        server_gone: Callable[[], str] | None = None,
    ) -> Any:
        """Spin until ``future`` is done; raises NfsError on timeout or when ``server_gone``
        returns a reason."""
        deadline = time.monotonic() + timeout
        next_graph_check = 0.0
        while not future.done():
            self.executor.spin_once(timeout_sec=ROUND)
            if future.done():
                break
            now = time.monotonic()
            if server_gone is not None and now >= next_graph_check:
                next_graph_check = now + GRAPH_CHECK
                reason = server_gone()
                if reason:
                    self.end_progress()
                    raise FixAbortedError(reason)
            if now > deadline:
                raise NfsError(f"no answer to {what} within {timeout:.0f} s")
        return future.result()

    def wait_for(self, ready: Callable[[], bool], timeout: float, missing: str) -> None:
        deadline = time.monotonic() + timeout
        while not ready():
            if time.monotonic() > deadline:
                raise NfsError(f"{missing} in {self.namespace} (is the system running?)")
            self.executor.spin_once(timeout_sec=ROUND)

    def watchdog(self, endpoint_ready: Callable[[], bool], endpoint: str) -> Callable[[], str]:
        """A ``server_gone`` check for a request sent now."""
        sent = time.monotonic()
        node_seen = False  # node names come later than the endpoints on a fresh graph

        def gone() -> str:
            nonlocal node_seen
            if not endpoint_ready():
                return f"the orchestrator went away mid-fix: its {endpoint} left the graph"
            present = self.server_node_present()
            if node_seen and not present:
                return f"the orchestrator went away mid-fix: node {SERVER_NODE} left the graph"
            node_seen = node_seen or present
            silent = time.monotonic() - max(self.last_status, sent)
            if silent > SERVER_SILENCE:
                return (
                    f"the orchestrator stopped answering: no status for {silent:.1f} s "
                    "(killed or frozen); the fix is lost"
                )
            return ""

        return gone

    def server_parameters(self, names: list[str]) -> dict[str, Any]:
        """The orchestrator's current values of ``names`` ({} when it does not answer)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        client = self.node.create_client(GetParameters, f"{SERVER_NODE}/get_parameters")
        try:
            deadline = time.monotonic() + QUICK_ANSWER
            while not client.service_is_ready() and time.monotonic() < deadline:
                self.executor.spin_once(timeout_sec=ROUND)
            if not client.service_is_ready():
                return {}
            future = client.call_async(GetParameters.Request(names=names))
            try:
                response = self.spin_until(future, QUICK_ANSWER, "get_parameters")
            except NfsError:
                return {}
            if response is None or len(response.values) != len(names):
                return {}
            values = [parameter_value_to_python(v) for v in response.values]
            return {n: v for n, v in zip(names, values, strict=True) if v is not None}
        finally:
            self.node.destroy_client(client)

    def progress(self, message: Any) -> None:
        if self.quiet:
            return
        feedback = message.feedback
        width = 30
        filled = round(width * max(0.0, min(1.0, feedback.progress)))
        bar = "#" * filled + "-" * (width - filled)
        self.progress_open = True  # first: a Ctrl-C during the write still ends the line
        where = (
            f" position {feedback.position_index + 1}/{feedback.position_count}"
            if feedback.position_count
            else ""
        )
        sigma = feedback.predicted_sigma_deg
        where += f" sigma {sigma:.3f} deg" if math.isfinite(sigma) and sigma > 0 else ""
        sys.stderr.write(f"\r[{bar}] {100 * feedback.progress:5.1f}% {feedback.phase:<10}{where}")
        sys.stderr.flush()

    def end_progress(self) -> None:
        """End the progress line for good, so what follows is a line of its own."""
        self.quiet = True
        if self.progress_open:
            sys.stderr.write("\n")
            self.progress_open = False


PLAN_PARAMETERS = [
    "scheme",
    "dwell_time",
    "settle_time",
    "rotate_timeout",
    "resolve_quadrant",
    "multi_position.count",
    "max_fix_time",
    "target_sigma_deg",
    "max_time",
]


def run(args: argparse.Namespace) -> int:
    from nfs_interfaces.action import FindNorth as FindNorthAction
    from nfs_interfaces.srv import FindNorth
    from rclpy.action import ActionClient
    from rclpy.node import Node

    from nfs_ros.nodes.context import init_context
    from nfs_ros.nodes.fix_messages import format_fix, north_fix_summary

    fields = _request_fields(args)
    context = init_context(args.domain_id)
    node = Node("nfs_find_north_client", namespace=args.namespace, context=context)
    client = FixClient(node)
    previous = signal.signal(signal.SIGTERM, _interrupt)
    previous_int = signal.signal(signal.SIGINT, _interrupt)
    try:
        if args.action:
            action: Any = ActionClient(node, FindNorthAction, "find_north")
            client.wait_for(action.server_is_ready, args.wait, "no find_north action server")
            timeout = args.timeout or _timeout(client, fields)
            goal_future = action.send_goal_async(
                FindNorthAction.Goal(**fields), feedback_callback=client.progress
            )
            gone = client.watchdog(action.server_is_ready, "find_north action server")
            try:
                goal = client.spin_until(goal_future, QUICK_ANSWER * 3, "the goal", gone)
            except Interrupted:  # the goal is on its way: cancel it once accepted
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                goal = client.spin_until(goal_future, QUICK_ANSWER, "the goal", gone)
                if not goal.accepted:
                    raise FixAbortedError("interrupted; the goal was rejected") from None
                return _cancel(client, goal)
            if not goal.accepted:
                raise FixAbortedError("goal rejected (a fix is already in progress?)")
            try:
                result = client.spin_until(goal.get_result_async(), timeout, "the goal", gone)
            except Interrupted:
                return _cancel(client, goal)
            except NfsError:
                _cancel_quietly(client, goal)
                raise
            finally:
                client.end_progress()
            result = result.result
        else:
            service = node.create_client(FindNorth, "find_north")
            client.wait_for(service.service_is_ready, args.wait, "no find_north service")
            timeout = args.timeout or _timeout(client, fields)
            future = service.call_async(FindNorth.Request(**fields))
            gone = client.watchdog(service.service_is_ready, "find_north service")
            try:
                result = client.spin_until(future, timeout, "find_north", gone)
            except Interrupted:
                service.remove_pending_request(future)
                print(
                    "nfs find-north: abandoned: a service call cannot be cancelled; the "
                    f"orchestrator finishes this fix (up to {timeout:.0f} s) and publishes it on "
                    f"{node.resolve_topic_name('heading')}; use --action to cancel",
                    file=sys.stderr,
                )
                return 130
        if not result.success:
            raise FixAbortedError(result.message)
        summary = north_fix_summary(result.fix)
        summary["stop_reason"] = result.stop_reason
        print(json.dumps(summary) if args.json else format_fix(summary))
        return 0
    except Interrupted:  # before the request was sent: nothing to undo
        print("nfs find-north: interrupted before the request was sent", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
        node.destroy_node()
        context.try_shutdown()


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signal.Signals(signum).name)


def _timeout(client: FixClient, fields: dict[str, Any]) -> float:
    params = client.server_parameters(PLAN_PARAMETERS)
    return default_timeout(
        params,
        str(fields["scheme"]),
        float(fields["dwell_time"]),
        float(fields["target_sigma_deg"]),
        float(fields["max_time"]),
    )


def _cancel(client: FixClient, goal: Any) -> int:
    """Ctrl-C on the action: ask for the cancel, say what the orchestrator does, exit."""
    client.end_progress()
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a second Ctrl-C ends the client at once
    try:
        response = client.spin_until(goal.cancel_goal_async(), QUICK_ANSWER, "the cancel")
    except NfsError:
        print(
            f"nfs find-north: cancel sent, no answer within {QUICK_ANSWER:.0f} s: the "
            "orchestrator may still be running the fix",
            file=sys.stderr,
        )
        return 130
    if response is not None and response.goals_canceling:
        print(
            "nfs find-north: cancelled: the orchestrator stops the turntable and returns it home",
            file=sys.stderr,
        )
    else:
        print("nfs find-north: cancel refused: the fix had already ended", file=sys.stderr)
    return 130


def _cancel_quietly(client: FixClient, goal: Any) -> None:
    """On timeout, a live server is told to stop; a dead one cannot answer anyway."""
    future = goal.cancel_goal_async()
    deadline = time.monotonic() + 1.0
    while not future.done() and time.monotonic() < deadline:
        client.executor.spin_once(timeout_sec=ROUND)
