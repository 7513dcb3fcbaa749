"""Fixtures shared by the process-level tests: free ports, loopback fleet files, child processes,
an observer session. Everything runs on 127.0.0.1 with explicit endpoints, multicast off."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from adacov.tools.demo.fleet import LAB_M, Processes, free_ports, observer_bus, seeded_fleet
from adacov.tools.ops.observer import Observer

FleetFactory = Callable[..., tuple[Path, list[str]]]


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    p = Processes(tmp_path / "logs")
    yield p
    p.stop_all(timeout_s=5.0)


@pytest.fixture
def seed_port() -> int:
    return free_ports(1)[0]


@pytest.fixture
def observer(seed_port: int) -> Iterator[Observer]:
    with Observer(observer_bus(seed_port), "itest", LAB_M) as obs:
        yield obs


@pytest.fixture
def fleet_file(tmp_path: Path, seed_port: int) -> FleetFactory:
    """``fleet_file(n, **fleet_config options)``: robots that connect to the observer's session."""

    def make(n: int, **kwargs: Any) -> tuple[Path, list[str]]:
        return seeded_fleet(tmp_path, seed_port, n, **kwargs)

    return make


@pytest.fixture
def netlab() -> Iterator[Any]:
    """Namespaces ``a``, ``b``, ``tools`` (10.99.0.1-3) joined by the impairing relay; deleted
    afterwards. Skipped where namespaces cannot be made (not root, no ``ip``, no TAP)."""
    import os

    from adacov.tools.netlab.lab import NetLab, unavailable

    why = unavailable()
    if why is not None:
        pytest.skip(f"netlab: {why}")
    with NetLab(f"nlt{os.getpid() % 100000}", ["a", "b", "tools"], seed=5) as lab:
        yield lab
