"""Operator commands on the wire (docs/protocol.md): start, pause, stop, estop, clear.

Payload: ``{"schema": "adacov/cmd/1", "fleet", "command" (one of COMMANDS), "target" (robot or
null for the whole fleet), "sender", "seq", "stamp"}`` on ``adacov/<fleet>/cmd`` or
``adacov/<fleet>/cmd/<robot>``; a bad one is dropped and counted by reason.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass

from adacov.runtime.checks import Invalid, integer, json_object, real, text
from adacov.runtime.messages import ENCODER, WIRE_NAMES, cmd_key, valid_id

SCHEMA_CMD = "adacov/cmd/1"
COMMANDS = ("start", "pause", "stop", "estop", "clear")


@dataclass(frozen=True)
class CommandMsg:
    """An operator command; ``target`` None means the whole fleet."""

    command: str
    target: str | None = None
    sender: str = "operator"
    seq: int = 0
    stamp_s: float = 0.0


def encode_command(fleet: str, cmd: CommandMsg) -> bytes:
    body = {WIRE_NAMES.get(k, k): v for k, v in asdict(cmd).items()}
    return ENCODER.encode({"schema": SCHEMA_CMD, "fleet": fleet, **body}).encode()


class CommandValidator:
    """Validates command payloads (JSON, schema, fleet, key/target match, known command)."""

    def __init__(self, fleet: str) -> None:
        self.fleet = fleet
        self.rejected: Counter[str] = Counter()

    def _check(self, key: str, payload: bytes) -> CommandMsg:
        data = json_object(bytes(payload))
        if data.get("schema") != SCHEMA_CMD:
            raise Invalid("schema")
        if data.get("fleet") != self.fleet:
            raise Invalid("fleet")
        command, target = data.get("command"), data.get("target")
        if not isinstance(command, str):
            raise Invalid("type")
        if command not in COMMANDS:
            raise Invalid("command")
        if target is not None and not valid_id(target):
            raise Invalid("id")
        if key != cmd_key(self.fleet, target):
            raise Invalid("key")
        try:
            return CommandMsg(
                command=command,
                target=target,
                sender=text(data.get("sender", "")),
                seq=integer(data.get("seq", 0)),
                stamp_s=real(data.get("stamp", 0.0)),
            )
        except KeyError as exc:
            raise Invalid("type") from exc

    def validate(self, key: str, payload: bytes) -> CommandMsg | None:
        """The command, or None (counted under its reason). Never raises."""
        try:
            return self._check(key, payload)
        except Invalid as bad:
            self.rejected[bad.reason] += 1
        except Exception:
            self.rejected["json"] += 1
        return None
