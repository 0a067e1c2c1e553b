"""Both package.xml files parse with catkin_pkg and depend only on keys that exist for Jazzy.

`jazzy_keys.txt` lists the keys, each with where ros/rosdistro defines it; every import of the
package must be covered by a depend, so a new third-party import without one fails here.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parents[2]
MANIFESTS = (ROOT / "package.xml", ROOT / "msg_defs" / "package.xml")

# import name -> the key that provides it (where the two differ or it is a system key)
IMPORT_KEYS = {
    "numpy": "python3-numpy",
    "serial": "python3-serial",
    "yaml": "python3-yaml",
    "ruamel": "python3-ruamel.yaml",
    "matplotlib": "python3-matplotlib",
    "scipy": "python3-scipy",
    "rosbags": "python3-rosbags-pip",
    # no key installs mcap alone; mcap-ros2-support's pip key brings mcap as its dependency
    "mcap": "mcap-ros2-support",
}
# imported only by `./nfs bench` (a development tool, not installed behaviour) or as a fallback
# that rosbags' own dependencies provide
OPTIONAL_IMPORTS = {"allantools", "psutil", "backports", "compression", "lz4"}


def known_keys() -> dict[str, str]:
    keys: dict[str, str] = {}
    for line in (Path(__file__).parent / "jazzy_keys.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            key, kind, source = (part.strip() for part in line.split("|"))
            assert kind in ("ros", "rosdep"), line
            keys[key] = source
    return keys


def depends(path: Path) -> set[str]:
    package = parse_package(str(path))
    groups = (
        package.build_depends,
        package.buildtool_depends,
        package.build_export_depends,
        package.buildtool_export_depends,
        package.exec_depends,
        package.test_depends,
        package.doc_depends,
    )
    return {dep.name for group in groups for dep in group}


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: p.parent.name)
def test_every_depend_is_a_jazzy_key(path: Path) -> None:
    keys = known_keys()
    own = {parse_package(str(p)).name for p in MANIFESTS}
    unknown = sorted(depends(path) - set(keys) - own)
    assert not unknown, f"{path.relative_to(ROOT)}: not Jazzy keys: {unknown}"


def test_manifests_name_license_and_a_real_maintainer() -> None:
    license_text = (ROOT / "LICENSE").read_text()
    for path in MANIFESTS:
        package = parse_package(str(path))
        package.validate()
        assert package.licenses == ["Apache-2.0"]
        assert "Apache License" in license_text and "Version 2.0" in license_text
        for person in package.maintainers:
            assert person.email and not person.email.endswith("example.com"), person.email
    names = [parse_package(str(p)).name for p in MANIFESTS]
    assert names == ["nfs_ros", "nfs_interfaces"]


def imported_modules() -> set[str]:
    found: set[str] = set()
    for path in [*(ROOT / "nfs_ros").rglob("*.py"), *(ROOT / "launch").glob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"nfs_ros"}


def test_every_import_has_a_depend() -> None:
    root_depends = depends(ROOT / "package.xml")
    missing = sorted(
        (name, IMPORT_KEYS.get(name, name))
        for name in imported_modules() - OPTIONAL_IMPORTS
        if IMPORT_KEYS.get(name, name) not in root_depends
    )
    assert not missing, f"imports without a depend in package.xml (import, key): {missing}"


def test_the_documented_workspace_layout_shows_both_packages_to_rosdep(tmp_path: Path) -> None:
    """rosdep (catkin_pkg's crawl) and colcon stop descending at the first package.xml, so the
    nested msg_defs/ is invisible in a plain clone; the README's one symlink makes it visible."""
    from catkin_pkg.packages import find_packages

    src = tmp_path / "src"
    src.mkdir()
    (src / "nfs_ros").symlink_to(ROOT)
    assert set(find_packages(str(src))) == {"nfs_ros"}  # the problem
    readme = (ROOT / "README.md").read_text()
    command = "ln -s nfs_ros/msg_defs src/nfs_interfaces"
    assert command in readme
    (src / "nfs_interfaces").symlink_to(Path("nfs_ros") / "msg_defs")  # what `command` does
    assert set(find_packages(str(src))) == {"nfs_ros", "nfs_interfaces"}
