"""JSON Schema (draft 2020-12) text of the wire messages, registered in MCAP recordings.

Mirrors runtime/messages.py (adacov/state/1 and adacov/cmd/1) so that Foxglove, Lichtblick or any
MCAP tool can show the fields of a recording without adacov installed.
"""

from __future__ import annotations

import json
from typing import Any

_NUM: dict[str, Any] = {"type": "number"}
_OPT_NUM: dict[str, Any] = {"type": ["number", "null"]}


def _vec(n: int | None, title: str) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "array", "items": _NUM, "description": title}
    if n is not None:
        out |= {"minItems": n, "maxItems": n}
    return out


STATE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "adacov/state/1",
    "title": "adacov robot state (10 Hz)",
    "type": "object",
    "required": [
        "schema",
        "fleet",
        "robot",
        "seq",
        "stamp",
        "pose",
        "velocity",
        "a_hat",
        "centroid",
        "rho",
        "alpha",
        "theta",
        "mode",
    ],
    "properties": {
        "schema": {"const": "adacov/state/1"},
        "fleet": {"type": "string"},
        "robot": {"type": "string", "pattern": "^[A-Za-z0-9_-]{1,64}$"},
        "seq": {"type": "integer", "minimum": 0, "maximum": 2**53 - 1},
        "stamp": {"type": "number", "description": "sender wall clock, s (informational)"},
        "pose": _vec(3, "[x_m, y_m, heading_rad]"),
        "velocity": _vec(2, "[u_m_s, omega_rad_s]"),
        "a_hat": _vec(None, "parameter estimate a_i (m entries)"),
        "centroid": _vec(2, "centroid C_i of the Voronoi cell, m"),
        "rho": {"type": "number", "description": "distance to the centroid, m (16)"},
        "alpha": {"type": "number", "description": "heading error, rad (16)"},
        "theta": {"type": "number", "description": "bearing of the centroid, rad (16)"},
        "mode": {"enum": ["paused", "running", "stopped", "estop", "fault"]},
        "neighbours": {"type": "array", "items": {"type": "string"}},
        "fingerprint": {"type": "string", "description": "coverage config fingerprint"},
        "loop": {
            "type": "object",
            "properties": {
                k: _NUM
                for k in ("period_p50_ms", "period_p99_ms", "overruns", "missed", "compute_ms")
            },
        },
        "battery_v": _OPT_NUM,
        "rejected": {"type": "object", "additionalProperties": {"type": "integer"}},
        "phi_meas": _OPT_NUM,
        "peers": {"type": "integer", "minimum": 0},
        "peers_held": {
            "type": "integer",
            "minimum": 0,
            "description": "of peers, those older than stale_after_s kept by their live token",
        },
        "holds": {
            "type": "object",
            "additionalProperties": {"type": "integer", "minimum": 0},
            "description": "hold episodes so far by reason (odometry, light, link, overrun, ...)",
        },
        "hold": {"type": ["string", "null"], "description": "current hold reason, or null"},
        "link": {"enum": ["up", "down"], "description": "the base's link"},
        "shortfall": {
            "anyOf": [_vec(2, "achieved [v_m_s, omega_rad_s] limits"), {"type": "null"}],
        },
        "quorum": {"type": "integer", "minimum": 0, "description": "peers needed to drive"},
        "stall": {"type": "boolean", "description": "the base reports a wheel stall"},
        "bumpers": {"type": "integer", "minimum": 0, "description": "bump-switch bits"},
        "intervention": {
            "type": ["string", "null"],
            "description": "safety layer acting this tick (stall, bumper, geofence, sonar, "
            "separation) or null",
        },
        "last_command": {
            "type": ["string", "null"],
            "description": "the last operator command obeyed (start, pause, stop, estop, clear)",
        },
        "command_sender": {
            "type": ["string", "null"],
            "description": "its sender: the certificate CN of its link, else 'zid <zenoh id>'",
        },
        "isolated": {
            "type": "boolean",
            "description": "up for bus.isolated_after_s with no peer while the config names some",
        },
        "safety": {
            "type": "object",
            "additionalProperties": {"type": "integer"},
            "description": "interventions begun, by kind",
        },
        "suspects": {
            "type": "array",
            "items": {"type": "string"},
            "description": "peers whose estimate keeps disagreeing (Hampel identifier)",
        },
    },
}

CMD_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "adacov/cmd/1",
    "title": "adacov operator command",
    "type": "object",
    "required": ["schema", "fleet", "command"],
    "properties": {
        "schema": {"const": "adacov/cmd/1"},
        "fleet": {"type": "string"},
        "command": {"enum": ["start", "pause", "stop", "estop", "clear"]},
        "target": {"type": ["string", "null"]},
        "sender": {"type": "string"},
        "seq": {"type": "integer"},
        "stamp": {"type": "number"},
    },
}

STATE_JSON_SCHEMA = json.dumps(STATE_SCHEMA, indent=1)
CMD_JSON_SCHEMA = json.dumps(CMD_SCHEMA, indent=1)
