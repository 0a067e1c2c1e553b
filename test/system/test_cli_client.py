"""`./nfs find-north` from another process against a running system."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from system_harness import Harness, angle_error_deg

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parents[2]


def run_find_north(harness: Harness, *args: str) -> subprocess.CompletedProcess[str]:
    domain = harness.client.context.get_domain_id()
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "nfs_ros.cli.main",
            "find-north",
            "--domain-id",
            str(domain),
            *args,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        env=dict(os.environ),
    )


def test_find_north_json_from_another_process(harness: Harness) -> None:
    result = run_find_north(harness, "--scheme", "four_position", "--dwell", "2", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    keys = {"azimuth_deg", "sigma_deg", "yaw_enu_deg", "scheme", "ambiguous", "latitude_deg"}
    assert keys <= set(summary)
    assert summary["scheme"] == "four_position"
    assert summary["azimuth_alternative_deg"] is None
    error = angle_error_deg(summary["azimuth_deg"], harness.truth_deg)
    assert abs(error) < 4 * summary["sigma_deg"]
    assert math.isclose(
        sum(v**2 for v in summary["budget_deg"].values()), summary["sigma_deg"] ** 2, rel_tol=1e-6
    )


def test_find_north_refusal_is_one_line(harness: Harness) -> None:
    result = run_find_north(harness, "--scheme", "nonsense")
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "unknown scheme" in lines[0]
    assert "Traceback" not in result.stderr
