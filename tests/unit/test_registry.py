"""The driver registry, `adacov.drivers` entry points and config validation of driver specs."""

from __future__ import annotations

import inspect
import sys
import textwrap
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from adacov import drivers
from adacov.drivers.base import Driver, DriverUnavailable
from adacov.runtime.config import ConfigError, driver_spec

ARCOS = {"driver": "arcos", "port": "/dev/ttyUSB0"}


def test_builtin_names_resolve_to_their_classes() -> None:
    from adacov.drivers.arcos.client import ArcosBase
    from adacov.drivers.phidgets import PhidgetsLight

    assert drivers.resolve("base", "arcos") is ArcosBase
    assert drivers.resolve("light", "phidgets") is PhidgetsLight
    assert {"arcos", "loopback"} <= set(drivers.available("base"))
    assert {"phidgets", "loopback"} <= set(drivers.available("light"))


def test_unknown_name_lists_the_known_ones() -> None:
    with pytest.raises(KeyError, match="arcos"):
        drivers.resolve("base", "nosuch")


@pytest.mark.parametrize(
    ("kind", "name"), [(k, n) for k in drivers.BACKENDS for n in drivers.BACKENDS[k]]
)
def test_builtin_drivers_follow_the_constructor_contract(kind: str, name: str) -> None:
    """Keyword-only settings (they are the config) and INJECTED naming real arguments."""
    try:
        cls = drivers.resolve(kind, name)
    except DriverUnavailable as exc:
        pytest.skip(f"{name} not importable here: {exc}")
    params = list(inspect.signature(cls).parameters.values())
    assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params), params
    assert set(getattr(cls, "INJECTED", ())) <= {p.name for p in params}


def test_constructors_do_no_io() -> None:
    from adacov.drivers.arcos.client import ArcosBase
    from adacov.drivers.phidgets import PhidgetsLight

    made: list[str] = []
    base = ArcosBase(port="socket://127.0.0.1:9")  # nothing listens there: no connect tried
    light = PhidgetsLight(model="1127", channel_factory=lambda c: made.append(c))
    assert not base.is_open and not light.is_open and made == []


# -- runtime.config.driver_spec ------------------------------------------------------------------


def spec_error(kind: str, spec: object, path: str = "base") -> str:
    with pytest.raises(ConfigError) as info:
        driver_spec(kind, spec, path)
    return str(info.value)


def test_typo_in_an_option_suggests_the_right_one() -> None:
    message = spec_error("base", {**ARCOS, "baudrat": 9600})
    assert message == "base.baudrat: unknown option (did you mean 'baudrate'?)"


def test_missing_required_option_names_the_key() -> None:
    assert (
        spec_error("base", {"driver": "arcos"}) == "base.port: missing (required by driver 'arcos')"
    )
    message = spec_error("light", {"driver": "phidgets"}, "light")
    assert message == "light.model: missing (required by driver 'phidgets')"


def test_unknown_driver_and_bad_shapes() -> None:
    assert "base.driver: must be one of" in spec_error("base", {"driver": "arcoss"})
    assert "(did you mean 'arcos'?)" in spec_error("base", {"driver": "arcoss"})
    assert spec_error("base", ["arcos"]).startswith("base: must be a mapping")
    assert spec_error("base", {"port": "x"}) == "base.driver: missing"


def test_injected_arguments_are_not_config_options() -> None:
    assert spec_error("base", {**ARCOS, "clock": 1}).startswith("base.clock: unknown option")
    message = spec_error(
        "light", {"driver": "phidgets", "model": "1127", "channel_factory": 1}, "light"
    )
    assert message.startswith("light.channel_factory: unknown option")


def test_a_valid_spec_returns_class_and_kwargs() -> None:
    cls, kwargs = driver_spec(
        "light", {"driver": "phidgets", "model": "lux1000", "hub_port": 3}, "light"
    )
    assert cls is drivers.resolve("light", "phidgets")
    assert kwargs == {"model": "lux1000", "hub_port": 3}
    sensor = cls(**kwargs)
    assert not sensor.is_open


def test_a_missing_extra_names_the_pip_command(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(
        sys.modules, "adacov.drivers.phidgets", None
    )  # as if the module cannot import
    with pytest.raises(DriverUnavailable, match=r"pip install 'adacov\[phidgets\]'"):
        drivers.resolve("light", "phidgets")
    message = spec_error("light", {"driver": "phidgets", "model": "1127"}, "light")
    assert message.startswith("light.driver: ") and "adacov[phidgets]" in message


# -- entry points (out-of-tree drivers) -------------------------------------------------------


@pytest.fixture
def plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An out-of-tree package with one good driver, one non-driver and one broken module."""
    (tmp_path / "acme_drivers.py").write_text(
        textwrap.dedent(
            """
            from adacov.drivers.base import BaseDriver, Odometry

            class AcmeBase(BaseDriver):
                INJECTED = ("clock",)

                def __init__(self, *, port: str, top_m_s: float = 1.0, clock=None) -> None:
                    self.port, self.top_m_s = port, top_m_s

                def open(self): self._is_open = True
                def close(self): self._is_open = False
                def drive(self, v_m_s, omega_rad_s): self.command = (v_m_s, omega_rad_s)
                def stop(self): self.command = (0.0, 0.0)
                def read(self): return Odometry(0.0, 0.0, 0.0, 0.0)

            class NotADriver:
                kind = "none of a driver's methods"
            """
        )
    )
    (tmp_path / "acme_broken.py").write_text("import acme_vendor_sdk_that_is_not_installed\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    group = drivers.ENTRY_POINT_GROUP
    eps = [
        EntryPoint(name="acme", value="acme_drivers:AcmeBase", group=group),
        EntryPoint(name="acme-wrong", value="acme_drivers:NotADriver", group=group),
        EntryPoint(name="acme-broken", value="acme_broken:Thing", group=group),
    ]
    monkeypatch.setattr(
        drivers, "entry_points", lambda group: eps if group == drivers.ENTRY_POINT_GROUP else []
    )


@pytest.mark.usefixtures("plugin")
def test_entry_point_drivers_resolve_and_validate() -> None:
    assert "acme" in drivers.available("base")
    cls = drivers.resolve("base", "acme")
    assert issubclass(cls, Driver) and cls.__name__ == "AcmeBase"
    got_cls, kwargs = driver_spec("base", {"driver": "acme", "port": "p", "top_m_s": 2.0}, "base")
    assert got_cls is cls and kwargs == {"port": "p", "top_m_s": 2.0}
    message = spec_error("base", {"driver": "acme", "port": "p", "top_ms": 2.0})
    assert message == "base.top_ms: unknown option (did you mean 'top_m_s'?)"


@pytest.mark.usefixtures("plugin")
def test_broken_entry_points_fail_clearly() -> None:
    with pytest.raises(TypeError, match="not a BaseDriver"):
        drivers.resolve("base", "acme-wrong")
    # a base driver offered where a light sensor is asked for is refused, not half-used
    with pytest.raises(TypeError, match="not a LightSensor"):
        drivers.resolve("light", "acme")
    assert "light.driver: " in spec_error("light", {"driver": "acme", "port": "p"}, "light")
    with pytest.raises(DriverUnavailable, match="acme_vendor_sdk"):
        drivers.resolve("base", "acme-broken")
    assert "base.driver: " in spec_error("base", {"driver": "acme-broken"})
