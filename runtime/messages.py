"""Wire schema of the fleet (docs/protocol.md): key names, the state message, its JSON form.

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
     "safety": {"kind": count}, "suspects": ["r4"],
     "last_command": "estop" | null, "command_sender": "operator" | "zid 1a2b..." | null,
     "isolated": false}                    # bus identity and health (runtime.bus_security)

Command payload: ``{"schema": "adacov/cmd/1", "fleet", "command", "target", "sender", "seq",
"stamp"}`` (``runtime.commands``). ``decode_state`` checks types and finiteness; the receiver's
range checks (size, bounds, estimate, seq) are ``runtime.validation.StateValidator``'s. Freshness
is never judged from ``stamp``: receivers use their own clock.
"""

from __future__ import annotations

import functools
import json
import math
import re
import struct
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from adacov.runtime.checks import Invalid, json_object, opt_real, reals

SCHEMA_STATE = "adacov/state/1"
#: the modes a daemon reports (runtime.modes.MODES)
STATE_MODES = ("paused", "running", "stopped", "estop", "fault")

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
    stamp_s: float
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
    # of ``peers``, those older than daemon.stale_after_s, kept by their live liveliness token
    peers_held: int = 0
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
    suspects: tuple[str, ...] = ()  # peers whose estimate keeps disagreeing (runtime.suspects)
    # the last operator command obeyed and who sent it: the certificate CN of the link it came
    # in on, else "zid <zenoh id>"; isolated: up for bus.isolated_after_s with no peer at all
    # while the config names some
    last_command: str | None = None
    command_sender: str | None = None
    isolated: bool = False

    @functools.cached_property
    def a_hat_array(self) -> npt.NDArray[np.float64]:
        """``a_hat`` as a read-only float64 array, built once per message (shared by receivers)."""
        # through bytes: a frombuffer array of immutable bytes is read-only, and packing the
        # floats costs half of np.array(tuple)
        return np.frombuffer(struct.pack(f"{len(self.a_hat)}d", *self.a_hat), dtype=np.float64)


#: Python attribute -> wire key where they differ: the wire keeps the protocol's names
#: (docs/protocol.md), the attributes carry their units
WIRE_NAMES = {"stamp_s": "stamp"}
_STATE_FIELDS = tuple((WIRE_NAMES.get(f.name, f.name), f.name) for f in fields(StateMsg))
#: compact separators; NaN is written as NaN (Python's json default) so a robot's own bug shows
#: up at its peers as a "nonfinite" rejection instead of an exception in its control loop
ENCODER = json.JSONEncoder(separators=(",", ":"), check_circular=False)


def encode_state(fleet: str, msg: StateMsg) -> bytes:
    """UTF-8 JSON, schema and fleet first, then the fields in order; every float exact."""
    body = {key: getattr(msg, name) for key, name in _STATE_FIELDS}  # not vars(): cached properties
    return ENCODER.encode({"schema": SCHEMA_STATE, "fleet": fleet, **body}).encode()


# Decoding: one pass over the parsed object, each group of fields checked by C-level passes
# (``set(map(type, ...))``, ``all(map(isfinite, ...))``) rather than one Python call per value:
# 19 peers' states at 10 Hz make this the daemon's busiest code. JSON object keys are always
# strings and json.loads yields exact builtin types, so ``type(v) is ...`` is the whole check.
_FLOATS = frozenset((float,))
_NUMBERS = frozenset((float, int))  # bool is not a number here: type(True) is bool
_INTS = frozenset((int,))
_STRS = frozenset((str,))


def _names(value: Any) -> tuple[str, ...]:
    """A JSON list of strings (neighbours, suspects)."""
    if type(value) is not list or (value and not set(map(type, value)) <= _STRS):
        raise Invalid("type")
    return tuple(value)


def _numbers(value: Any) -> dict[str, float]:
    """A JSON object of finite numbers as floats (``loop``)."""
    if type(value) is not dict:
        raise Invalid("type")
    kinds = set(map(type, value.values()))
    if not kinds <= _NUMBERS:
        raise Invalid("type")
    if not all(map(math.isfinite, value.values())):
        raise Invalid("nonfinite")
    return value if kinds <= _FLOATS else {k: float(v) for k, v in value.items()}


def _counts(value: Any) -> dict[str, int]:
    """A JSON object of integers (``rejected``, ``holds``, ``safety``)."""
    if type(value) is not dict or (value and not set(map(type, value.values())) <= _INTS):
        raise Invalid("type")
    return value


def _scalars(*values: Any) -> tuple[float, ...]:
    """Required finite numbers as floats."""
    kinds = set(map(type, values))
    if not kinds <= _NUMBERS:
        raise Invalid("type")
    if not all(map(math.isfinite, values)):
        raise Invalid("nonfinite")
    return values if kinds <= _FLOATS else tuple(map(float, values))


def _ints(*values: Any) -> tuple[int, ...]:
    if not set(map(type, values)) <= _INTS:
        raise Invalid("type")
    return values


def _opt_text(value: Any) -> str | None:
    if value is not None and type(value) is not str:
        raise Invalid("type")
    return value


def _flag(value: Any) -> bool:
    if type(value) is not bool:
        raise Invalid("type")
    return value


def _state_from(d: dict[str, Any]) -> StateMsg:
    robot, get = d["robot"], d.get
    if not valid_id(robot):
        raise Invalid("id")
    loop, rejected = get("loop", {}), get("rejected", {})
    if type(loop) is not dict or type(rejected) is not dict:
        raise Invalid("type")
    (seq,) = _ints(d["seq"])
    pose, velocity = reals(d["pose"], 3), reals(d["velocity"], 2)
    a_hat, centroid = reals(d["a_hat"]), reals(d["centroid"], 2)
    stamp, rho, alpha, theta = _scalars(d["stamp"], d["rho"], d["alpha"], d["theta"])
    mode, fingerprint, link = d["mode"], get("fingerprint", ""), get("link", "up")
    if not set(map(type, (mode, fingerprint, link))) <= _STRS:
        raise Invalid("type")
    shortfall = get("shortfall")
    peers, held, quorum, bumpers = _ints(
        get("peers", 0), get("peers_held", 0), get("quorum", 0), get("bumpers", 0)
    )
    return StateMsg(
        robot, seq, stamp, pose, velocity, a_hat, centroid, rho, alpha, theta, mode,  # type: ignore[arg-type]
        neighbours=_names(get("neighbours", [])), fingerprint=fingerprint,
        loop=_numbers(loop), battery_v=opt_real(get("battery_v")), rejected=_counts(rejected),
        phi_meas=opt_real(get("phi_meas")), peers=peers, peers_held=held,
        holds=_counts(get("holds", {})), hold=_opt_text(get("hold")), link=link,
        shortfall=None if shortfall is None else reals(shortfall, 2),  # type: ignore[arg-type]
        quorum=quorum, stall=_flag(get("stall", False)), bumpers=bumpers,
        intervention=_opt_text(get("intervention")), safety=_counts(get("safety", {})),
        suspects=_names(get("suspects", [])), last_command=_opt_text(get("last_command")),
        command_sender=_opt_text(get("command_sender")), isolated=_flag(get("isolated", False)),
    )  # fmt: skip


def decode_state(payload: bytes) -> tuple[str, StateMsg]:
    """(fleet, message) of a state payload: JSON, schema, types and finiteness checked, nothing
    cached. Raises ``Invalid`` with the rejection reason; the caller bounds the size first."""
    data = json_object(payload)
    if data.get("schema") != SCHEMA_STATE:
        raise Invalid("schema")
    fleet = data.get("fleet")
    if not isinstance(fleet, str):
        raise Invalid("fleet")
    try:
        return fleet, _state_from(data)
    except KeyError as exc:
        raise Invalid("type") from exc
    except OverflowError as exc:  # an integer too large for a float
        raise Invalid("nonfinite") from exc
