"""Helpers of the fault-injection tests (a module name of its own: test/system has a conftest)."""

from __future__ import annotations

from pathlib import Path

import pytest

from nfs_ros.bench.processes import Bringup, Observer, wait_until

#: s any client may take to end after Ctrl-C or its server's death (target 5 s, in the bench;
#: here only "it ends by itself", with room for a loaded machine).
CLIENT_ENDS_WITHIN = 15.0


def start_bringup(workdir: Path, domain: int, observer: Observer, name: str) -> Bringup:
    bringup = Bringup(workdir, domain, name=name)
    bringup.wait_running()
    count = len(observer.statuses)
    if not wait_until(lambda: len(observer.statuses) > count, 30.0):
        bringup.stop()
        pytest.fail("no status from the orchestrator")
    return bringup


def wait_measuring(observer: Observer, since: int, position: int = 1) -> None:
    if not wait_until(lambda: observer.state_seen(["measuring"], since, position), 60.0):
        pytest.fail(f"the fix never reached position {position}")


def wait_idle(observer: Observer) -> None:
    """Until the orchestrator ends its run (done or failed after going home)."""
    if not wait_until(lambda: observer.last_state() in ("done", "failed", "idle"), 60.0):
        pytest.fail(f"the orchestrator stayed {observer.last_state()!r}")
