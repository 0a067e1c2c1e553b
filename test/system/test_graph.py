"""Names in the graph: what launch gives the orchestrator, two north finders in one domain, and
the orchestrator's lifecycle as a lifecycle manager drives it."""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from system_harness import ORCHESTRATOR, SIM, angle_error_deg, wait_future, wait_until

pytestmark = pytest.mark.system


def graph_names(node: Any) -> list[str]:
    return [f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()]


def test_launch_argv_gives_one_orchestrator_whose_streams_remap(ros_context: Any) -> None:
    """launch_ros runs the executable with `-r __node:=NAME -r __ns:=NS`: global arguments that
    rename every node of the process. One node, and topic remaps reach its stream inputs."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node, NodeNameNonExistentError

    from nfs_ros.nodes.orchestrator import Orchestrator

    launched = Context()
    # a namespace of its own: a stale process of another run may still hold /nfs on this domain
    argv = ["orchestrator", "--ros-args", "-r", "__node:=orchestrator", "-r", "__ns:=/nfs_argv"]
    argv += ["-r", "turntable/joint_states:=/joint_states"]
    rclpy.init(context=launched, domain_id=ros_context.get_domain_id(), args=argv)
    orchestrator = Orchestrator(context=launched)
    probe = Node("probe", context=ros_context)
    try:
        assert orchestrator.start()

        def topics() -> set[str]:
            try:
                by_node = probe.get_subscriber_names_and_types_by_node("orchestrator", "/nfs_argv")
            except NodeNameNonExistentError:  # not discovered yet
                return set()
            return {name for name, _ in by_node}

        # another participant: discovery may take a while on a loaded machine
        wait_until(lambda: "/joint_states" in topics(), 30.0, "the orchestrator's subscriptions")
        assert {"/nfs_argv/gyro/rate", "/nfs_argv/inclinometer/tilt", "/fix"} <= topics()
        assert "/nfs_argv/turntable/joint_states" not in topics()
        names = graph_names(probe)
        assert [n for n in names if n.startswith("/nfs_argv/")] == ["/nfs_argv/orchestrator"]
    finally:
        probe.destroy_node()
        orchestrator.destroy_node()
        rclpy.try_shutdown(context=launched)


def test_two_north_finders_side_by_side(ros_context: Any, tmp_path: Path) -> None:
    """Two namespaces of one domain: distinct node, topic and diagnostics names, and a fix in
    one of them sees its own rig only (the other rig's truth is 100 deg away)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nfs_interfaces.msg import NorthFix
    from nfs_interfaces.srv import FindNorth
    from rclpy.node import Node

    from nfs_ros.nodes.qos import LATCHED_QOS
    from nfs_ros.nodes.system import NorthFinderSystem, SystemOptions

    truths = {"nfs_a": 123.4, "nfs_b": 223.4}
    systems = []
    for namespace, truth in truths.items():
        overrides: dict[str, dict[str, Any]] = {
            "orchestrator": dict(ORCHESTRATOR, bag_dir=str(tmp_path / namespace)),
            "sim": dict(SIM, **{"sim.azimuth_deg": truth}),
            "gyro_driver": {"data_rate_hz": 100},
        }
        options = SystemOptions(sim=True, namespace=namespace, overrides=overrides)
        systems.append(NorthFinderSystem(options, context=ros_context))
    probe = Node("probe", context=ros_context)
    statuses: set[str] = set()
    headings: dict[str, list[Any]] = {namespace: [] for namespace in truths}

    def on_diagnostics(msg: DiagnosticArray) -> None:
        statuses.update(status.name for status in msg.status)

    probe.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
    for namespace in truths:
        probe.create_subscription(
            NorthFix, f"/{namespace}/heading", headings[namespace].append, LATCHED_QOS
        )
    try:
        for system in systems:
            system.start()
        assert systems[0]._executor is not None
        systems[0]._executor.add_node(probe)
        for system in systems:
            assert system.orchestrator is not None
            streams = system.orchestrator.streams.all_stats
            wait_until(
                lambda s=streams: all(
                    not math.isinf(x.silent_for(time.monotonic())) for x in s.values()
                ),
                20.0,
                "every device stream",
            )
        nodes = ("gyro_driver", "inclinometer_driver", "turntable", "orchestrator")
        expected = {f"/{namespace}/{node}" for namespace in truths for node in nodes}
        wait_until(lambda: expected <= set(graph_names(probe)), 30.0, "both graphs")
        ours = [n for n in graph_names(probe) if n.split("/")[1] in truths]
        assert [n for n, k in Counter(ours).items() if k > 1] == []
        for namespace in truths:
            assert probe.count_publishers(f"/{namespace}/gyro/rate") == 1
        wait_until(
            lambda: all(any(s.startswith(f"{fqn}: ") for s in statuses) for fqn in expected),
            20.0,
            f"a diagnostics status of each of {sorted(expected)} (have {sorted(statuses)})",
        )

        client = probe.create_client(FindNorth, "/nfs_a/find_north")
        assert client.wait_for_service(timeout_sec=10.0)
        answer = wait_future(client.call_async(FindNorth.Request()), 90.0)
        assert answer.success, answer.message
        sigma = math.degrees(math.sqrt(answer.fix.variance))
        error = angle_error_deg(math.degrees(answer.fix.azimuth), truths["nfs_a"])
        assert abs(error) < 4.0 * sigma, f"{error:.3f} deg off, sigma {sigma:.3f}"
        wait_until(lambda: len(headings["nfs_a"]) == 1, 5.0, "the heading in /nfs_a")
        assert headings["nfs_b"] == []
    finally:
        for system in systems:
            system.stop()
        probe.destroy_node()


def test_orchestrator_lifecycle_as_a_manager_drives_it(ros_context: Any, tmp_path: Path) -> None:
    """autostart false: unconfigured until told; requests refused unless active; the standard
    lifecycle services (what nav2_lifecycle_manager calls) report each state."""
    from lifecycle_msgs.srv import GetState
    from nfs_interfaces.srv import FindNorth
    from rclpy.node import Node

    from nfs_ros.nodes.system import NorthFinderSystem, SystemOptions

    overrides = {"orchestrator": {"autostart": False, "record": False, "latitude_deg": 40.0}}
    options = SystemOptions(namespace="nfs", overrides=overrides, nodes=("orchestrator",))
    system = NorthFinderSystem(options, context=ros_context)
    client = Node("lifecycle_client", namespace="nfs", context=ros_context)
    get_state = client.create_client(GetState, "orchestrator/get_state")
    find_north = client.create_client(FindNorth, "find_north")

    def state() -> str:
        return str(wait_future(get_state.call_async(GetState.Request()), 10.0).current_state.label)

    def call() -> Any:
        assert find_north.wait_for_service(timeout_sec=10.0)
        return wait_future(find_north.call_async(FindNorth.Request()), 30.0)

    try:
        system.start()
        assert system._executor is not None
        system._executor.add_node(client)
        assert get_state.wait_for_service(timeout_sec=10.0)
        orchestrator = system.orchestrator
        assert orchestrator is not None
        assert state() == "unconfigured"
        assert not find_north.wait_for_service(timeout_sec=0.5)  # offered from configure on

        orchestrator.trigger_configure()
        assert state() == "inactive"
        refused = call()
        assert not refused.success and "not active" in refused.message

        orchestrator.trigger_activate()
        assert state() == "active"
        served = call()  # no devices here: the request is served and fails on the streams
        assert not served.success and "never received" in served.message

        orchestrator.trigger_deactivate()
        assert "not active" in call().message
        orchestrator.trigger_cleanup()
        assert state() == "unconfigured"
        wait_until(lambda: not find_north.service_is_ready(), 5.0, "find_north withdrawn")
    finally:
        system.stop()
        client.destroy_node()
