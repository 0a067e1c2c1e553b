"""`./nfs find-north` always ends: Ctrl-C, a frozen, killed or terminated server.

Every case ends in one line on stderr and a non-zero exit, without waiting for the fix; the
system serves the next request afterwards.
"""

from __future__ import annotations

import signal

import pytest
from faults_support import CLIENT_ENDS_WITHIN, wait_idle, wait_measuring

from nfs_ros.bench.processes import Bringup, Finished, Observer, Process, wait_until
from nfs_ros.cli.find_north import TIMEOUT_MARGIN, default_timeout

pytestmark = pytest.mark.system


def test_default_timeout_follows_the_plan() -> None:
    short = default_timeout({"dwell_time": 2.0, "rotate_timeout": 5.0}, "four_position", 0.0)
    long = default_timeout({"rotate_timeout": 5.0}, "four_position", 600.0)
    # 4 dwells + 4 settles (2 s default) + 5 moves at the rotate timeout, then the margin
    assert short == pytest.approx(4 * 2.0 + 4 * 2.0 + 5 * 5.0 + TIMEOUT_MARGIN)
    assert long - short == pytest.approx(4 * 598.0)
    capped = default_timeout({"max_fix_time": 100.0, "rotate_timeout": 5.0}, "", 600.0)
    assert capped == pytest.approx(100.0 + 5.0 + TIMEOUT_MARGIN)
    # a fix on demand: its budget (the request's max_time, else the parameters'), then home
    asked = default_timeout({"rotate_timeout": 5.0}, "", 0.0, 0.3, 120.0)
    assert asked == pytest.approx(120.0 + 5.0 + TIMEOUT_MARGIN)
    param = default_timeout({"rotate_timeout": 5.0, "target_sigma_deg": 0.3}, "", 0.0)
    assert param == pytest.approx(3600.0 + 5.0 + TIMEOUT_MARGIN)


def ended(process: Process) -> Finished:
    finished = process.wait(CLIENT_ENDS_WITHIN)
    if finished is None:
        process.end(1.0)
        pytest.fail("the client did not end by itself")
    return finished


def test_ctrl_c_cancels_the_action(bringup: Bringup, observer: Observer) -> None:
    client = bringup.client("--action", "--dwell", "3", name="action_ctrl_c")
    wait_measuring(observer, len(observer.statuses))
    client.signal(signal.SIGINT)
    finished = ended(client)
    assert finished.returncode == 130, finished.stderr
    assert finished.one_clear_line and "cancelled" in finished.stderr
    assert "returns it home" in finished.stderr
    wait_idle(observer)
    assert "cancelled" in observer.statuses[-1].last_failure


def test_ctrl_c_abandons_the_service_call(bringup: Bringup, observer: Observer) -> None:
    since = len(observer.statuses)
    client = bringup.client("--dwell", "1", name="service_ctrl_c")
    wait_measuring(observer, since)
    client.signal(signal.SIGINT)
    finished = ended(client)
    assert finished.returncode == 130 and finished.one_clear_line, finished.stderr
    assert "abandoned" in finished.stderr and "/nfs/heading" in finished.stderr
    # the orchestrator finishes the fix it started
    assert wait_until(lambda: observer.state_seen(["done"], since), 60.0)


def test_frozen_server_is_reported(bringup: Bringup, observer: Observer) -> None:
    wait_idle(observer)
    client = bringup.client("--dwell", "1", name="frozen")
    wait_measuring(observer, len(observer.statuses))
    bringup.process.signal(signal.SIGSTOP)
    try:
        finished = ended(client)
    finally:
        bringup.process.signal(signal.SIGCONT)
    assert finished.returncode == 1 and finished.one_clear_line, finished.stderr
    assert "stopped answering" in finished.stderr
    wait_idle(observer)  # the frozen fix ends; the next test's fix shows the system serves


def test_killed_server_is_reported(bringup: Bringup, observer: Observer) -> None:
    """SIGKILL (last in this module: it ends the shared system): no goodbye on the graph, the
    status falls silent or the node leaves. (SIGTERM, where the endpoints leave: the bench.)"""
    wait_idle(observer)
    client = bringup.client("--action", "--dwell", "2", name="killed")
    wait_measuring(observer, len(observer.statuses))
    bringup.process.signal(signal.SIGKILL)
    finished = ended(client)
    assert finished.returncode == 1 and finished.one_clear_line, finished.stderr
    assert "the orchestrator" in finished.stderr
