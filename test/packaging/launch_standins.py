"""Minimal stand-ins for `launch` and `launch_ros` (not installable here), only to evaluate
launch/bringup.launch.py and turn its actions into the command lines launch_ros would run.

Faithful to the Jazzy sources, read from ros2/launch_ros at 62c56e53e868 (branch jazzy),
launch_ros/actions/node.py and lifecycle_node.py, and ros2/launch at 09403fcebedb,
launch/actions/execute_process.py and execute_local.py:

- the keyword arguments accepted are those of `Node.__init__`, `LifecycleNode.__init__` (name
  and namespace required) and `ExecuteProcess`/`ExecuteLocal`; anything else is an error;
- the command line is ``[executable, *arguments, '--ros-args', '-r', '__node:=NAME',
  '-r', '__ns:=/NS', --params-file per parameter entry]``; a relative namespace is made
  absolute; a dict entry becomes a temporary YAML keyed by the full node name;
- a substituted string parameter value is read back with yaml.safe_load, as launch_ros's
  ``evaluate_parameter_dict`` does.
"""

from __future__ import annotations

import sys
import tempfile
import types
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

NODE_KWARGS = {
    "executable", "package", "name", "namespace", "exec_name", "parameters", "remappings",
    "ros_arguments", "arguments",
}  # fmt: skip
EXECUTE_KWARGS = {
    "prefix", "cwd", "env", "additional_env", "shell", "sigterm_timeout", "sigkill_timeout",
    "emulate_tty", "output", "output_format", "cached_output", "log_cmd", "on_exit", "respawn",
    "respawn_delay", "respawn_max_retries",
}  # fmt: skip


@dataclass
class LaunchConfiguration:
    variable_name: str
    default: Any = None


@dataclass
class DeclareLaunchArgument:
    name: str
    default_value: str | None = None
    description: str = ""
    choices: list[str] | None = None


@dataclass
class LifecycleNode:
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __init__(self, **kwargs: Any) -> None:
        unknown = set(kwargs) - NODE_KWARGS - EXECUTE_KWARGS
        if unknown:
            raise TypeError(f"LifecycleNode got unexpected keyword arguments {sorted(unknown)}")
        for required in ("name", "namespace", "executable"):
            if required not in kwargs:
                raise TypeError(f"LifecycleNode missing required keyword argument '{required}'")
        self.kwargs = kwargs


@dataclass
class LaunchDescription:
    entities: list[Any]


def _evaluate(value: Any, arguments: Mapping[str, str]) -> Any:
    if isinstance(value, LaunchConfiguration):
        return arguments[value.variable_name]
    return value


@dataclass(frozen=True)
class LaunchedNode:
    """What launch_ros would start for one action."""

    executable: str
    name: str
    namespace: str
    respawn: bool
    argv_tail: list[str]  # everything after the executable

    @property
    def fqn(self) -> str:
        return f"{self.namespace.rstrip('/')}/{self.name}"


def launched_nodes(description: LaunchDescription, **overrides: str) -> list[LaunchedNode]:
    """The node actions with every launch argument at its default unless overridden."""
    arguments: dict[str, str] = {
        entity.name: str(entity.default_value)
        for entity in description.entities
        if isinstance(entity, DeclareLaunchArgument)
    }
    unknown = set(overrides) - set(arguments)
    if unknown:
        raise KeyError(f"no launch arguments {sorted(unknown)}")
    arguments.update(overrides)
    nodes = []
    for entity in description.entities:
        if not isinstance(entity, LifecycleNode):
            continue
        kw = {key: _evaluate(value, arguments) for key, value in entity.kwargs.items()}
        namespace = "/" + str(kw["namespace"]).strip("/")
        name = str(kw["name"])
        tail = [*map(str, kw.get("arguments") or [])]
        if kw.get("ros_arguments"):
            tail += ["--ros-args", *map(str, kw["ros_arguments"])]
        tail += ["--ros-args", "-r", f"__node:={name}", "-r", f"__ns:={namespace}"]
        for entry in kw.get("parameters") or []:
            tail += ["--params-file", _parameter_file(entry, arguments, f"{namespace}/{name}")]
        nodes.append(
            LaunchedNode(str(kw["executable"]), name, namespace, bool(kw.get("respawn")), tail)
        )
    return nodes


def _parameter_file(entry: Any, arguments: Mapping[str, str], fqn: str) -> str:
    if isinstance(entry, dict):
        params = {
            key: yaml.safe_load(_evaluate(value, arguments))
            if isinstance(value, LaunchConfiguration)
            else value
            for key, value in entry.items()
        }
        with tempfile.NamedTemporaryFile(
            "w", prefix="launch_params_", suffix=".yaml", delete=False
        ) as handle:
            yaml.safe_dump({fqn: {"ros__parameters": params}}, handle)
            return handle.name
    return str(_evaluate(entry, arguments))


@contextmanager
def standins() -> Iterator[None]:
    """`launch`, `launch.actions`, `launch.substitutions`, `launch_ros.actions` in sys.modules."""
    modules: dict[str, dict[str, Any]] = {
        "launch": {"LaunchDescription": LaunchDescription},
        "launch.actions": {"DeclareLaunchArgument": DeclareLaunchArgument},
        "launch.substitutions": {"LaunchConfiguration": LaunchConfiguration},
        "launch_ros": {},
        "launch_ros.actions": {"LifecycleNode": LifecycleNode},
    }
    saved = {name: sys.modules.get(name) for name in modules}
    for name, attributes in modules.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        sys.modules[name] = module
    try:
        yield
    finally:
        for name, previous in saved.items():
            if previous is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = previous


def load_launch_description(path: Path) -> LaunchDescription:
    """Run the launch file's generate_launch_description() against the stand-ins."""
    with standins():
        namespace: dict[str, Any] = {"__file__": str(path), "__name__": "launch_file"}
        exec(compile(path.read_text(), str(path), "exec"), namespace)
        description = namespace["generate_launch_description"]()
    assert isinstance(description, LaunchDescription)
    return description
