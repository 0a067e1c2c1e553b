"""Update keys of a ROS parameter YAML file (``node: ros__parameters: ...``), keeping the rest.

The file is edited line by line so that its comments and layout survive; the result is parsed
again and compared with the intended parameters, and only if that check fails is the file
rewritten from the parsed data (comments lost, values right).
"""

from __future__ import annotations

import copy
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nfs_ros.errors import ConfigError

NODE_KEYS = ("orchestrator", "/nfs/orchestrator", "/**")  # first present is updated


def format_value(value: float) -> str:
    """A float both YAML 1.1 (PyYAML) and 1.2 (yaml-cpp) read as a float."""
    text = f"{value:.6g}"
    mantissa, _, exponent = text.partition("e")
    if "." not in mantissa and mantissa not in ("inf", "-inf", "nan"):
        mantissa += ".0"
    return mantissa + ("e" + exponent if exponent else "")


def _key_pattern(key: str) -> re.Pattern[str]:
    quoted = re.escape(key)
    return re.compile(rf"^(\s*)(?:{quoted}|'{quoted}'|\"{quoted}\"):\s*(#.*)?$")


def _block_end(lines: list[str], start: int, indent: int) -> int:
    """Index after the last line of the block opened at ``start`` (children indented more)."""
    end = start + 1
    last = start + 1
    while end < len(lines):
        stripped = lines[end].strip()
        if stripped and not stripped.startswith("#"):
            if len(lines[end]) - len(lines[end].lstrip()) <= indent:
                break
            last = end + 1
        end += 1
    return last


def _find(lines: list[str], key: str, lo: int, hi: int, indent: int | None) -> int | None:
    pattern = _key_pattern(key)
    for i in range(lo, hi):
        match = pattern.match(lines[i])
        if match and (indent is None or len(match.group(1)) == indent):
            return i
    return None


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip())


def _edit(text: str, node: str, group: str, values: Mapping[str, str], note: str) -> str | None:
    lines = text.splitlines()
    top = _find(lines, node, 0, len(lines), 0)
    if top is None:
        block = [f"{node}:", "  ros__parameters:", f"    {group}:"]
        block += [f"      {k}: {v}  # {note}" for k, v in values.items()]
        return "\n".join([*lines, *([""] if lines else []), *block]) + "\n"
    top_end = _block_end(lines, top, 0)
    ros = _find(lines, "ros__parameters", top + 1, top_end, None)
    if ros is None:
        return None
    ros_indent = _indent(lines[ros])
    ros_end = _block_end(lines, ros, ros_indent)
    child = next(
        (_indent(lines[i]) for i in range(ros + 1, ros_end) if lines[i].strip()), ros_indent + 2
    )
    grp = _find(lines, group, ros + 1, ros_end, child)
    pending = dict(values)
    for key in list(pending):  # flat dotted keys (gyro.arw_...: 0.1) directly under ros__params
        i = _find(lines, f"{group}.{key}", ros + 1, ros_end, child)
        if i is not None:
            lines[i] = _replace_value(lines[i], pending.pop(key))
    if grp is None:
        if not pending:
            return "\n".join(lines) + "\n"
        pad = " " * child
        new = [f"{pad}{group}:"] + [f"{pad}  {k}: {v}  # {note}" for k, v in pending.items()]
        lines[ros_end:ros_end] = new
        return "\n".join(lines) + "\n"
    grp_end = _block_end(lines, grp, child)
    leaf = next(
        (_indent(lines[i]) for i in range(grp + 1, grp_end) if lines[i].strip()), child + 2
    )
    for key in list(pending):
        i = _find(lines, key, grp + 1, grp_end, leaf)
        if i is not None:
            lines[i] = _replace_value(lines[i], pending.pop(key))
    lines[grp_end:grp_end] = [f"{' ' * leaf}{k}: {v}  # {note}" for k, v in pending.items()]
    return "\n".join(lines) + "\n"


def _replace_value(line: str, value: str) -> str:
    match = re.match(r"^(\s*[^:#]+:\s*)([^#]*?)(\s*#.*)?$", line)
    if not match:
        return line
    return f"{match.group(1)}{value}{match.group(3) or ''}"


def update_parameters(
    path: Path, group: str, values: Mapping[str, float], note: str = "from ./nfs allan"
) -> str:
    """Set ``<node>.ros__parameters.<group>.<key>`` for each value, creating what is missing.

    Args:
        path: the YAML file (created if missing).
        group: parameter group, e.g. "gyro".
        values: key (without the group) → value.
        note: comment put on lines that are added.

    Returns:
        The node key that was updated.

    Raises:
        ConfigError: the file is not a YAML mapping of ROS parameters, or cannot be written.
    """
    import yaml  # PyYAML ships with rclpy; imported only when parameters are written

    try:
        text = path.read_text() if path.exists() else ""
        data: Any = yaml.safe_load(text) if text.strip() else {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read as YAML ({exc})") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a ROS parameter file (top level is not a mapping)")
    node = next((k for k in NODE_KEYS if k in data), NODE_KEYS[0])
    expected = copy.deepcopy(data)
    params = expected.setdefault(node, {})
    if params is None:
        params = expected[node] = {}
    if not isinstance(params, dict) or not isinstance(params.get("ros__parameters", {}), dict):
        raise ConfigError(f"{path}: '{node}' is not a 'ros__parameters' mapping")
    ros = params.setdefault("ros__parameters", {})
    nested = ros.get(group)
    if nested is not None and not isinstance(nested, dict):
        raise ConfigError(f"{path}: '{node}.ros__parameters.{group}' is not a mapping")
    for key, value in values.items():
        if f"{group}.{key}" in ros:
            ros[f"{group}.{key}"] = float(value)
        else:
            ros.setdefault(group, {})[key] = float(value)
    formatted = {k: format_value(float(v)) for k, v in values.items()}
    new_text = _edit(text, node, group, formatted, note)
    if new_text is None or _parses_to(new_text, expected) is False:
        new_text = yaml.safe_dump(expected, sort_keys=False)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(new_text)
        os.replace(tmp, path)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot write ({exc})") from exc
    return node


def _parses_to(text: str, expected: Any) -> bool:
    import yaml

    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError:
        return False
    return bool(_close(loaded, expected))


def _close(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= 1e-5 * max(abs(a), abs(b))  # 6 significant digits written
    return bool(a == b)
