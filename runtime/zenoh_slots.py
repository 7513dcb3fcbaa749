"""The newest state per key for a ZenohBus's deferred subscription, held by zenoh, not by Python.

Each received sample used to run a Python callback on zenoh's receiving thread; at 20,000 junk
messages a second those callbacks alone held the GIL long enough to make the control loop 20–80
ms late (``adacov bench flood``). Here zenoh's own ring buffers (``handlers.RingChannel``, Rust,
no GIL) hold the samples: one ring of one sample per pinned key (a live peer), so a flood on other
keys cannot push a peer's newest state out, and one small ring for every other key, of which at
most ``spare_keys`` keys are kept per drain. A stamper thread takes the samples out every
``stamp_every_s`` (``bus.stamp_interval_ms``) and stamps them, so a state's age is judged from its
arrival, not from the loop's drain; the loop drains what the stamper holds once per tick.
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

    A sample is stamped with the time of the pass (a stamper pass or a drain) before the one
    that took it out of its ring: it arrived after that pass emptied the rings, so the stamp is
    at most one pass interval before its arrival and never after it (a stalled process judges
    a state at least as old as it is). The stamper takes only pinned keys' samples; the spare
    ring (keys with no live token) is emptied by the drains, so a flood there costs the stamper
    nothing. Counters as in LatestPerKey: ``oversize`` (larger than
    ``limit``, never copied out of zenoh), ``overflowed`` (unpinned keys beyond ``spare_keys``
    in one drain) and ``replaced`` (taken, then superseded before the drain); samples the rings
    themselves overwrote are not counted. ``stamp_every_s`` None: no thread, samples are taken
    at each drain only (and by whoever calls ``collect``).
    """

    def __init__(
        self,
        session: Any,
        key_expr: str,
        clock: Callable[[], float],
        spare_keys: int,
        limit: int,
        stamp_every_s: float | None = None,
    ) -> None:
        super().__init__(clock, spare_keys)
        self._session, self._limit = session, limit
        self._spare = self._declare(key_expr, SPARE_RING)
        self._own: dict[str, Any] = {}  # pinned key -> its one-sample subscriber
        self._since = clock()  # the last pass
        self._held: Held = {}  # taken since the last drain, stamped
        self._held_spare: set[str] = set()  # unpinned keys among them
        self._closed = False
        self._drain_lock = threading.Lock()
        self.passes = 0  # collect passes so far (the stamper's and the drains')
        self._stop = threading.Event()
        self._stamper: threading.Thread | None = None
        if stamp_every_s is not None:
            self._stamper = threading.Thread(
                target=self._stamp_loop, args=(stamp_every_s,), name="adacov-stamper", daemon=True
            )
            self._stamper.start()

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
            self._held.pop(key, None)

    def held_count(self) -> int:
        """Samples taken and stamped, waiting for the next drain."""
        return len(self.held_keys())

    def held_keys(self) -> list[str]:
        with self._drain_lock:
            return list(self._held)

    def _stamp_loop(self, every_s: float) -> None:
        while not self._stop.wait(every_s):
            self.collect()

    def collect(self) -> int:
        """One stamper pass over the pinned keys' rings (a live peer's, one sample each: its cost
        is bounded by the peers, whatever floods the other keys); returns how many it took."""
        with self._drain_lock:
            return 0 if self._closed else self._collect(spare=False)

    def _collect(self, *, spare: bool) -> int:
        t, self._since = self._since, self.clock()
        self.passes += 1
        taken = 0
        for key, sub in self._own.items():
            sample = sub.try_recv()
            if sample is not None:
                taken += self._keep(key, sample, t)
        return taken + (self._collect_spare(t) if spare else 0)

    def drain(self) -> list[tuple[str, Any, float]]:
        with self._drain_lock:
            if self._closed:  # undeclared: nothing is held any more
                return []
            self._sync()
            self._collect(spare=True)
            out, self._held, self._held_spare = self._held, {}, set()
            return list(out.values())

    def _collect_spare(self, t: float) -> int:
        taken = 0
        while (sample := self._spare.try_recv()) is not None:
            key = str(sample.key_expr)
            if key in self._own:
                continue  # its own ring holds the newest (also matched by the spare ring)
            if key not in self._held_spare:
                if len(self._held_spare) >= self.spare_keys:
                    self.overflowed += 1
                    continue
                self._held_spare.add(key)
            taken += self._keep(key, sample, t)
        return taken

    def _keep(self, key: str, sample: Any, t: float) -> int:
        if len(sample.payload) > self._limit:
            self.oversize += 1
            return 0
        if key in self._held:
            self.replaced += 1
        self._held[key] = (key, sample.payload.to_bytes(), t)
        return 1

    def undeclare(self) -> None:
        self._stop.set()
        if self._stamper is not None and self._stamper is not threading.current_thread():
            self._stamper.join(timeout=1.0)
        with self._drain_lock:
            self._closed = True
            self._held, self._held_spare = {}, set()
            for sub in [self._spare, *self._own.values()]:
                sub.undeclare()
            self._own = {}
