"""A robot's drivers built from its validated config, with what the runtime injects into them.

The daemon builds them this way, and so does config validation (``adacov daemon --check``):
constructors do no I/O, so the real pairing (e.g. a simulated light over an ARCOS base) is tried
before any port is opened, and a pairing that cannot run is a config error naming its key.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from adacov.drivers.base import BaseDriver, LightSensor
from adacov.runtime.config import ConfigError
from adacov.runtime.safety import SafetyLayer

if TYPE_CHECKING:
    from adacov.runtime.daemon_config import DaemonConfig

Clock = Callable[[], float]


def field_of(cfg: DaemonConfig, epoch: float) -> Callable[[float, float, float], float] | None:
    """The config's true density as ``field(x, y, t)``, time zero at ``epoch``; None without one."""
    if cfg.truth is None:
        return None
    from adacov.runtime.truth import TrueDensity

    truth = TrueDensity.from_config(cfg.truth, cfg.params.basis, "truth")
    return lambda x, y, t: truth.phi(x, y, t - epoch)


def _injected(cls: type, available: dict[str, Any]) -> dict[str, Any]:
    return {n: available[n] for n in getattr(cls, "INJECTED", ()) if n in available}


def _available(cfg: DaemonConfig, clock: Clock, epoch: float) -> dict[str, Any]:
    return {
        "clock": clock,
        "field": field_of(cfg, epoch),
        "odom_origin": cfg.odom_origin,
        "lux_per_unit": cfg.lux_per_unit,
    }


def build_drivers(
    cfg: DaemonConfig, *, clock: Clock = time.monotonic, epoch: float = 0.0
) -> tuple[BaseDriver, LightSensor]:
    """Construct (no I/O) the base, then the light with the base and the field handed in."""
    available = _available(cfg, clock, epoch)
    base = cfg.base_cls(**cfg.base_kwargs, **_injected(cfg.base_cls, available))
    available["base"] = base
    return base, cfg.light_cls(**cfg.light_kwargs, **_injected(cfg.light_cls, available))


def check_pairing(cfg: DaemonConfig) -> None:
    """Build both drivers as the daemon will; a constructor's refusal is a ConfigError."""
    available = _available(cfg, time.monotonic, 0.0)
    try:
        available["base"] = cfg.base_cls(**cfg.base_kwargs, **_injected(cfg.base_cls, available))
    except (TypeError, ValueError) as exc:
        raise ConfigError("base", str(exc)) from exc
    try:
        cfg.light_cls(**cfg.light_kwargs, **_injected(cfg.light_cls, available))
    except (TypeError, ValueError) as exc:
        raise ConfigError("light", str(exc)) from exc


def build_safety(cfg: DaemonConfig) -> SafetyLayer | None:
    """The safety layer of ``cfg.safety`` over the coverage region, or None when it is off."""
    if cfg.safety is None:
        return None
    return SafetyLayer(cfg.safety, cfg.params.region.vertices.tolist())
