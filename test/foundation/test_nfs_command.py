"""`./nfs` fails with one clear line, never a traceback."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_nfs(nfs: Path, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(
        [str(nfs), *args], cwd=cwd, capture_output=True, text=True, timeout=120, env=env
    )


def test_unknown_subcommand_is_one_line() -> None:
    result = run_nfs(ROOT / "nfs", "frobnicate")
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "unknown command 'frobnicate'" in lines[0]
    assert "Traceback" not in result.stderr + result.stdout


def test_unknown_python_subcommand_is_one_line() -> None:
    """The Python dispatcher behind ./nfs says the same for names it does not know."""
    result = subprocess.run(
        [sys.executable, "-m", "nfs_ros.cli.main", "frobnicate"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0
    assert "unknown command 'frobnicate'" in result.stderr


def test_failed_setup_step_is_one_line(tmp_path: Path) -> None:
    """A copy of the set-up whose dependency list cannot be installed stops with one line."""
    (tmp_path / "tools").mkdir()
    shutil.copy(ROOT / "nfs", tmp_path / "nfs")
    shutil.copy(ROOT / "tools" / "setup_env.py", tmp_path / "tools" / "setup_env.py")
    (tmp_path / "tools" / "constraints.txt").write_text("")
    # A local path that does not exist: pip fails at once, with no network involved.
    (tmp_path / "tools" / "requirements.in").write_text("./no-such-package-dir\n")
    (tmp_path / "msg_defs").mkdir()
    result = run_nfs(tmp_path / "nfs", "exec", "true", cwd=tmp_path)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr + result.stdout
    errors = [line for line in result.stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1, result.stderr
    assert "pip install failed" in errors[0]
    assert "log/setup-pip.log" in errors[0]


def test_second_run_does_no_setup_work() -> None:
    """With its inputs unchanged, ./nfs goes straight to the command."""
    result = run_nfs(ROOT / "nfs", "exec", "true")
    assert result.returncode == 0
    assert "nfs setup" not in result.stderr
