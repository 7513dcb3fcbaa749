"""Checks of the values in a received JSON payload, shared by the state and command validators.

Each returns the value (as float, int, str or tuple of floats) or raises ``Invalid`` with the
reason a validator counts: json, type, nonfinite, length.
"""

from __future__ import annotations

import json
import math
from typing import Any


class Invalid(Exception):
    """A payload value that fails its check; ``reason`` is the rejection counter's key."""

    def __init__(self, reason: str) -> None:
        self.reason = reason


def real(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Invalid("type")
    if not math.isfinite(value):
        raise Invalid("nonfinite")
    return float(value)


def opt_real(value: Any) -> float | None:
    return None if value is None else real(value)


_NUMBER_TYPES = frozenset((float, int))
_FLOAT_ONLY = {float}


def reals(value: Any, n: int | None = None) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise Invalid("type")
    kinds = set(map(type, value))  # C-level passes: a_hat has m entries in every message
    if not kinds <= _NUMBER_TYPES:  # bool is not a number here
        raise Invalid("type")
    out = tuple(value) if kinds == _FLOAT_ONLY else tuple(map(float, value))
    if not all(map(math.isfinite, out)):
        raise Invalid("nonfinite")
    if n is not None and len(out) != n:
        raise Invalid("length")
    return out


def integer(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise Invalid("type")
    return value


def text(value: Any) -> str:
    if not isinstance(value, str):
        raise Invalid("type")
    return value


def json_object(payload: bytes) -> dict[str, Any]:
    try:
        data = json.loads(payload)
    except (ValueError, UnicodeDecodeError, TypeError) as exc:
        raise Invalid("json") from exc
    if not isinstance(data, dict):
        raise Invalid("json")
    return data
