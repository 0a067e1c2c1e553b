"""Fault-injection fixtures: a simulated bringup in its own process, on a private domain."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from faults_support import start_bringup

from nfs_ros.bench.processes import Bringup, Observer


@pytest.fixture(scope="module")
def module_domain() -> Iterator[int]:
    import domain_coordinator

    with domain_coordinator.domain_id() as domain_id:
        yield int(domain_id)


@pytest.fixture(scope="module")
def observer(module_domain: int) -> Iterator[Observer]:
    obs = Observer(module_domain)
    try:
        yield obs
    finally:
        obs.close()


@pytest.fixture(scope="module")
def bringup(
    tmp_path_factory: pytest.TempPathFactory, module_domain: int, observer: Observer
) -> Iterator[Bringup]:
    """One system shared by a module's tests (each leaves it idle, turntable home)."""
    system = start_bringup(tmp_path_factory.mktemp("bringup"), module_domain, observer, "shared")
    try:
        yield system
    finally:
        system.stop()
