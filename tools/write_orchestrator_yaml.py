"""Write config/orchestrator.yaml from nfs_ros/core/config.py: every parameter, commented.

Run after adding or changing a parameter: `./nfs exec python tools/write_orchestrator_yaml.py`.
test/orchestration/test_config.py checks that the file and the specs agree.
"""

from __future__ import annotations

import math
from pathlib import Path

from nfs_ros.core.config import NODE_NAME, ORCHESTRATOR_PARAMS, ParamSpec

HEADER = """\
# The orchestrator's parameters (docs/contract.md section 4), with their defaults and ranges.
# The same file serves the node (./nfs bringup --params FILE, or the launch file's
# orchestrator_params_file) and `./nfs replay BAG --params FILE`. Uncertainties are 1 sigma.
# Keyed /**/orchestrator: rcl applies it to the node in any namespace (a bare
# 'orchestrator:' would apply to /orchestrator only).
# Written by tools/write_orchestrator_yaml.py from nfs_ros/core/config.py.
"""


def yaml_value(value: float | int | bool | str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and math.isnan(value):
        return ".nan"
    return value if isinstance(value, str) else repr(value)


def comment(spec: ParamSpec) -> str:
    text = spec.description
    if spec.low is not None and spec.high is not None:
        text += f" (range {spec.low:g} to {spec.high:g})"
    if spec.read_only:
        text += " (read-only)"
    return text


def render() -> str:
    groups: dict[str, list[ParamSpec]] = {}
    for spec in ORCHESTRATOR_PARAMS:
        groups.setdefault(spec.name.rpartition(".")[0], []).append(spec)
    lines = [HEADER.rstrip("\n"), f"/**/{NODE_NAME}:", "  ros__parameters:"]
    for group, specs in groups.items():
        indent = "    "
        if group:
            lines.append(f"    {group}:")
            indent = "      "
        for spec in specs:
            lines.append(f"{indent}# {comment(spec)}")
            lines.append(f"{indent}{spec.name.rpartition('.')[2]}: {yaml_value(spec.default)}")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    target = Path(__file__).resolve().parents[1] / "config" / "orchestrator.yaml"
    target.write_text(render())
    print(f"wrote {target}")
