"""ROS parameter files checked against the nodes' declared parameters before rcl reads them.

Every way of starting nfs_ros hands a parameter file to rcl (``--params-file``), which applies
a section to a node when the section's key matches the node's fully qualified name, with rclpy's
rule: a missing leading ``/`` is added, ``/*`` stands for one namespace level and ``/**`` for any
number (``orchestrator:`` therefore applies to ``/orchestrator`` only, ``/**/orchestrator:`` in
every namespace). This module applies the same rule to say, before anything starts, what rcl and
rclpy would otherwise say with a traceback or not at all:

- a key given twice (YAML would silently keep the last) is an error;
- a value of the wrong type, out of its declared range, NaN or infinite is an error: one line
  with the file, line, key, value and what is expected;
- an integer where a double is declared is what ROS users write (``dwell_time: 10``): it is
  accepted, and rcl is handed a normalized copy of the file with ``10.0`` (rclpy refuses an
  integer override of a double parameter);
- an unknown key, or a section that applies to no node, is a warning naming the closest known
  key or the section key that would apply; ``strict`` makes these errors.
"""

from __future__ import annotations

import atexit
import difflib
import math
import re
import shutil
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from nfs_ros.core.config import PARAM_SPECS, OrchestratorConfig, ParamSpec
from nfs_ros.errors import ConfigError

PARAMS_KEY = "ros__parameters"
# what any node may carry without declaring it in our tables
IGNORED_PREFIXES = ("qos_overrides.",)


class ParamFileError(ConfigError):
    """A parameter file cannot be used; the message has one line per problem."""


@dataclass(frozen=True)
class Entry:
    """One parameter of one section: dotted name, value, its line, its path in the document."""

    name: str
    value: Any
    line: int
    path: tuple[str, ...]


@dataclass(frozen=True)
class Section:
    """One top-level node key of a file and its ``ros__parameters``."""

    key: str
    line: int
    entries: tuple[Entry, ...]

    def applies_to(self, fqn: str) -> bool:
        return name_matches(self.key, fqn)


def name_matches(key: str, fqn: str) -> bool:
    """rclpy's rule for a parameter-file key against a node's fully qualified name (its
    ``_populate_node_parameters_from_rcl_params``: ``/*`` -> ``(/\\w+)``, a full match)."""
    pattern = key if key.startswith("/") else "/" + key
    return re.fullmatch(pattern.replace("/*", r"(/\w+)"), fqn) is not None


def node_fqn(namespace: str, name: str) -> str:
    """``/ns/name`` (``/name`` in the root namespace)."""
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


# ---- reading ----


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader (what launch_ros and ros2cli read parameter files with)."""


def _where(path: Path, node: yaml.Node) -> str:
    return f"{path}:{node.start_mark.line + 1}"


def _mapping_items(
    loader: _Loader, node: yaml.MappingNode, path: Path
) -> list[tuple[str, yaml.Node]]:
    """The (key, value node) pairs of a mapping; a key given twice is an error."""
    seen: dict[str, int] = {}
    items = []
    for key_node, value_node in node.value:
        key = str(loader.construct_object(key_node))
        if key in seen:
            raise ParamFileError(
                f"{_where(path, key_node)}: key '{key}' given twice (first at line "
                f"{seen[key]}); YAML would silently keep the last"
            )
        seen[key] = key_node.start_mark.line + 1
        items.append((key, value_node))
    return items


def _entries(
    loader: _Loader, node: yaml.MappingNode, path: Path, prefix: tuple[str, ...]
) -> list[Entry]:
    found: list[Entry] = []
    for key, value_node in _mapping_items(loader, node, path):
        here = (*prefix, key)
        if isinstance(value_node, yaml.MappingNode):
            found.extend(_entries(loader, value_node, path, here))
        else:
            value = loader.construct_object(value_node, deep=True)
            found.append(Entry(".".join(here), value, value_node.start_mark.line + 1, here))
    return found


def read_file(path: Path) -> tuple[Any, list[Section]]:
    """The document (plain data) and its node sections.

    Raises:
        ParamFileError: unreadable, not YAML, a duplicate key, or not the ROS layout
            (``NODE: ros__parameters: {...}``).
    """
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    loader = _Loader(text)
    try:
        root = loader.get_single_node()
        if root is None:
            return {}, []
        if not isinstance(root, yaml.MappingNode):
            raise ParamFileError(f"{path}: not a parameter file (no top-level mapping)")
        sections = []
        for key, value_node in _mapping_items(loader, root, path):
            items = (
                dict(_mapping_items(loader, value_node, path))
                if isinstance(value_node, yaml.MappingNode)
                else {}
            )
            params = items.get(PARAMS_KEY)
            if not isinstance(params, yaml.MappingNode) or len(items) != 1:
                raise ParamFileError(
                    f"{_where(path, value_node)}: '{key}' must hold exactly "
                    f"'{PARAMS_KEY}:' with a mapping of parameters"
                )
            entries = _entries(loader, params, path, ())
            _check_dotted_twice(entries, path)
            line = next(k.start_mark.line + 1 for k, v in root.value if v is value_node)
            sections.append(Section(key, line, tuple(entries)))
        document = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ParamFileError(f"{path}{line}: not valid YAML: {problem}") from None
    finally:
        loader.dispose()
    return document, sections


def _check_dotted_twice(entries: Iterable[Entry], path: Path) -> None:
    """``gyro: {arw: 1}`` and ``gyro.arw: 2`` in one section name one parameter twice."""
    lines: dict[str, int] = {}
    for entry in entries:
        if entry.name in lines:
            raise ParamFileError(
                f"{path}:{entry.line}: parameter '{entry.name}' given twice (also at line "
                f"{lines[entry.name]})"
            )
        lines[entry.name] = entry.line


# ---- checking ----


def _expected(spec: ParamSpec) -> str:
    kind = type(spec.default)
    if kind is bool:
        return "true or false"
    if kind is str:
        return f"one of {', '.join(map(str, spec.choices))}" if spec.choices else "a string"
    name = "an integer" if kind is int else "a number"
    if spec.choices:
        return f"{name}, one of {', '.join(map(str, spec.choices))}"
    if spec.low is not None and spec.high is not None:
        return f"{name} in [{spec.low:g}, {spec.high:g}]"
    return name


def _allows_nan(spec: ParamSpec) -> bool:
    """NaN is a value only where it is the default ("not set": latitude_deg)."""
    return isinstance(spec.default, float) and math.isnan(spec.default)


def check_value(spec: ParamSpec, value: Any) -> tuple[Any, str | None]:
    """(the value rcl should be handed, None) or (value, what is wrong with it)."""
    kind = type(spec.default)
    if kind is bool:
        return value, None if isinstance(value, bool) else "not a boolean"
    if kind is str:
        if not isinstance(value, str):
            return value, "not a string (quote it)"
        if spec.choices and value not in spec.choices:
            return value, "not an accepted value"
        return value, None
    if isinstance(value, bool) or not isinstance(value, int | float):
        return value, "not a number"
    if kind is int and not isinstance(value, int):
        return value, "not an integer"
    number = float(value) if kind is float else value
    if math.isnan(number):
        return number, None if _allows_nan(spec) else "NaN"
    if math.isinf(number):
        return number, "infinite"
    if (spec.low is not None and number < spec.low) or (
        spec.high is not None and number > spec.high
    ):
        return number, "out of range"
    if spec.choices and number not in spec.choices:
        return number, "not an accepted value"
    return number, None


@dataclass
class CheckedFiles:
    """The files to hand to rcl (normalized copies where a value was coerced), the warnings,
    and per node the parameter values the files give it (files in order, later wins)."""

    paths: list[Path] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    values: dict[str, dict[str, Any]] = field(default_factory=dict)

    def ros_args(self) -> list[str]:
        """``--ros-args --params-file F ...`` for rcl (empty when there are no files)."""
        args = [arg for path in self.paths for arg in ("--params-file", str(path))]
        return ["--ros-args", *args] if args else []


def check_files(
    files: Sequence[Path],
    nodes: Mapping[str, Sequence[ParamSpec]],
    *,
    strict: bool = False,
    accept_prefixes: Sequence[str] = (),
) -> CheckedFiles:
    """Check parameter files against the nodes that will read them.

    Args:
        files: in the order rcl gets them.
        nodes: fully qualified node name -> that node's declared parameters.
        strict: unknown keys and sections that apply to no node are errors, not warnings.
        accept_prefixes: dotted-name prefixes that are not node parameters but are known
            (``sim.``: the simulator's, read by the bringup).

    Raises:
        ParamFileError: one line per problem.
    """
    result = CheckedFiles(values={fqn: {} for fqn in nodes})
    errors: list[str] = []
    for path in files:
        document, sections = read_file(path)
        coerced: list[tuple[Entry, Section, Any]] = []
        for section in sections:
            targets = [fqn for fqn in nodes if section.applies_to(fqn)]
            if not targets:
                if not section.entries or all(
                    e.name.startswith(tuple(accept_prefixes)) for e in section.entries
                ):
                    continue
                result.warnings.append(
                    f"{path}:{section.line}: section '{section.key}' applies to no node here "
                    f"({', '.join(nodes)}){_section_hint(section.key, nodes)}"
                )
                continue
            for entry in section.entries:
                outcome = _check_entry(path, section, entry, targets, nodes, accept_prefixes)
                value = entry.value
                if isinstance(outcome, _Unknown):
                    result.warnings.append(outcome.text)
                    continue
                if isinstance(outcome, str):
                    errors.append(outcome)
                    continue
                if isinstance(outcome, _Coerced):
                    coerced.append((entry, section, outcome.value))
                    value = outcome.value
                for fqn in targets:
                    if entry.name.startswith(tuple(accept_prefixes)) or any(
                        spec.name == entry.name for spec in nodes[fqn]
                    ):
                        result.values[fqn][entry.name] = value
        result.paths.append(_normalized(path, document, coerced) if coerced else path)
    if strict:
        errors.extend(result.warnings)
        result.warnings = []
    if errors:
        raise ParamFileError("\n".join([*errors, *(f"warning: {w}" for w in result.warnings)]))
    return result


@dataclass(frozen=True)
class _Unknown:
    text: str


@dataclass(frozen=True)
class _Coerced:
    value: Any


def _check_entry(
    path: Path,
    section: Section,
    entry: Entry,
    targets: Sequence[str],
    nodes: Mapping[str, Sequence[ParamSpec]],
    accept_prefixes: Sequence[str],
) -> str | _Unknown | _Coerced | None:
    """None (fine), a warning, a coerced value, or the error line of one entry."""
    if entry.name.startswith((*IGNORED_PREFIXES, *accept_prefixes)):
        return None
    specs = [spec for fqn in targets for spec in nodes[fqn] if spec.name == entry.name]
    if not specs:
        known = sorted({spec.name for fqn in targets for spec in nodes[fqn]})
        close = difflib.get_close_matches(entry.name, known, n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        elsewhere = sorted(
            fqn for fqn, specs_ in nodes.items() if any(s.name == entry.name for s in specs_)
        )
        if elsewhere and not close:
            hint = f"; it is a parameter of {', '.join(elsewhere)}"
        where = targets[0] if len(targets) == 1 else f"the {len(targets)} nodes it applies to"
        return _Unknown(
            f"{path}:{entry.line}: unknown parameter '{entry.name}' for {where} "
            f"(section '{section.key}'){hint}"
        )
    coerced: Any = None
    for spec in specs:
        value, problem = check_value(spec, entry.value)
        if problem is not None:
            return (
                f"{path}:{entry.line}: {entry.name}: {entry.value!r} is {problem}; expected "
                f"{_expected(spec)}"
            )
        if type(value) is not type(entry.value):
            coerced = value
    return _Coerced(coerced) if coerced is not None else None


def _section_hint(key: str, nodes: Mapping[str, Sequence[ParamSpec]]) -> str:
    base = key.rstrip("/").rsplit("/", 1)[-1]
    names = {fqn.rsplit("/", 1)[-1] for fqn in nodes}
    if base in names:
        return f"; under ROS '{key}' matches a full node name: write '/**/{base}'"
    close = difflib.get_close_matches(base, sorted(names), n=1, cutoff=0.6)
    return f"; did you mean '/**/{close[0]}'?" if close else ""


_TEMP_DIRS: list[str] = []


def _remove_temp_dirs() -> None:
    for directory in _TEMP_DIRS:
        shutil.rmtree(directory, ignore_errors=True)


def _normalized(path: Path, document: Any, coerced: list[tuple[Entry, Section, Any]]) -> Path:
    """A copy of the file with the coerced values (read by rcl; removed at exit)."""
    for entry, section, value in coerced:
        mapping = document[section.key][PARAMS_KEY]
        for key in entry.path[:-1]:
            mapping = mapping[key]
        mapping[entry.path[-1]] = value
    if not _TEMP_DIRS:
        atexit.register(_remove_temp_dirs)
    directory = tempfile.mkdtemp(prefix="nfs_params_")
    _TEMP_DIRS.append(directory)
    target = Path(directory) / path.name
    target.write_text(
        f"# {path}, with integers given for doubles written as doubles (nfs_ros)\n"
        + yaml.safe_dump(document, default_flow_style=False, sort_keys=False)
    )
    return target


def load_orchestrator_config(
    path: Path | None, *, namespace: str = "nfs", strict: bool = False
) -> OrchestratorConfig:
    """The orchestrator's configuration from its parameter file, as the node in ``namespace``
    would get it from rcl; warnings go to stderr.

    Raises:
        ConfigError: a problem in the file (one line each).
    """
    return OrchestratorConfig.from_mapping(
        orchestrator_values(path, namespace=namespace, strict=strict)
    )


def orchestrator_values(
    path: Path | None, *, namespace: str = "nfs", strict: bool = False
) -> dict[str, Any]:
    """The orchestrator parameters a file sets (dotted names; those it does not set absent),
    checked as for the node in ``namespace`` (``replay --params``: over a bag's recorded
    parameters); warnings go to stderr.

    Raises:
        ConfigError: a problem in the file (one line each).
    """
    from nfs_ros.params.specs import NODE_PARAMS

    if path is None:
        return {}
    fqn = node_fqn(namespace, "orchestrator")
    checked = check_files([path], {fqn: NODE_PARAMS["orchestrator"]}, strict=strict)
    for warning in checked.warnings:
        print(f"nfs: warning: {warning}", file=sys.stderr)
    own = set(PARAM_SPECS)
    return {key: value for key, value in checked.values[fqn].items() if key in own}


def checked_argv(argv: Sequence[str], node_name: str) -> list[str]:
    """A node executable's command line with its ``--params-file`` files checked for the node
    it will be (``-r __ns:=`` and ``-r __node:=`` as rcl reads them) and replaced by normalized
    copies where a value was coerced; warnings go to stderr. What `ros2 launch` and `ros2 run`
    pass works unchanged: rcl still reads every file.

    Raises:
        ParamFileError: a problem in a file (one line each).
    """
    from nfs_ros.params.specs import NODE_PARAMS

    args = list(argv)
    namespace, name, files = "", node_name, []
    in_ros_args = False
    for i, arg in enumerate(args):
        if arg == "--ros-args":
            in_ros_args = True
        elif arg == "--":
            in_ros_args = False
        elif in_ros_args and arg in ("-r", "--remap") and i + 1 < len(args):
            rule = args[i + 1]
            if rule.startswith("__ns:="):
                namespace = rule.split(":=", 1)[1]
            elif rule.startswith("__node:="):
                name = rule.split(":=", 1)[1]
        elif in_ros_args and arg == "--params-file" and i + 1 < len(args):
            files.append(i + 1)
    if not files:
        return args
    fqn = node_fqn(namespace, name)
    checked = check_files([Path(args[i]) for i in files], {fqn: NODE_PARAMS[node_name]})
    for warning in checked.warnings:
        print(f"{node_name}: warning: {warning}", file=sys.stderr)
    for index, path in zip(files, checked.paths, strict=True):
        args[index] = str(path)
    return args


def node_main_argv(argv: Sequence[str], node_name: str) -> list[str]:
    """:func:`checked_argv` for a node's ``main()``: a bad file ends the process with one line
    on stderr and exit status 2 instead of a traceback from ``declare_parameter``."""
    try:
        return checked_argv(argv, node_name)
    except ParamFileError as exc:
        print(f"{node_name}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
