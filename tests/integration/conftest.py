"""Fixtures shared by the process-level tests: free ports, loopback fleet files, child processes,
an observer session. Everything runs on 127.0.0.1 with explicit endpoints, multicast off."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from runtime.zenoh_bus import BusSettings, ZenohBus
from tools.demo_fleet import Processes, endpoint, fleet_config, free_ports, write_config
from tools.demo_watch import Observer

pytestmark = pytest.mark.integration

#: the lab basis is 8 x 8
M = 64


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    p = Processes(tmp_path / "logs")
    yield p
    p.stop_all(timeout_s=5.0)


def observer_bus(port: int) -> ZenohBus:
    """A peer session listening on ``port``: the seed every daemon of a test connects to."""
    return ZenohBus(BusSettings(mode="peer", listen=(endpoint(port),), lease_ms=3000))


@pytest.fixture
def seed_port() -> int:
    return free_ports(1)[0]


@pytest.fixture
def observer(seed_port: int, request: pytest.FixtureRequest) -> Iterator[Observer]:
    fleet = getattr(request, "param", "itest")
    with Observer(observer_bus(seed_port), fleet, M) as obs:
        yield obs


FleetFactory = Callable[..., tuple[Path, list[str]]]


@pytest.fixture
def fleet_file(tmp_path: Path, seed_port: int) -> FleetFactory:
    """``fleet_file(n, **daemon options)``: a fleet file whose robots connect to the observer."""

    def make(n: int, **kwargs: Any) -> tuple[Path, list[str]]:
        return write_fleet(tmp_path, seed_port, n, **kwargs)

    return make


def write_fleet(
    tmp_path: Path,
    seed_port: int,
    n: int,
    *,
    fleet: str = "itest",
    switch_at_s: float | None = 30.0,
    **daemon: Any,
) -> tuple[Path, list[str]]:
    """A loopback fleet file of ``n`` robots that all connect to the observer's session."""
    ports = free_ports(n)
    cfg = fleet_config(
        n=n,
        ports=ports,
        seeds=[endpoint(seed_port)],
        fleet=fleet,
        switch_at_s=switch_at_s,
        daemon=daemon,
    )
    path = write_config(tmp_path / f"{fleet}.yaml", cfg)
    return path, list(cfg["robots"])
