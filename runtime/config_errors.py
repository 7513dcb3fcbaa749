"""``ConfigError`` and key paths: every config error is one line that starts with its key path.

Messages are folded onto one line and cut to ``MAX_MESSAGE`` characters, so a value of a
megabyte or with newlines in it (a pasted file, a binary key) still prints as one short line.
"""

from __future__ import annotations

#: longest message printed after ``config error:`` (a value's repr is cut, not the key path)
MAX_MESSAGE = 400


def one_line(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` with every run of whitespace (newlines too) as one space, cut to ``limit``."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


class ConfigError(ValueError):
    """A config value is missing, unknown or out of range; the message names the key path."""

    def __init__(self, path: str, message: str) -> None:
        self.path = one_line(path, 200)
        self.message = one_line(message)
        super().__init__(f"{self.path}: {self.message}" if self.path else self.message)


def join(path: str, key: str | int) -> str:
    """Dotted key path: ``join('base', 'port') == 'base.port'``; list items as ``[i]``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key
