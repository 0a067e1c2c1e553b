"""What every nfs_ros node shares as a managed (lifecycle) node: teardown on shutdown and error,
``start()`` for ``autostart``, and the ``main()`` that inits, builds, autostarts, spins and cleans
up (the Jazzy style of a component's executable)."""

from __future__ import annotations

import gc
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from nfs_ros.core.config import ParamSpec
from nfs_ros.params.files import node_main_argv


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """What `ros2 param describe` shows: description, read-only, range, accepted values."""
    desc = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
    if spec.choices:
        desc.additional_constraints = "one of: " + ", ".join(map(str, spec.choices))
    default = spec.default
    if isinstance(default, bool) or spec.low is None or spec.high is None:
        return desc
    if isinstance(default, int):
        desc.integer_range = [
            IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)
        ]
    elif isinstance(default, float) and not math.isnan(default):  # NaN default = "not set"
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)
        ]
    return desc


class ManagedNode(LifecycleNode):
    """A lifecycle node whose shutdown and error transitions both end in ``_teardown()``."""

    def declare_specs(self, specs: Iterable[ParamSpec]) -> None:
        """Declare a table of parameters (params/specs.py) with their descriptors."""
        for spec in specs:
            self.declare_parameter(spec.name, spec.default, descriptor(spec))

    def _teardown(self) -> None:
        """Release what configure made (ports, endpoints, open files); safe to call twice."""
        raise NotImplementedError

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def start(self) -> bool:
        """Configure and activate (what ``autostart`` does); False if a transition failed."""
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            return False
        return self.trigger_activate() == TransitionCallbackReturn.SUCCESS


def run_managed_node(
    make_node: Callable[[], ManagedNode],
    make_executor: Callable[[], Executor],
    args: Sequence[str] | None = None,
    name: str | None = None,
) -> int:
    """A node executable's main(): 1 when autostart's transitions failed, else 0 after Ctrl-C.

    ``name`` (default: the executable's file name) is the node whose sections of the
    ``--params-file`` files are checked first: a bad value is one line, not a traceback.
    """
    argv = list(sys.argv if args is None else args)
    if argv:
        argv = node_main_argv(argv, name or Path(argv[0]).name)
    rclpy.init(args=argv)
    node: ManagedNode | None = None
    code = 0
    try:
        node = make_node()
        executor = make_executor()
        executor.add_node(node)
        if bool(node.get_parameter("autostart").value) and not node.start():
            node.get_logger().error("start-up failed; staying unconfigured (see the reason above)")
            code = 1
        # A full collection walks every object of rclpy, numpy, ... (27 ms measured in the gyro
        # driver), stalling the streams; objects alive after start-up are never garbage.
        gc.freeze()
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


__all__ = ["ManagedNode", "run_managed_node"]
