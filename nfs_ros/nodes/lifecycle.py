"""What every nfs_ros node shares as a managed (lifecycle) node: teardown on shutdown and error,
``start()`` for ``autostart``, and the ``main()`` that inits, builds, autostarts, spins and cleans
up (the Jazzy style of a component's executable)."""

from __future__ import annotations

import gc
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from nfs_ros.params.files import node_main_argv


class ManagedNode(LifecycleNode):
    """A lifecycle node whose shutdown and error transitions both end in ``_teardown()``."""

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
