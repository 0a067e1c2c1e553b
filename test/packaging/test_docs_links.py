"""The repository is self-contained: every relative link of README.md and docs/ resolves to a
file (and heading) inside it, and nothing the product ships points at the team's ../shared/."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUTSIDE = r"\.\./shared|shared/(design|notes|seed)"
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
SHIPPED = (
    "README.md",
    "CHANGELOG.rst",
    "docs",
    "nfs_ros",
    "config",
    "launch",
    "msg_defs",
    "package.xml",
    "setup.py",
    "nfs",
)


def documents() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    return {slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", text, flags=re.M)}


def test_every_relative_link_resolves_inside_the_repository() -> None:
    broken = []
    for doc in documents():
        text = re.sub(r"```.*?```", "", doc.read_text(), flags=re.S)
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target):
                continue  # http(s), mailto: not ours to check offline
            file_part, _, anchor = target.partition("#")
            resolved = (doc.parent / file_part).resolve() if file_part else doc
            inside = resolved == ROOT or ROOT in resolved.parents
            if not inside or not resolved.exists():
                broken.append(f"{doc.relative_to(ROOT)}: {target}")
            elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
                broken.append(f"{doc.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken, "\n".join(broken)


def test_nothing_shipped_points_outside_the_repository() -> None:
    result = subprocess.run(
        [
            "git",
            "grep",
            "--untracked",
            "-n",
            "-E",
            r"\.\./shared|shared/(design|notes|seed)",
            "--",
            *SHIPPED,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 1, result.stdout  # git grep: 1 = no match


def test_the_contract_and_theory_ship_with_their_key_definitions() -> None:
    contract = (ROOT / "docs" / "contract.md").read_text()
    theory = (ROOT / "docs" / "theory.md").read_text()
    for phrase in (
        "horizontal projection",
        "ZYX",
        "yaw_enu = π/2 − azimuth",
        "7.2921150e-5",
        "counter-clockwise",
        "α = −pitch",
    ):
        assert phrase in contract, phrase
    for phrase in ("ref = N/(Ω_h·√T)", "√2·ref", "−tan φ·dφ / tan γ", "T* = 2√3·N/K_r"):
        assert phrase in theory, phrase
