"""Hardware and mock drivers, chosen by name from config (python-can style registry).

A config names a driver as ``{driver: NAME, ...kwargs}``. Built-in names map to ``"module:Class"``
strings imported only when chosen; out-of-tree drivers register in the ``adacov.drivers``
entry-point group.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points

from adacov.drivers.base import (
    BaseDriver,
    Driver,
    DriverError,
    DriverLinkLost,
    DriverTimeout,
    DriverUnavailable,
    LightReading,
    LightSensor,
    Odometry,
)

#: kind -> name -> "module:Class"
BACKENDS: dict[str, dict[str, str]] = {
    "base": {
        "loopback": "adacov.drivers.loopback:LoopbackBase",
        "arcos": "adacov.drivers.arcos.client:ArcosBase",
    },
    "light": {
        "loopback": "adacov.drivers.loopback:LoopbackLight",
        "field": "adacov.drivers.field:FieldLight",
        "phidgets": "adacov.drivers.phidgets:PhidgetsLight",
    },
}

#: what to install when a driver's module cannot be imported
EXTRAS: dict[str, str] = {"phidgets": "pip install 'adacov[phidgets]'"}

ENTRY_POINT_GROUP = "adacov.drivers"

#: the interface a driver of each kind must implement
KINDS: dict[str, type] = {"base": BaseDriver, "light": LightSensor}


def available(kind: str) -> list[str]:
    """Names of the drivers of one kind: built-in plus entry points."""
    names = set(BACKENDS.get(kind, {}))
    names.update(ep.name for ep in entry_points(group=ENTRY_POINT_GROUP))
    return sorted(names)


def resolve(kind: str, name: str) -> type[Driver]:
    """The driver class registered as ``name`` for ``kind`` ("base" or "light")."""
    target = BACKENDS.get(kind, {}).get(name)
    if target is None:
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            if ep.name == name:
                target = ep.value
                break
    if target is None:
        raise KeyError(f"unknown {kind} driver {name!r} (known: {', '.join(available(kind))})")
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        hint = EXTRAS.get(name)
        extra = f"; install it with {hint}" if hint else ""
        raise DriverUnavailable(f"{kind} driver {name!r} cannot be imported: {exc}{extra}") from exc
    cls = getattr(module, class_name)
    expected = KINDS.get(kind, Driver)
    if not isinstance(cls, type) or not issubclass(cls, Driver) or not issubclass(cls, expected):
        raise TypeError(f"{target} is not a {expected.__name__} (asked for a {kind} driver)")
    return cls


__all__ = [
    "BACKENDS",
    "BaseDriver",
    "Driver",
    "DriverError",
    "DriverLinkLost",
    "DriverTimeout",
    "DriverUnavailable",
    "LightReading",
    "LightSensor",
    "Odometry",
    "available",
    "resolve",
]
