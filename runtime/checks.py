"""Checks of the values in a received JSON payload, shared by the state and command validators.

Each returns the value (as float, int, str or tuple of floats) or raises ``Invalid`` with the
reason a validator counts: json, type, nonfinite, length.
"""

from __future__ import annotations

import json
import json.scanner
import math
import re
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


#: the C scanner behind json.loads, called directly: a payload is UTF-8 text (the wire's
#: encoding) that starts with its object, so loads()'s encoding detection and leading-whitespace
#: match are skipped on the way in (2-4 us of the ~25 us a state takes to parse)
#: (typeshed types the context as a make_scanner; any object with a JSONDecoder's attributes is)
_SCAN = json.scanner.make_scanner(json.JSONDecoder())  # type: ignore[arg-type]
_WHITESPACE = re.compile(r"[ \t\n\r]*")  # JSON's own whitespace (RFC 8259)


def json_object(payload: bytes) -> dict[str, Any]:
    try:
        doc = payload.decode()
        if doc[:1] == "{":
            data, end = _SCAN(doc, 0)
            tail = _WHITESPACE.match(doc, end) if end != len(doc) else None
            if tail is not None and tail.end() != len(doc):
                raise Invalid("json")  # extra data after the object
        else:  # leading whitespace, or not an object at all
            data = json.loads(doc)
    except (ValueError, UnicodeDecodeError, TypeError, AttributeError, StopIteration) as exc:
        raise Invalid("json") from exc
    if not isinstance(data, dict):
        raise Invalid("json")
    return data
