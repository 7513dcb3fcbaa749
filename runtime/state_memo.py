"""Memo of the state payloads this process encoded itself: payload -> (fleet, message).

An in-process fleet (``adacov sim``, ``adacov bench`` over LocalBus) hands each payload it just
encoded to n - 1 receivers. When decoding that payload is certain to give the message back
(``round_trips``, checked once per payload), receivers take the message from here instead of
parsing the JSON; every per-receiver check still runs. Payloads from another process are never
in the memo.
"""

from __future__ import annotations

import math
import threading
from typing import Any

#: a fleet of n robots needs the n payloads of one step
MAX_ENTRIES = 256
_memo: dict[bytes, list[Any]] = {}  # payload -> [(fleet, message, ""), round-trips]
_lock = threading.Lock()


def exact_floats(values: Any) -> bool:
    """Python floats only: an int, bool or numpy scalar decodes as another type."""
    return set(map(type, values)) <= {float}


def round_trips(m: Any, payload: bytes) -> bool:
    """True when decoding ``payload``, the JSON of state message ``m``, gives ``m`` back.

    The checks of ``runtime.messages._state_from``, on the message instead of parsed JSON (the
    caller checks the class and the robot id): exact types, and no NaN or infinity among the
    floats (the encoder writes them as ``NaN`` / ``Infinity``, which the decoder rejects).
    Anything unsure is left to the real decoder, which rejects or converts it as usual.
    """
    pose, velocity, centroid = m.pose, m.velocity, m.centroid
    if not (type(m.a_hat) is type(pose) is type(velocity) is type(centroid) is tuple):
        return False
    if not (len(pose) == 3 and len(velocity) == 2 and len(centroid) == 2):
        return False
    scalars = (m.stamp, m.rho, m.alpha, m.theta, *pose, *velocity, *centroid)
    optional = [v for v in (m.battery_v, m.phi_meas) if v is not None]
    if not (exact_floats(scalars) and exact_floats(m.a_hat) and exact_floats(optional)):
        return False
    if not (type(m.loop) is dict and type(m.rejected) is dict and exact_floats(m.loop.values())):
        return False
    if type(m.neighbours) is not tuple:
        return False
    ints = (m.seq, m.peers, *m.rejected.values())
    strs = (m.mode, m.fingerprint, *m.neighbours, *m.loop, *m.rejected)
    if not (set(map(type, ints)) <= {int} and set(map(type, strs)) <= {str}):
        return False
    return all_finite(scalars, m.a_hat, optional, m.loop.values())


def all_finite(*groups: Any) -> bool:
    """True when every float of ``groups`` (iterables of Python floats) is finite."""
    # a sum of floats is NaN or infinite when one term is: one C-level pass per group; only a
    # sum that overflowed (or a real NaN / infinity) needs the element-wise look
    if math.isfinite(sum(map(sum, groups))):
        return True
    return all(all(map(math.isfinite, group)) for group in groups)


def remember(payload: bytes, fleet: str, msg: Any) -> None:
    """Store one encoded payload (checked on its first recall: a daemon, whose own states are
    never delivered back to it, pays only this insert); the oldest entry goes when full."""
    with _lock:
        if len(_memo) >= MAX_ENTRIES:
            del _memo[next(iter(_memo))]  # dicts keep insertion order
        _memo[payload] = [(fleet, msg, ""), None]


def recall(payload: object) -> tuple[str, Any, str] | None:
    """(fleet, message, "") when ``payload`` was encoded here and round-trips, else None (also
    for unhashable payloads): the form of ``runtime.messages._decode_state``."""
    try:
        entry = _memo.get(payload)  # type: ignore[call-overload]
    except TypeError:
        return None
    if entry is None:
        return None
    ok = entry[1]
    if ok is None:  # the first receiver checks; the verdict is the same for every receiver
        ok = entry[1] = round_trips(entry[0][1], payload)  # type: ignore[arg-type]
    return entry[0] if ok else None
