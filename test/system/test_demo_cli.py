"""`./nfs demo`: the user's first command, end to end in its own process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.system


def test_the_demo_finds_the_simulated_heading_and_replays(tmp_path: Path) -> None:
    demo = subprocess.run(
        [sys.executable, "-m", "nfs_ros.cli.main", "demo", "--scheme", "two_position",
         "--dwell", "3", "--json", "--bag-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert demo.returncode == 0 and "Traceback" not in demo.stderr, demo.stderr[-2000:]
    summary = json.loads(demo.stdout.strip().splitlines()[-1])
    # the error against the simulated truth is the fix's own: within 5 sigma
    assert abs(summary["error_deg"]) < 5.0 * summary["sigma_deg"], summary
    replay = subprocess.run(
        [sys.executable, "-m", "nfs_ros.cli.main", "replay", "--check", summary["bag"]],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert replay.returncode == 0, replay.stdout[-2000:] + replay.stderr[-2000:]
