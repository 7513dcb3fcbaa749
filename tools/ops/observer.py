"""An observer of a fleet: one zenoh session recording every state message with its receive time.

Used by ``adacov demo`` (live table, trace), ``adacov bench fleet`` (latency) and the integration
tests (polling with deadlines). Callbacks only validate and append under a lock.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from adacov.runtime.messages import StateMsg, StateValidator, alive_expr, robot_of, state_expr

_UNBOUNDED = (-1e9, -1e9, 1e9, 1e9)


def poll(condition: Callable[[], object], timeout_s: float, step_s: float = 0.02) -> bool:
    """True as soon as ``condition()`` is truthy, False at the deadline (no fixed sleeps)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if condition():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(step_s)


class Observer:
    """Records ``(recv monotonic time, recv wall time, StateMsg)`` for every valid state."""

    def __init__(self, bus: Any, fleet: str, m: int, *, keep: bool = True) -> None:
        self.bus = bus
        self.fleet = fleet
        self.keep = keep
        self.validator = StateValidator(fleet, m, _UNBOUNDED, 0.0, fingerprint=None)
        self.states: list[tuple[float, float, StateMsg]] = []
        self.latest: dict[str, tuple[float, StateMsg]] = {}
        self.alive: dict[str, bool] = {}
        self.alive_changes: list[tuple[float, str, bool]] = []
        self._lock = threading.Lock()
        self._handles: list[Any] = []

    def open(self) -> Observer:
        self.bus.open()
        self._handles = [
            self.bus.subscribe(state_expr(self.fleet), self._on_state),
            self.bus.watch_liveliness(alive_expr(self.fleet), self._on_alive),
        ]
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

    def _on_state(self, key: str, payload: bytes) -> None:
        now, wall = time.monotonic(), time.time()
        with self._lock:
            msg = self.validator.validate(key, payload)
            if msg is None:
                return
            if self.keep:
                self.states.append((now, wall, msg))
            self.latest[msg.robot] = (now, msg)

    def _on_alive(self, key: str, alive: bool) -> None:
        robot = robot_of(key)
        with self._lock:
            self.validator.forget(robot)  # a restarted daemon counts its seq from 1 again
            self.alive[robot] = alive
            self.alive_changes.append((time.monotonic(), robot, alive))

    def snapshot(self) -> dict[str, tuple[float, StateMsg]]:
        with self._lock:
            return dict(self.latest)

    def fresh(self, max_age_s: float = 1.0) -> dict[str, StateMsg]:
        """The newest state of every robot heard from within ``max_age_s``."""
        now = time.monotonic()
        return {r: m for r, (t, m) in self.snapshot().items() if now - t <= max_age_s}

    def since(self, t0: float) -> list[tuple[float, float, StateMsg]]:
        with self._lock:
            return [s for s in self.states if s[0] >= t0]

    def wait_for(
        self,
        predicate: Callable[[dict[str, StateMsg]], bool],
        timeout_s: float,
        *,
        max_age_s: float = 1.0,
        poll_s: float = 0.02,
    ) -> dict[str, StateMsg] | None:
        """Poll ``predicate(fresh states)`` until true (returns them) or the deadline (None)."""
        deadline = time.monotonic() + timeout_s
        while True:
            fresh = self.fresh(max_age_s)
            if predicate(fresh):
                return fresh
            if time.monotonic() >= deadline:
                return None
            time.sleep(poll_s)
