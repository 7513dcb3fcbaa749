"""sd_notify with the standard library: READY, WATCHDOG, STATUS, STOPPING to ``$NOTIFY_SOCKET``.

The protocol is one datagram of ``KEY=value`` lines to a unix socket; a leading ``@`` in the path
means the Linux abstract namespace. Without ``$NOTIFY_SOCKET`` (not under systemd) it does nothing.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable, Mapping


def watchdog_interval_s(env: Mapping[str, str] | None = None) -> float | None:
    """Half of ``$WATCHDOG_USEC`` (systemd's advice), if the watchdog is meant for this process."""
    env = os.environ if env is None else env
    usec = env.get("WATCHDOG_USEC")
    pid = env.get("WATCHDOG_PID")
    if not usec or (pid and pid.isdigit() and int(pid) != os.getpid()):
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    return value / 2e6 if value > 0 else None


class Notifier:
    """Sends notifications; errors are counted, never raised (systemd may be gone at shutdown)."""

    def __init__(
        self,
        address: str | None = None,
        *,
        watchdog_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.address = os.environ.get("NOTIFY_SOCKET") if address is None else address
        self.watchdog_s = watchdog_s
        self.clock = clock
        self.errors = 0
        self.sent = 0
        self._last_watchdog: float | None = None
        self._last_status = ""
        self._sock: socket.socket | None = None

    @classmethod
    def from_env(cls, clock: Callable[[], float] = time.monotonic) -> Notifier:
        return cls(watchdog_s=watchdog_interval_s(), clock=clock)

    @property
    def enabled(self) -> bool:
        return bool(self.address)

    def _target(self) -> str | bytes:
        assert self.address
        if self.address.startswith("@"):
            return b"\0" + self.address[1:].encode()
        return self.address

    def send(self, *lines: str) -> bool:
        """One datagram with the given ``KEY=value`` lines; True when it was sent."""
        if not self.enabled:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto("\n".join(lines).encode(), self._target())
        except OSError:
            self.errors += 1
            return False
        self.sent += 1
        return True

    def ready(self, status: str = "") -> bool:
        lines = ["READY=1", f"MAINPID={os.getpid()}"]
        if status:
            lines.append(f"STATUS={status}")
            self._last_status = status
        return self.send(*lines)

    def status(self, text: str) -> bool:
        """STATUS=, sent only when the text changed (the loop calls this every tick)."""
        if text == self._last_status:
            return False
        self._last_status = text
        return self.send(f"STATUS={text}")

    def watchdog(self, now: float | None = None) -> bool:
        """WATCHDOG=1, at most once per ``watchdog_s``; never when systemd set no watchdog."""
        if self.watchdog_s is None:
            return False
        now = self.clock() if now is None else now
        last = self._last_watchdog
        if last is not None and now - last < self.watchdog_s:
            return False
        self._last_watchdog = now
        return self.send("WATCHDOG=1")

    def stopping(self, status: str = "") -> bool:
        lines = ["STOPPING=1"] + ([f"STATUS={status}"] if status else [])
        return self.send(*lines)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
