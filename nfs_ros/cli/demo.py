"""`./nfs demo`: the simulated system, one fix, the heading against the simulated truth."""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from nfs_ros.errors import FixAbortedError, NfsError

if TYPE_CHECKING:  # rclpy is imported only when the demo runs
    from nfs_ros.nodes.system import NorthFinderSystem

#: A short sequence so the demo ends in under a minute (the default dwells 30 s a position).
#: The settle time stays the default, so `./nfs replay BAG` reproduces the demo's fix exactly.
DEMO_ORCHESTRATOR: dict[str, Any] = {"dwell_time": 8.0, "scheme": "four_position"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scheme", default=DEMO_ORCHESTRATOR["scheme"], help="scheme to run")
    parser.add_argument(
        "--dwell", type=float, default=DEMO_ORCHESTRATOR["dwell_time"], help="s per position"
    )
    parser.add_argument(
        "--azimuth",
        type=float,
        default=None,
        help="simulated truth, deg (default: config/sim.yaml)",
    )
    parser.add_argument(
        "--latitude",
        type=float,
        default=None,
        help="simulated site latitude, deg (default: config/sim.yaml)",
    )
    parser.add_argument("--bag-dir", type=Path, default=Path("bags"), help="where the bag goes")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    import domain_coordinator
    from nfs_interfaces.srv import FindNorth
    from rclpy.node import Node

    from nfs_ros.nodes.context import init_context
    from nfs_ros.nodes.fix_messages import north_fix_summary
    from nfs_ros.nodes.system import NorthFinderSystem, SystemOptions

    sim: dict[str, Any] = {}
    if args.azimuth is not None:
        sim["sim.azimuth_deg"] = float(args.azimuth)
    if args.latitude is not None:
        sim["sim.latitude_deg"] = float(args.latitude)
    orchestrator = dict(
        DEMO_ORCHESTRATOR,
        scheme=args.scheme,
        dwell_time=float(args.dwell),
        bag_dir=str(args.bag_dir),
    )
    started = time.monotonic()
    with domain_coordinator.domain_id() as domain_id:  # a private domain: no cross-talk
        context = init_context(int(domain_id))
        system = NorthFinderSystem(
            SystemOptions(sim=True, overrides={"orchestrator": orchestrator, "sim": sim}),
            context=context,
        )
        try:
            system.start()
            client_node = Node(
                "nfs_demo_client", namespace=system.options.namespace, context=context
            )
            assert system._executor is not None
            system._executor.add_node(client_node)
            client = client_node.create_client(FindNorth, "find_north")
            if not client.wait_for_service(timeout_sec=10.0):
                raise NfsError("the orchestrator did not come up")
            _wait_for_streams(system)
            print(
                f"nfs demo: simulated truth {system.truth_azimuth_deg:.3f} deg at latitude "
                f"{system.rig.params.latitude_deg:.3f} deg; running {args.scheme}, "
                f"{args.dwell:g} s per position ...",
                flush=True,
            )
            future = client.call_async(FindNorth.Request())
            while not future.done():
                time.sleep(0.1)
            result = future.result()
            truth = system.truth_azimuth_deg
        finally:
            system.stop()
            context.try_shutdown()
    if result is None or not result.success:
        raise FixAbortedError(result.message if result is not None else "no answer")
    summary = north_fix_summary(result.fix)
    error = (float(summary["azimuth_deg"]) - truth + 180.0) % 360.0 - 180.0  # type: ignore[arg-type]
    bag = result.message.rsplit("; bag ", 1)[-1] if "; bag " in result.message else ""
    if args.json:
        print(
            json.dumps(
                {
                    **summary,
                    "truth_deg": truth,
                    "error_deg": error,
                    "bag": bag,
                    "wall_time_s": time.monotonic() - started,
                }
            )
        )
        return 0
    sigma = float(summary["sigma_deg"])  # type: ignore[arg-type]
    print(f"  fix:    {summary['azimuth_deg']:.3f} deg +- {sigma:.3f} deg (1 sigma)")
    print(f"  truth:  {truth:.3f} deg   error {error:+.3f} deg = {error / sigma:+.2f} sigma")
    budget = summary["budget_deg"]
    assert isinstance(budget, dict)
    print("  budget: " + ", ".join(f"{k} {v:.4f}" for k, v in budget.items()) + " deg (1 sigma)")
    print(f"  bag:    {bag}")
    print(f"  wall time {time.monotonic() - started:.1f} s")
    return 0


def _wait_for_streams(system: NorthFinderSystem, timeout: float = 10.0) -> None:
    """The orchestrator has heard every stream (the drivers are up and the devices talk)."""
    deadline = time.monotonic() + timeout
    assert system.orchestrator is not None
    streams = system.orchestrator.streams.all_stats
    while time.monotonic() < deadline:
        if all(not math.isinf(s.silent_for(time.monotonic())) for s in streams.values()):
            return
        time.sleep(0.1)
    raise NfsError("the simulated devices did not start streaming")
