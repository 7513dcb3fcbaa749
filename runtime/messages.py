"""Wire schema of the fleet (docs/protocol.md): key names, state and command messages, validation.

Keys (``<fleet>`` and ``<robot>`` are ``[A-Za-z0-9_-]{1,64}``)::

    adacov/<fleet>/state/<robot>   10 Hz state of one robot (JSON below), dropped when congested
    adacov/<fleet>/alive/<robot>   liveliness token of one robot's daemon
    adacov/<fleet>/cmd             operator command to every robot
    adacov/<fleet>/cmd/<robot>     operator command to one robot

State payload, UTF-8 JSON (encoding ``application/json``)::

    {"schema": "adacov/state/1", "fleet": "lab", "robot": "r1", "seq": 42,
     "stamp": 1712.5,                      # sender's wall clock, informational only
     "pose": [x_m, y_m, heading_rad], "velocity": [u_m_s, omega_rad_s],
     "a_hat": [m floats],                  # the robot's parameter estimate
     "centroid": [x_m, y_m], "rho": m, "alpha": rad, "theta": rad,
     "mode": "running", "neighbours": ["r2", ...], "fingerprint": "16 hex chars",
     "loop": {"period_p50_ms":, "period_p99_ms":, "overruns":, "missed":, "compute_ms":},
     "battery_v": 13.1 | null, "rejected": {"reason": count}, "phi_meas": 1.7 | null, "peers": 3,
     "holds": {"reason": count}, "hold": "odometry" | null,   # supervision (runtime.supervisor)
     "link": "up" | "down", "shortfall": [v_m_s, omega_rad_s] | null, "quorum": 2,
     "stall": false, "bumpers": 0, "intervention": "sonar" | null,   # the safety layer
     "safety": {"kind": count}}

Command payload: ``{"schema": "adacov/cmd/1", "fleet", "command" (one of COMMANDS),
"target" (robot or null), "sender", "seq", "stamp"}``.

Every received payload is validated and a bad one is dropped and counted in ``.rejected`` by
reason: json, schema, fleet, key, id, type, nonfinite, length, bounds, seq, fingerprint (and
command for an unknown command; commands are in ``runtime.commands``). Freshness is never
judged from ``stamp``: receivers use their own clock. An in-process fleet parses each message
at most once (``runtime.state_memo`` and a decode cache); the per-receiver checks (fleet, key,
length, bounds, fingerprint, seq) always run.
"""

from __future__ import annotations

import functools
import json
import re
import struct
from collections import Counter
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.runtime import state_memo
from adacov.runtime.checks import Invalid, integer, json_object, opt_real, real, reals, text

SCHEMA_STATE = "adacov/state/1"

_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


def valid_id(name: object) -> bool:
    """A robot or fleet name usable as one key chunk."""
    return isinstance(name, str) and _ID.fullmatch(name) is not None


def state_key(fleet: str, robot: str) -> str:
    return f"adacov/{fleet}/state/{robot}"


def state_expr(fleet: str) -> str:
    return f"adacov/{fleet}/state/*"


def alive_key(fleet: str, robot: str) -> str:
    return f"adacov/{fleet}/alive/{robot}"


def alive_expr(fleet: str) -> str:
    return f"adacov/{fleet}/alive/*"


def cmd_key(fleet: str, robot: str | None = None) -> str:
    return f"adacov/{fleet}/cmd" if robot is None else f"adacov/{fleet}/cmd/{robot}"


def cmd_expr(fleet: str) -> str:
    # ``**`` matches zero chunks too, so this also matches the fleet-wide "adacov/<fleet>/cmd".
    return f"adacov/{fleet}/cmd/**"


def robot_of(key: str) -> str:
    """The last chunk of a state or alive key: the robot id."""
    return key.rsplit("/", 1)[-1]


@dataclass(frozen=True)
class StateMsg:
    """One robot's published state (see the module docstring for the JSON form)."""

    robot: str
    seq: int
    stamp: float
    pose: tuple[float, float, float]
    velocity: tuple[float, float]
    a_hat: tuple[float, ...]
    centroid: tuple[float, float]
    rho: float
    alpha: float
    theta: float
    mode: str
    neighbours: tuple[str, ...] = ()
    fingerprint: str = ""
    loop: dict[str, float] = field(default_factory=dict)
    battery_v: float | None = None
    rejected: dict[str, int] = field(default_factory=dict)
    phi_meas: float | None = None
    peers: int = 0
    holds: dict[str, int] = field(default_factory=dict)  # hold episodes so far, by reason
    hold: str | None = None  # why the motors are held right now (None: not held)
    link: str = "up"  # the base's link: "up" or "down" (reconnecting)
    shortfall: tuple[float, float] | None = None  # achieved (v, omega) limits, once detected
    quorum: int = 0  # peers needed before the first motion (0: none)
    # the safety layer (runtime/safety.py): the base's stall flag and bump-switch bits, the
    # intervention acting this tick (None: the coverage command went through unchanged) and how
    # many times each kind began
    stall: bool = False
    bumpers: int = 0
    intervention: str | None = None
    safety: dict[str, int] = field(default_factory=dict)

    @functools.cached_property
    def a_hat_array(self) -> npt.NDArray[np.float64]:
        """``a_hat`` as a read-only float64 array, built once per message (shared by receivers)."""
        # through bytes: a frombuffer array of immutable bytes is read-only, and packing the
        # floats costs half of np.array(tuple)
        return np.frombuffer(struct.pack(f"{len(self.a_hat)}d", *self.a_hat), dtype=np.float64)


_STATE_FIELDS = tuple(f.name for f in fields(StateMsg))
#: compact separators; NaN is written as NaN (Python's json default) so a robot's own bug shows
#: up at its peers as a "nonfinite" rejection instead of an exception in its control loop
ENCODER = json.JSONEncoder(separators=(",", ":"), check_circular=False)


#: a_hat goes on the wire with 12 significant digits (relative error <= 5e-12, far below what
#: the estimate resolves: prediction errors are >= 1e-7): such numbers format in half the time
#: of Python's shortest exact repr, and numbers of at most 15 digits parse on the decoder's fast
#: path (17-digit ones take its slow path)
A_HAT_DIGITS = 12
_A_HAT_FORMAT = f"%.{A_HAT_DIGITS}g".__mod__
_BEFORE_A_HAT = _STATE_FIELDS[: _STATE_FIELDS.index("a_hat")]
_AFTER_A_HAT = _STATE_FIELDS[_STATE_FIELDS.index("a_hat") + 1 :]


def encode_state(fleet: str, msg: StateMsg) -> bytes:
    """UTF-8 JSON, schema and fleet first, ``a_hat`` to ``A_HAT_DIGITS`` significant digits;
    memoised for in-process receivers (state_memo) as the message a decoder makes of it."""
    body = vars(msg)  # the fields in order, unless a cached property was added (asdict: slow)
    body = body if len(body) == len(_STATE_FIELDS) else {k: getattr(msg, k) for k in _STATE_FIELDS}
    a = msg.a_hat
    if not (type(a) is tuple and state_memo.exact_floats(a) and state_memo.all_finite(a)):
        # NaN, infinity, odd types: the plain encoder, exact (the receivers reject or convert)
        payload = ENCODER.encode({"schema": SCHEMA_STATE, "fleet": fleet, **body}).encode()
        if type(msg) is StateMsg and valid_id(msg.robot):
            state_memo.remember(payload, fleet, msg)
        return payload
    # (12 digits never round a finite float up to infinity: the largest rounds down)
    pieces = list(map(_A_HAT_FORMAT, a))
    head = ENCODER.encode(
        {"schema": SCHEMA_STATE, "fleet": fleet, **{k: body[k] for k in _BEFORE_A_HAT}}
    )
    tail = ENCODER.encode({k: body[k] for k in _AFTER_A_HAT})
    payload = f'{head[:-1]},"a_hat":[{",".join(pieces)}],{tail[1:]}'.encode()
    if type(msg) is StateMsg and valid_id(msg.robot):
        wire_a = tuple(map(float, pieces))  # what the decoder reads back
        if wire_a != a:  # a copy with the wire's a_hat (no cached property of the original)
            sent = object.__new__(StateMsg)
            sent.__dict__.update({k: body[k] for k in _STATE_FIELDS}, a_hat=wire_a)
            msg = sent
        state_memo.remember(payload, fleet, msg)
    return payload


def _state_from(data: dict[str, Any]) -> StateMsg:
    try:
        robot = data["robot"]
        if not valid_id(robot):
            raise Invalid("id")
        loop = data.get("loop", {})
        rejected = data.get("rejected", {})
        neighbours = data.get("neighbours", [])
        if not isinstance(loop, dict) or not isinstance(rejected, dict):
            raise Invalid("type")
        if not isinstance(neighbours, list):
            raise Invalid("type")
        return StateMsg(
            robot=robot,
            seq=integer(data["seq"]),
            stamp=real(data["stamp"]),
            pose=reals(data["pose"], 3),  # type: ignore[arg-type]
            velocity=reals(data["velocity"], 2),  # type: ignore[arg-type]
            a_hat=reals(data["a_hat"]),
            centroid=reals(data["centroid"], 2),  # type: ignore[arg-type]
            rho=real(data["rho"]),
            alpha=real(data["alpha"]),
            theta=real(data["theta"]),
            mode=text(data["mode"]),
            neighbours=tuple(text(n) for n in neighbours),
            fingerprint=text(data.get("fingerprint", "")),
            loop={text(k): real(v) for k, v in loop.items()},
            battery_v=opt_real(data.get("battery_v")),
            rejected={text(k): integer(v) for k, v in rejected.items()},
            phi_meas=opt_real(data.get("phi_meas")),
            peers=integer(data.get("peers", 0)),
            **_supervision_from(data),
            **_safety_from(data),
        )
    except KeyError as exc:
        raise Invalid("type") from exc
    except OverflowError as exc:  # an integer too large for a float
        raise Invalid("nonfinite") from exc


def _supervision_from(data: dict[str, Any]) -> dict[str, Any]:
    """The supervision fields (all optional: older senders omit them)."""
    holds = data.get("holds", {})
    hold, shortfall = data.get("hold"), data.get("shortfall")
    if not isinstance(holds, dict):
        raise Invalid("type")
    return {
        "holds": {text(k): integer(v) for k, v in holds.items()},
        "hold": None if hold is None else text(hold),
        "link": text(data.get("link", "up")),
        "shortfall": None if shortfall is None else reals(shortfall, 2),
        "quorum": integer(data.get("quorum", 0)),
    }


def _safety_from(data: dict[str, Any]) -> dict[str, Any]:
    """The safety layer's fields (all optional: older senders omit them)."""
    safety, stall = data.get("safety", {}), data.get("stall", False)
    intervention = data.get("intervention")
    if not isinstance(safety, dict) or not isinstance(stall, bool):
        raise Invalid("type")
    return {
        "stall": stall,
        "bumpers": integer(data.get("bumpers", 0)),
        "intervention": None if intervention is None else text(intervention),
        "safety": {text(k): integer(v) for k, v in safety.items()},
    }


# In-process receivers of a payload not in state_memo share one decode; over zenoh, a miss.
@functools.lru_cache(maxsize=512)
def _decode_state(payload: bytes) -> tuple[str, StateMsg | None, str]:
    """Context-free part of validation: (fleet, message or None, reason). Memoised per payload."""
    if type(payload) is not bytes:
        raise TypeError("payload must be bytes")
    try:
        data = json_object(payload)
        if data.get("schema") != SCHEMA_STATE:
            raise Invalid("schema")
        fleet = data.get("fleet")
        if not isinstance(fleet, str):
            raise Invalid("fleet")
        return fleet, _state_from(data), ""
    except Invalid as bad:
        return "", None, bad.reason


class StateValidator:
    """Validates received state payloads for one receiver; counts rejections by reason.

    ``bounds`` is the region's bounding box (xmin, ymin, xmax, ymax); a pose or centroid more than
    ``margin_m`` outside it is rejected. ``fingerprint`` (if given) must match the sender's; robots
    with another one are listed in ``foreign`` (replaced, never mutated: safe to iterate from
    another thread). A sequence number not above the last accepted one from the same robot is
    rejected, until ``forget(robot)`` (its liveliness token went away).
    """

    def __init__(
        self,
        fleet: str,
        m: int,
        bounds: tuple[float, float, float, float],
        margin_m: float = 0.5,
        fingerprint: str | None = None,
    ) -> None:
        self.fleet = fleet
        self.m = m
        self.bounds = bounds
        self.margin_m = margin_m
        self.fingerprint = fingerprint
        self.rejected: Counter[str] = Counter()
        self.foreign: dict[str, str] = {}
        self.accepted = 0
        self._last_seq: dict[str, int] = {}
        self._key_prefix = state_key(fleet, "")
        xmin, ymin, xmax, ymax = bounds
        self._box = (xmin - margin_m, ymin - margin_m, xmax + margin_m, ymax + margin_m)

    def validate(self, key: str, payload: bytes) -> StateMsg | None:
        """The message, or None (one more count under its reason). Never raises. Hot: flat."""
        msg: StateMsg | None
        try:
            # encoded in this process: no parse needed
            fleet, msg, reason = state_memo.recall(payload) or _decode_state(payload)
        except TypeError:  # unhashable (bytearray, memoryview) or not bytes at all
            try:
                fleet, msg, reason = _decode_state(bytes(payload))
            except Exception:
                fleet, msg, reason = "", None, "json"
        except Exception:  # a decoder bug must not reach the control loop either
            fleet, msg, reason = "", None, "json"
        if msg is None:
            return self._reject(reason)
        if fleet != self.fleet:
            return self._reject("fleet")
        robot = msg.robot
        if key != self._key_prefix + robot:
            return self._reject("key")
        if len(msg.a_hat) != self.m:
            return self._reject("length")
        x0, y0, x1, y1 = self._box
        px, py = msg.pose[0], msg.pose[1]
        cx, cy = msg.centroid
        if not (x0 <= px <= x1 and y0 <= py <= y1 and x0 <= cx <= x1 and y0 <= cy <= y1):
            return self._reject("bounds")
        if self.fingerprint is not None and msg.fingerprint != self.fingerprint:
            if self.foreign.get(robot) != msg.fingerprint:
                self.foreign = {**self.foreign, robot: msg.fingerprint}
            return self._reject("fingerprint")
        last = self._last_seq.get(robot)
        if last is not None and msg.seq <= last:
            return self._reject("seq")
        self._last_seq[robot] = msg.seq
        if robot in self.foreign:
            self._drop_foreign(robot)
        self.accepted += 1
        return msg

    def _reject(self, reason: str) -> StateMsg | None:
        self.rejected[reason] += 1
        return None

    def _drop_foreign(self, robot: str) -> None:
        # copy-on-write: another thread may be iterating the old dict (the daemon reports it)
        self.foreign = {r: fp for r, fp in self.foreign.items() if r != robot}

    def forget(self, robot: str) -> None:
        """Drop what is known about ``robot`` (its daemon restarted: seq may start again at 0)."""
        self._last_seq.pop(robot, None)
        if robot in self.foreign:
            self._drop_foreign(robot)
