"""Physical ranges of the driver options (``base:``, ``light:``), checked before a driver is built.

Options are named with their units, so one table by option name serves every driver; a driver
may narrow an option (``(driver, option)`` rows). A new numeric option without a row fails
tests/unit/test_config_limits.py: every number a config can set has a range.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from adacov.runtime.config_errors import ConfigError, join

#: host baud rates the P3-AT's HOSTBAUD command can select (docs/arcos.md: codes 0-4)
ARCOS_BAUDRATES = (9600, 19200, 38400, 57600, 115200)


@dataclass(frozen=True)
class Range:
    """A number in [lo, hi] (lo exclusive when ``strict_lo``); ``integer`` forbids fractions."""

    lo: float
    hi: float
    strict_lo: bool = False
    integer: bool = False

    def check(self, value: Any, where: str) -> None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            kind = "an integer" if self.integer else "a number"
            raise ConfigError(where, f"must be {kind}, got {value!r}")
        if self.integer and not isinstance(value, int):
            raise ConfigError(where, f"must be an integer, got {value!r}")
        below = value <= self.lo if self.strict_lo else value < self.lo
        if below or not value <= self.hi:  # NaN fails both
            left = "(" if self.strict_lo else "["
            raise ConfigError(where, f"must be in {left}{self.lo:g}, {self.hi:g}], got {value!r}")


@dataclass(frozen=True)
class Choice:
    values: tuple[Any, ...]
    why: str

    def check(self, value: Any, where: str) -> None:
        if isinstance(value, bool) or value not in self.values:
            shown = ", ".join(map(str, self.values))
            raise ConfigError(where, f"must be one of {shown} ({self.why}), got {value!r}")


@dataclass(frozen=True)
class Text:
    """A non-empty string (a port URL, a model name) of at most ``max_len`` characters."""

    max_len: int = 256

    def check(self, value: Any, where: str) -> None:
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(where, f"must be a non-empty string, got {value!r}")
        if len(value) > self.max_len or "\n" in value or "\0" in value:
            raise ConfigError(where, f"must be one line of at most {self.max_len} characters")


@dataclass(frozen=True)
class Pose:
    """[x_m, y_m, heading_rad] within +-10 km and two turns."""

    def check(self, value: Any, where: str) -> None:
        if not isinstance(value, list | tuple) or len(value) != 3:
            raise ConfigError(where, f"must be [x_m, y_m, heading_rad], got {value!r}")
        for i, (item, limit) in enumerate(zip(value, (1e4, 1e4, 12.57), strict=True)):
            Range(-limit, limit).check(item, join(where, i))


SECONDS = Range(0.0, 600.0, strict_lo=True)
AGE_S = Range(0.0, 60.0, strict_lo=True)
SEED = Range(0, 2**32 - 1, integer=True)
RULES: dict[str, Any] = {
    "port": Text(),
    "start_pose": Pose(),
    "model": Text(32),
    "baudrate": Range(300, 4_000_000, integer=True),
    "stale_after_s": AGE_S,
    "connect_timeout_s": SECONDS,
    "command_timeout_s": AGE_S,
    "link_lost_after_s": AGE_S,
    "reconnect_backoff_max_s": AGE_S,
    "attach_timeout_s": SECONDS,
    "v_max_m_s": Range(0.0, 10.0, strict_lo=True),  # coverage.limits has the same ceiling
    "omega_max_rad_s": Range(0.0, 50.0, strict_lo=True),
    "accel_m_s2": Range(0.0, 1000.0, strict_lo=True),
    "decel_m_s2": Range(0.0, 1000.0, strict_lo=True),
    "alpha_rad_s2": Range(0.0, 1e4, strict_lo=True),
    "noise_v_m_s": Range(0.0, 10.0),  # m/s of velocity noise
    "noise_omega_rad_s": Range(0.0, 50.0),  # rad/s
    "drift_rad_m": Range(-10.0, 10.0),
    "battery_v": Range(0.0, 100.0),
    "noise_std": Range(0.0, 1e6),  # density units
    "noise_std_rel": Range(0.0, 10.0),  # fraction of the reading
    "noise_std_lux": Range(0.0, 1e6),
    "odom_origin": Pose(),
    "lux_per_unit": Range(0.0, 1e6, strict_lo=True),
    "seed": SEED,
    "serial_number": Range(-1, 2**31 - 1, integer=True),  # -1: any device
    "channel": Range(0, 255, integer=True),
    "hub_port": Range(-1, 15, integer=True),  # -1: not on a VINT hub port
}
#: narrower rows for one driver
DRIVER_RULES: dict[tuple[str, str], Any] = {
    ("arcos", "baudrate"): Choice(ARCOS_BAUDRATES, "the P3-AT's HOSTBAUD rates, docs/arcos.md"),
}


def rule_for(driver: str, option: str) -> Any:
    """The rule of ``option`` of ``driver`` or None (booleans and poses need none here)."""
    return DRIVER_RULES.get((driver, option), RULES.get(option))


def check_driver_options(driver: str, cls: type, kwargs: Mapping[str, Any], path: str) -> None:
    """Types from the constructor's defaults (a bool option takes true/false), ranges from RULES."""
    params = inspect.signature(cls).parameters
    for name, value in kwargs.items():
        where = join(path, name)
        rule = rule_for(driver, name)
        if rule is not None:
            rule.check(value, where)
            continue
        default = params[name].default if name in params else inspect.Parameter.empty
        if isinstance(default, bool) and not isinstance(value, bool):
            raise ConfigError(where, f"must be true or false, got {value!r}")
