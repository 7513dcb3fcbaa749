"""Config loading helpers: YAML in, validated values out, every error naming its key path.

A config error is a ``ConfigError`` (a ``ValueError``) whose message starts with the dotted key
path, e.g. ``base.baudrat: unknown option (did you mean 'baudrate'?)``. Loading never opens a port.
"""

from __future__ import annotations

import difflib
import importlib.resources
import inspect
import math
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from adacov import drivers
from adacov.drivers.base import Driver
from adacov.runtime.config_errors import ConfigError, join
from adacov.runtime.driver_ranges import check_driver_options
from adacov.runtime.yaml_strict import load_yaml_file

__all__ = ["ConfigError", "join", "load_yaml"]

T = TypeVar("T")

#: the configs shipped as package data (``adacov.configs``), read through importlib.resources
#: (a regular on-disk install, wheel or editable, so the resource root is a real folder)
CONFIG_DIR = Path(str(importlib.resources.files("adacov.configs")))

#: the kinds of shipped config, by folder
SHIPPED_KINDS = ("scenarios", "robots", "zenoh", "systemd")


def shipped_configs() -> list[tuple[str, str, Path]]:
    """Every shipped config as (kind, name, path): ``("scenarios", "paper", .../paper.yaml)``."""
    found = []
    for kind in SHIPPED_KINDS:
        folder = CONFIG_DIR / kind
        for path in sorted(folder.iterdir()) if folder.is_dir() else []:
            if path.is_file() and not path.name.startswith((".", "_")):
                found.append((kind, path.stem, path))
    return found


def shipped_config(name: str) -> Path:
    """A shipped config by name: ``paper``, ``robots/p3at-1``, ``robot.json5``, ``adacov@.service``.

    Raises ConfigError naming the shipped configs when none or several match."""
    matches = [
        path
        for kind, stem, path in shipped_configs()
        if name in (stem, path.name, f"{kind}/{stem}", f"{kind}/{path.name}")
    ]
    if len(matches) == 1:
        return matches[0]
    names = ", ".join(f"{k}/{p.name}" for k, _, p in shipped_configs())
    if not matches:
        raise ConfigError(name, f"no shipped config of that name (shipped: {names})")
    raise ConfigError(
        name, "ambiguous: name it as KIND/NAME (" + ", ".join(map(str, matches)) + ")"
    )


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping strictly (runtime/yaml_strict.py); any failure is a ConfigError."""
    data = load_yaml_file(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(str(path), "the top level must be a mapping")
    return data


def check_keys(mapping: Mapping[str, Any], allowed: Iterable[str], path: str) -> None:
    """Fail on the first key not in ``allowed``, suggesting the closest allowed one."""
    allowed = list(allowed)
    for key in mapping:
        if key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(join(path, str(key)), f"unknown option{hint}")


def section(
    mapping: Mapping[str, Any], key: str, path: str, *, required: bool = False
) -> dict[str, Any]:
    """A nested mapping (empty when absent and not required)."""
    value = mapping.get(key)
    if value is None:
        if required:
            raise ConfigError(join(path, key), "missing")
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(join(path, key), f"must be a mapping, got {type(value).__name__}")
    return dict(value)


def number(
    mapping: Mapping[str, Any],
    key: str,
    path: str,
    default: float | None = None,
    *,
    lo: float | None = None,
    hi: float | None = None,
    strict_lo: bool = False,
) -> float:
    """A finite real number, optionally bounded; ``lo`` is exclusive when ``strict_lo``."""
    value = mapping.get(key, default)
    return real(value, join(path, key), lo=lo, hi=hi, strict_lo=strict_lo)


def real(
    value: Any,
    where: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    strict_lo: bool = False,
) -> float:
    """``value`` (at key path ``where``) as a finite float in the given bounds."""
    if value is None:
        raise ConfigError(where, "missing")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(where, f"must be a number, got {value!r}")
    if isinstance(value, int) and abs(value) > 1e300:  # float() of a 400-digit int overflows
        raise ConfigError(where, "must be finite, got a number too large for a float")
    out = float(value)
    if not math.isfinite(out):
        raise ConfigError(where, f"must be finite, got {out!r}")
    if lo is not None and (out <= lo if strict_lo else out < lo):
        raise ConfigError(where, f"must be {'>' if strict_lo else '>='} {lo:g}, got {out:g}")
    if hi is not None and out > hi:
        raise ConfigError(where, f"must be <= {hi:g}, got {out:g}")
    return out


def integer(
    mapping: Mapping[str, Any],
    key: str,
    path: str,
    default: int | None = None,
    *,
    lo: int = 0,
    hi: int | None = None,
) -> int:
    """An integer in [``lo``, ``hi``]."""
    value = mapping.get(key, default)
    where = join(path, key)
    if value is None:
        raise ConfigError(where, "missing")
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(where, f"must be an integer, got {value!r}")
    if value < lo:
        raise ConfigError(where, f"must be >= {lo}, got {value}")
    if hi is not None and value > hi:
        raise ConfigError(where, f"must be <= {hi}, got {value}")
    return value


def boolean(mapping: Mapping[str, Any], key: str, path: str, default: bool) -> bool:
    value = mapping.get(key, default)
    if not isinstance(value, bool):
        raise ConfigError(join(path, key), f"must be true or false, got {value!r}")
    return value


def string(
    mapping: Mapping[str, Any],
    key: str,
    path: str,
    default: str | None = None,
    *,
    choices: Iterable[str] | None = None,
) -> str:
    value = mapping.get(key, default)
    where = join(path, key)
    if value is None:
        raise ConfigError(where, "missing")
    if not isinstance(value, str):
        raise ConfigError(where, f"must be a string, got {value!r}")
    if choices is not None:
        options = list(choices)
        if value not in options:
            close = difflib.get_close_matches(value, options, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(where, f"must be one of {', '.join(options)}, got {value!r}{hint}")
    return value


#: no coordinate of a region, mean, pose or box lies farther than this from the origin (metres)
MAX_COORD_M = 1e4
#: no config lists more points than this (a region's vertices, basis means, start poses)
MAX_POINTS = 4096


def points(
    value: Any, path: str, *, min_count: int = 1, max_count: int = MAX_POINTS
) -> list[tuple[float, float]]:
    """A list of [x, y] pairs of numbers, each within +-MAX_COORD_M metres."""
    if not isinstance(value, list | tuple) or not min_count <= len(value) <= max_count:
        raise ConfigError(
            path, f"must be a list of at least {min_count} (at most {max_count}) [x_m, y_m] points"
        )
    out = []
    for i, item in enumerate(value):
        if (
            not isinstance(item, list | tuple)
            or len(item) != 2
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in item)
            or not all(abs(c) <= MAX_COORD_M for c in item)  # NaN fails, a huge int too
        ):
            raise ConfigError(
                join(path, i), f"must be [x_m, y_m] within +-{MAX_COORD_M:g} m, got {item!r}"
            )
        out.append((float(item[0]), float(item[1])))
    return out


def driver_options(cls: type) -> dict[str, inspect.Parameter]:
    """The keyword-only constructor arguments of a driver class: its configuration."""
    params = inspect.signature(cls).parameters
    return {n: p for n, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY}


def driver_spec(kind: str, spec: Any, path: str) -> tuple[type[Driver], dict[str, Any]]:
    """Validate ``{driver: NAME, ...kwargs}`` against the chosen class; no driver is built.

    Raises ConfigError naming the key for an unknown driver, an unknown option or a missing
    required option. Values injected by the runtime (e.g. ``clock``) are not config options.
    """
    if not isinstance(spec, Mapping):
        raise ConfigError(path, "must be a mapping with a 'driver' key")
    name = string(spec, "driver", path, choices=drivers.available(kind))
    try:
        cls = drivers.resolve(kind, name)
    except (drivers.DriverUnavailable, TypeError) as exc:
        raise ConfigError(join(path, "driver"), str(exc)) from exc
    options = driver_options(cls)
    injected = set(getattr(cls, "INJECTED", ()))
    kwargs = {k: v for k, v in spec.items() if k != "driver"}
    check_keys(kwargs, [n for n in options if n not in injected], path)
    for n, p in options.items():
        if p.default is inspect.Parameter.empty and n not in kwargs and n not in injected:
            raise ConfigError(join(path, n), f"missing (required by driver {name!r})")
    check_driver_options(name, cls, kwargs, path)
    return cls, kwargs


def parse_or_exit(fn: Callable[[], T]) -> T:
    """Run a config-loading function; on ConfigError print it and exit 2."""
    import sys

    try:
        return fn()
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        raise SystemExit(2) from exc
