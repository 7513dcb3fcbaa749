"""Is this daemon alone on the bus? A failed TLS handshake shows only as a session with no peers.

``IsolationWatch`` turns "no zenoh transport for ``bus.isolated_after_s`` although the config
names peers" into a flag (STATUS, the state's ``isolated``) and one log line per edge.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

log = logging.getLogger("adacov.bus")


class IsolationWatch:
    """Samples the transport count at most every ``every_s``; isolated once it has been zero
    for ``after_s`` while peers are expected (a lone robot configured alone is never isolated)."""

    def __init__(
        self,
        count: Callable[[], int],
        *,
        after_s: float,
        expects_peers: bool,
        start: float,
        every_s: float = 1.0,
    ) -> None:
        self.count, self.after_s, self.expects_peers = count, after_s, expects_peers
        self.every_s = every_s
        self.alone_since: float | None = start  # no transport yet at start-up
        self.isolated = False
        self._next = start

    def update(self, now: float) -> bool:
        if not self.expects_peers or now < self._next:
            return self.isolated
        self._next = now + self.every_s
        try:
            n = self.count()
        except Exception:  # a closing session: keep the last verdict
            return self.isolated
        if n > 0:
            self.alone_since = None
        elif self.alone_since is None:
            self.alone_since = now
        self._set(self.alone_since is not None and now - self.alone_since >= self.after_s, now)
        return self.isolated

    def _set(self, isolated: bool, now: float) -> None:
        if isolated and not self.isolated:
            log.error(
                "no peer on the bus for %.0f s although the config names some: check the "
                "endpoints, and with bus.security the certificates (`adacov certs check`) — a "
                "refused TLS handshake looks exactly like this",
                now - (self.alone_since or now),
            )
        elif self.isolated and not isolated:
            log.info("bus peers are back")
        self.isolated = isolated


def isolation_watch(bus: Any, settings: Any, now: float) -> IsolationWatch:
    """The watch of a daemon's ZenohBus: peers are expected when ``settings`` (BusSettings)
    connects somewhere or its security roster names other robots."""
    sec = settings.security
    others = sec is not None and len(sec.robots) > 1
    return IsolationWatch(
        lambda: len(bus.peer_zids()),
        after_s=settings.isolated_after_s,
        expects_peers=bool(settings.connect) or others,
        start=now,
    )
