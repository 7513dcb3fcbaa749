"""A fleet observer: one bus session feeding one ``FleetView`` with every state and liveness event.

The one observer of the tools: ``adacov monitor`` and ``adacov fleet`` (table, command replies),
``adacov demo`` (live table, trace), ``adacov bench fleet`` (latency) and the integration tests
(waiting on events with deadlines). Callbacks only validate and record under the view's lock.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from adacov.runtime.messages import StateMsg, alive_expr, state_expr
from adacov.tools.ops.view import FleetView


def poll(condition: Callable[[], object], timeout_s: float, step_s: float = 0.02) -> bool:
    """True as soon as ``condition()`` is truthy, False at the deadline (no fixed sleeps)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if condition():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(step_s)


def attach(view: FleetView, bus: Any, fleet: str) -> list[Any]:
    """Subscribe ``view`` to the fleet's states and liveliness on ``bus``; returns the handles."""
    return [
        bus.subscribe(state_expr(fleet), lambda k, p: view.on_state(k, p)),
        bus.watch_liveliness(alive_expr(fleet), view.on_liveliness),
    ]


class Observer:
    """Owns ``bus`` (opened and closed here) and a ``FleetView`` on the monotonic clock.

    ``m`` fixes the parameter count when no ``view`` is given; ``keep`` records every valid
    state as (receive monotonic time, receive wall time, StateMsg) for ``since``.
    """

    def __init__(
        self,
        bus: Any,
        fleet: str,
        m: int | None = None,
        *,
        keep: bool = True,
        view: FleetView | None = None,
    ) -> None:
        self.bus = bus
        self.fleet = fleet
        self.view = view or FleetView(fleet, clock=time.monotonic, m=m, keep=keep)
        self._handles: list[Any] = []

    def open(self) -> Observer:
        self.bus.open()
        self._handles = attach(self.view, self.bus, self.fleet)
        return self

    def close(self) -> None:
        for h in self._handles:
            h.undeclare()
        self._handles = []
        self.bus.close()

    def __enter__(self) -> Observer:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def alive(self) -> dict[str, bool]:
        """Robot -> liveliness token present (robots with a liveliness event so far)."""
        return self.view.tokens()

    def rejected(self) -> dict[str, int]:
        """States this observer dropped, by reason."""
        return self.view.snapshot().rejected

    def fresh(self, max_age_s: float = 1.0) -> dict[str, StateMsg]:
        return self.view.fresh(max_age_s)

    def since(self, t0: float) -> list[tuple[float, float, StateMsg]]:
        return self.view.since(t0)

    def wait_for(
        self,
        predicate: Callable[[dict[str, StateMsg]], bool],
        timeout_s: float,
        *,
        max_age_s: float = 1.0,
        poll_s: float = 0.02,
    ) -> dict[str, StateMsg] | None:
        """Poll ``predicate(fresh states)`` until true (returns them) or the deadline (None)."""
        found: list[dict[str, StateMsg]] = []

        def check() -> bool:
            fresh = self.fresh(max_age_s)
            if predicate(fresh):
                found.append(fresh)
                return True
            return False

        return found[0] if poll(check, timeout_s, poll_s) else None
