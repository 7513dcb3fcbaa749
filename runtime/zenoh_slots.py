"""The newest state per key for a ZenohBus's deferred subscription, held by zenoh, not by Python.

Each received sample used to run a Python callback on zenoh's receiving thread; at 20,000 junk
messages a second those callbacks alone held the GIL long enough to make the control loop 20–80
ms late (``adacov bench flood``). Here zenoh's own ring buffers (``handlers.RingChannel``, Rust,
no GIL) hold the samples and the loop drains them once per tick: one ring of one sample per pinned
key (a live peer), so a flood on other keys cannot push a peer's newest state out, and one small
ring for every other key, of which at most ``spare_keys`` keys are kept per drain.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from adacov.runtime.bus import LatestPerKey

Held = dict[str, tuple[str, Any, float]]  # key -> (key, payload, arrival time)

#: the ring of the keys that are not pinned: the newest samples of every other key, per drain
SPARE_RING = 32


class RingSlots(LatestPerKey):
    """``LatestPerKey`` whose slots are zenoh subscribers with ring-buffer handlers.

    The arrival time given to each drained sample is the time of the drain before (it arrived
    after that one emptied the rings): never later than its arrival, so after a stalled loop a
    state is judged at least as old as it is. Counters as in LatestPerKey: ``oversize`` (larger
    than ``limit``, never copied out of zenoh), ``overflowed`` (unpinned keys beyond
    ``spare_keys`` in one drain) and ``replaced``; samples the rings themselves overwrote before a
    drain are not counted.
    """

    def __init__(
        self,
        session: Any,
        key_expr: str,
        clock: Callable[[], float],
        spare_keys: int,
        limit: int,
    ) -> None:
        super().__init__(clock, spare_keys)
        self._session, self._limit = session, limit
        self._spare = self._declare(key_expr, SPARE_RING)
        self._own: dict[str, Any] = {}  # pinned key -> its one-sample subscriber
        self._since = clock()  # the last drain
        self._closed = False
        self._drain_lock = threading.Lock()

    def _declare(self, key_expr: str, capacity: int) -> Any:
        import zenoh

        handler: Any = zenoh.handlers.RingChannel(capacity)
        return self._session.declare_subscriber(
            key_expr, handler, allowed_origin=zenoh.Locality.REMOTE
        )

    def _sync(self) -> None:
        """One subscriber per pinned key (declared on the loop's thread, not in zenoh's)."""
        pinned = self.pinned
        for key in pinned - self._own.keys():
            self._own[key] = self._declare(key, 1)
        for key in self._own.keys() - pinned:
            self._own.pop(key).undeclare()

    def drain(self) -> list[tuple[str, Any, float]]:
        with self._drain_lock:
            if self._closed:  # undeclared: nothing is held any more
                return []
            t, self._since = self._since, self.clock()
            self._sync()
            out: Held = {}
            for key, sub in self._own.items():
                sample = sub.try_recv()
                if sample is not None:
                    self._keep(out, key, sample, t)
            self._drain_spare(out, t)
            return list(out.values())

    def _drain_spare(self, out: Held, t: float) -> None:
        spare: set[str] = set()
        while (sample := self._spare.try_recv()) is not None:
            key = str(sample.key_expr)
            if key in self._own:
                continue  # its own ring holds the newest (also matched by the spare ring)
            if key in spare:
                self.replaced += 1
            elif len(spare) >= self.spare_keys:
                self.overflowed += 1
                continue
            spare.add(key)
            self._keep(out, key, sample, t)

    def _keep(self, out: Held, key: str, sample: Any, t: float) -> None:
        if len(sample.payload) > self._limit:
            self.oversize += 1
        else:
            out[key] = (key, sample.payload.to_bytes(), t)

    def undeclare(self) -> None:
        with self._drain_lock:
            self._closed = True
            for sub in [self._spare, *self._own.values()]:
                sub.undeclare()
            self._own = {}
