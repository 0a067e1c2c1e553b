"""Set keys of a ROS parameter YAML file in place, keeping every comment and every other key.

The file goes through ruamel.yaml's round-trip loader and dumper, so comments, key order, quotes
and layout survive; a value is replaced where it stands. A file that does not parse, or that
holds a key twice, is refused before anything is written. The result is read back twice before
it replaces the file: by ruamel (nothing but the written keys changed) and by the check the
bringup runs before it hands the file to rcl (``params.files.check_files``: the node will get
the new values, within their declared ranges).

Node sections recognised (rclpy's rule, ``params.files.name_matches``): ``/**`` and every key
that matches the orchestrator's name ``/nfs/orchestrator`` (``/**/orchestrator``,
``/nfs/orchestrator``, ``/*/orchestrator``; a bare ``orchestrator:`` means ``/orchestrator`` and
does not apply). A key is replaced in every such section that sets it (no stale value can
shadow the new one), and a key set nowhere is added to the last node-specific section (or ``/**``),
nested (``gyro: key:``) or dotted (``gyro.key:``) as the section already writes that group; a
file without any section for the node gets a ``/**/orchestrator`` section.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, MutableMapping
from pathlib import Path
from typing import Any

from nfs_ros.errors import ConfigError

NODE_FQN = "/nfs/orchestrator"  # the orchestrator as the bringup and the launch file start it
NEW_SECTION = "/**/orchestrator"  # what a file without a section for the node gets
WILDCARD = "/**"
PARAMS_KEY = "ros__parameters"


class _Float(float):
    """A float written so YAML 1.1 (PyYAML, what rclpy loads with) and 1.2 both read a float."""


def format_value(value: float) -> str:
    """``value`` as a YAML float: 6 significant digits, always a '.' in the mantissa."""
    if math.isnan(value):
        return ".nan"
    if math.isinf(value):
        return ".inf" if value > 0 else "-.inf"
    text = f"{value:.6g}"
    mantissa, _, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return mantissa + ("e" + exponent if exponent else "")


def _yaml() -> Any:
    from ruamel.yaml import YAML

    yaml = YAML(typ="rt")
    yaml.preserve_quotes = True
    yaml.width = 4096  # never re-wrap a long comment or value
    yaml.allow_duplicate_keys = False
    yaml.representer.add_representer(
        _Float, lambda rep, v: rep.represent_scalar("tag:yaml.org,2002:float", format_value(v))
    )
    return yaml


def _indent_of(text: str) -> int:
    """Indentation step of the file's block mappings (2 if it has none)."""
    for line in text.splitlines():
        stripped = line.lstrip(" ")
        if stripped and not stripped.startswith("#") and len(line) > len(stripped):
            return len(line) - len(stripped)
    return 2


def _load(yaml: Any, text: str, where: str) -> Any:
    from ruamel.yaml.error import MarkedYAMLError, YAMLError

    try:
        return yaml.load(text)
    except MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = " ".join(str(exc.problem or exc.context or "invalid YAML").split())
        if "duplicate key" in str(exc):
            problem = f"duplicate key ({problem})"
        raise ConfigError(f"{where}{line}: cannot parse as YAML: {problem}") from None
    except YAMLError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{where}: cannot parse as YAML: {first}") from None


def _sections(data: Mapping[Any, Any], fqn: str, where: str) -> tuple[list[Any], Any]:
    """(node-specific section keys that apply to ``fqn``, in file order; the ``/**`` key)."""
    from nfs_ros.params.files import name_matches

    specific = []
    wildcard = None
    for key in data:
        text = str(key)
        if text == WILDCARD:
            wildcard = key
        elif name_matches(text, fqn):
            specific.append(key)
        else:
            continue
        section = data[key]
        if not isinstance(section, Mapping) or not isinstance(section.get(PARAMS_KEY), Mapping):
            raise ConfigError(f"{where}: '{text}' has no {PARAMS_KEY} mapping")
    return specific, wildcard


def _lookup(params: Mapping[Any, Any], group: str, key: str) -> tuple[Any, str] | None:
    """(the mapping holding it, its key there) for ``group.key``, nested or dotted."""
    dotted = f"{group}.{key}"
    if dotted in params:
        return params, dotted
    nested = params.get(group)
    if isinstance(nested, Mapping) and key in nested:
        return nested, key
    return None


def _add(params: Any, group: str, key: str, value: _Float, note: str) -> None:
    from ruamel.yaml.comments import CommentedMap

    nested = params.get(group)
    if nested is None and any(str(k).startswith(group + ".") for k in params):
        params[f"{group}.{key}"] = value  # the section writes this group dotted
        _set_comment(params, f"{group}.{key}", note)
        return
    if nested is None:
        nested = params[group] = CommentedMap()
    elif not isinstance(nested, Mapping):
        raise ConfigError(f"'{group}' is not a mapping of parameters")
    nested[key] = value
    _set_comment(nested, key, note)


def _set_comment(mapping: Any, key: Any, text: str) -> None:
    """Put ``# text`` at the end of ``key``'s line, keeping the comment lines that follow it.

    ruamel stores the comment lines between two keys in the first key's end-of-line token, so
    replacing that token would drop them: only its first line is replaced.
    """
    entry = mapping.ca.items.get(key)
    if entry is None or len(entry) < 3 or entry[2] is None:
        mapping.yaml_add_eol_comment("# " + text, key, column=0)
        entry = mapping.ca.items[key]
    token = entry[2]
    value = token.value
    if value.lstrip(" ").startswith("#"):  # the line has a comment: replace it
        value = value[value.index("\n") :] if "\n" in value else ""
    token.value = " # " + text + value  # the emitter adds one more space


def _comment_of(mapping: Any, key: Any) -> str | None:
    """Text of the comment at the end of ``key``'s line, if any."""
    entry = mapping.ca.items.get(key)
    token = entry[2] if entry is not None and len(entry) > 2 else None
    if token is None or not token.value.lstrip(" ").startswith("#"):
        return None
    return str(token.value.lstrip(" ")[1:].split("\n", 1)[0].strip())


def _plain(node: Any) -> Any:
    """Plain dicts/lists/scalars of a ruamel tree (for comparing two loads)."""
    if isinstance(node, Mapping):
        return {str(k): _plain(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_plain(v) for v in node]
    if isinstance(node, float):
        return float(node)
    return node


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return abs(a - b) <= 1e-5 * max(abs(a), abs(b))  # 6 significant digits are written
    return bool(type(a) is type(b) and a == b)


def update_parameters(
    path: Path,
    group: str,
    values: Mapping[str, float],
    note: str = "from ./nfs allan",
    *,
    comments: Mapping[str, str] | None = None,
    node: str = NODE_FQN,
) -> str:
    """Set ``<node>.ros__parameters.<group>.<key>`` for each value, creating what is missing.

    Args:
        path: the YAML file (created if missing).
        group: parameter group, e.g. "gyro".
        values: key (without the group) → value.
        note: end-of-line comment on keys that are added.
        comments: key → end-of-line comment to put on that key (added or replaced), e.g. the
            value's confidence interval; keys without one keep their comment.
        node: fully qualified name of the node whose sections are edited.

    Returns:
        The section key(s) edited, comma separated.

    Raises:
        ConfigError: the file does not parse, holds a duplicate key, is not a ROS parameter
            file, or cannot be written; or the result does not read back as intended.
    """
    where = str(path)
    try:
        text = path.read_text() if path.exists() else ""
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read ({exc})") from None
    yaml = _yaml()
    step = _indent_of(text)
    yaml.indent(mapping=step, sequence=step + 2, offset=step)
    data: Any = _load(yaml, text, where) if text.strip() else None
    if data is None:
        from ruamel.yaml.comments import CommentedMap

        data = CommentedMap()
    if not isinstance(data, MutableMapping):
        raise ConfigError(f"{where}: not a ROS parameter file (top level is not a mapping)")
    specific, wildcard = _sections(data, node, where)
    if not specific and wildcard is None:
        from ruamel.yaml.comments import CommentedMap

        data[NEW_SECTION] = CommentedMap({PARAMS_KEY: CommentedMap()})
        specific = [NEW_SECTION]
    before = _plain(data)
    edited: list[str] = []
    for key, value in values.items():
        new = _Float(float(value))
        comment = (comments or {}).get(key)
        sections = [*specific, *([] if wildcard is None else [wildcard])]
        holders = [s for s in sections if _lookup(data[s][PARAMS_KEY], group, key)]
        for section in holders:
            found = _lookup(data[section][PARAMS_KEY], group, key)
            assert found is not None
            mapping, name = found
            mapping[name] = new
            kept = comment or _comment_of(mapping, name)
            if kept:  # re-placed two spaces after the new value
                _set_comment(mapping, name, kept)
        if not holders:
            target = specific[-1] if specific else wildcard
            _add(data[target][PARAMS_KEY], group, key, new, comment or note)
            holders = [target]
        edited += [str(section) for section in holders]
    out = io.StringIO()
    yaml.dump(data, out)
    new_text = out.getvalue()
    _check(new_text, before, group, values, node, where)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(new_text)
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"{where}: cannot write ({exc})") from None
    return ", ".join(dict.fromkeys(edited))


def _check(
    new_text: str,
    before: Any,
    group: str,
    values: Mapping[str, float],
    node: str,
    where: str,
) -> None:
    """Read the new text back: only the written keys changed, and the node sees the values."""
    after = _plain(_load(_yaml(), new_text, where + " (as written)"))
    written = {f"{group}.{k}" for k in values}

    def strip(tree: Any) -> Any:  # the tree without the written keys
        if not isinstance(tree, dict):
            return tree
        out = {}
        for k, v in tree.items():
            if k in written:
                continue
            if k == group and isinstance(v, dict):
                v = {kk: vv for kk, vv in v.items() if f"{group}.{kk}" not in written}
                if not v:
                    continue
            out[k] = strip(v)
        return out

    if not _same(strip(before), strip(after)):
        raise ConfigError(f"{where}: writing would change other keys; file left as it was")
    import tempfile

    from nfs_ros.params.files import check_files
    from nfs_ros.params.specs import NODE_PARAMS

    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / Path(where).name
        probe.write_text(new_text)
        checked = check_files([probe], {node: NODE_PARAMS["orchestrator"]})
    seen = checked.values[node]
    for key, value in values.items():
        got = seen.get(f"{group}.{key}")
        if not isinstance(got, float) or not _same(got, float(value)):
            raise ConfigError(
                f"{where}: {node} would read {group}.{key} = {got!r}, not {value}; "
                "file left as it was"
            )
