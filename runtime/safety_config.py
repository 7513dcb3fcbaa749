"""``safety:`` of a robot's config: the safety layer's switches and limits, validated.

``enabled`` defaults to on for every base but ``loopback`` (a real or emulated P3-AT); each part
(separation, sonar, geofence, stall) has its own switch. Errors name the key (docs/operations.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from adacov.runtime.config import ConfigError, boolean, check_keys, join, number
from adacov.runtime.safety import SafetyParams

KEYS = ("enabled", *SafetyParams.__dataclass_fields__)


def safety_from_config(
    mapping: Mapping[str, Any], path: str, *, real_base: bool, radius_m: float
) -> SafetyParams | None:
    """The layer's parameters, or None when it is off (``enabled: false``, or a loopback base
    without ``enabled: true``)."""
    check_keys(mapping, KEYS, path)
    enabled = mapping.get("enabled")
    if enabled is not None and not isinstance(enabled, bool):
        raise ConfigError(join(path, "enabled"), f"must be true, false or null, got {enabled!r}")
    if not (real_base if enabled is None else enabled):
        return None
    d = SafetyParams()
    safe = number(mapping, "separation_safe_m", path, d.separation_safe_m, lo=2.0 * radius_m)
    sonar_stop = number(mapping, "sonar_stop_m", path, d.sonar_stop_m, lo=0.0)
    params = SafetyParams(
        separation=boolean(mapping, "separation", path, d.separation),
        separation_safe_m=safe,
        separation_slow_m=_above(mapping, "separation_slow_m", path, d.separation_slow_m, safe),
        brake_m_s2=number(
            mapping, "brake_m_s2", path, d.brake_m_s2, lo=0.0, strict_lo=True, hi=10.0
        ),  # fmt: skip
        sonar=boolean(mapping, "sonar", path, d.sonar),
        sonar_stop_m=sonar_stop,
        sonar_slow_m=_above(mapping, "sonar_slow_m", path, d.sonar_slow_m, sonar_stop),
        sonar_cone_rad=number(
            mapping, "sonar_cone_rad", path, d.sonar_cone_rad, lo=0.0, strict_lo=True, hi=math.pi
        ),  # fmt: skip
        geofence=boolean(mapping, "geofence", path, d.geofence),
        geofence_margin_m=number(mapping, "geofence_margin_m", path, d.geofence_margin_m, lo=0.0),
        stall=boolean(mapping, "stall", path, d.stall),
        backoff_m=number(mapping, "backoff_m", path, d.backoff_m, lo=0.0, hi=1.0),
        backoff_v_m_s=number(
            mapping, "backoff_v_m_s", path, d.backoff_v_m_s, lo=0.0, strict_lo=True, hi=0.5
        ),  # fmt: skip
        backoff_timeout_s=number(
            mapping, "backoff_timeout_s", path, d.backoff_timeout_s, lo=0.0, strict_lo=True, hi=30.0
        ),  # fmt: skip
    )
    return params


def _above(mapping: Mapping[str, Any], key: str, path: str, default: float, low: float) -> float:
    value = number(mapping, key, path, max(default, low + 0.1))
    if not value > low:
        raise ConfigError(join(path, key), f"must be > {low:g} (the stop distance), got {value:g}")
    return value
