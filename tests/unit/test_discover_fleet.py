"""The operator tools find the fleet without --fleet: the one fleet whose daemons hold liveliness
tokens on the bus (an in-process LocalHub with zenoh's semantics, an injected clock)."""

from __future__ import annotations

import argparse

import pytest

from adacov.runtime.config import ConfigError
from adacov.runtime.local_bus import LocalBus, LocalHub
from adacov.runtime.messages import alive_key
from adacov.tools.ops import bus as ops_bus


class StepClock:
    """Advances by ``step`` at every reading: the discovery loop ends without real waiting."""

    def __init__(self, step: float = 0.05) -> None:
        self.t, self.step = 0.0, step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


@pytest.fixture(autouse=True)
def no_sleep(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ops_bus.time, "sleep", lambda s: None)


def discover(tokens: list[tuple[str, str]], default: str = "lab") -> tuple[str, list[str]]:
    hub = LocalHub()
    with LocalBus(hub) as tool, LocalBus(hub) as robots:
        for fleet, robot in tokens:
            robots.declare_token(alive_key(fleet, robot))
        return ops_bus.discover_fleet(tool, default, clock=StepClock())


def test_the_one_fleet_on_the_bus_is_chosen() -> None:
    assert discover([("demo", "loop-1"), ("demo", "loop-2")]) == ("demo", ["demo"])


def test_no_fleet_on_the_bus_keeps_the_default() -> None:
    assert discover([]) == ("lab", [])


def test_several_fleets_are_a_config_error_naming_them() -> None:
    with pytest.raises(ConfigError, match=r"--fleet: several fleets on the bus \(a, demo\)"):
        discover([("demo", "loop-1"), ("a", "r1")])


def test_a_fleet_named_on_the_command_line_or_in_the_config_is_not_discovered(tmp_path) -> None:
    def cfg(*argv: str) -> ops_bus.OpsConfig:
        parser = argparse.ArgumentParser()
        ops_bus.add_bus_arguments(parser)
        return ops_bus.load_ops_config(parser.parse_args(list(argv)))

    (tmp_path / "f.yaml").write_text("fleet: lab2\n")
    assert cfg("--fleet", "x").fleet_given and cfg("--config", str(tmp_path / "f.yaml")).fleet_given
    assert not cfg().fleet_given and cfg().fleet == "lab"
