"""``LocalBus``, the in-process twin of the zenoh bus, and ``LocalHub``, the medium it delivers on.

``LocalBus`` has the semantics the zenoh bus has (docs/protocol.md): key expressions with ``*``
(one chunk) and ``**`` (any number of chunks), no delivery to the publishing session itself,
liveliness tokens, and optionally latency and loss, all on an injected clock so a simulation stays
lock-step. Like python-can's virtual bus, which hands ``Message`` objects between its buses,
``LocalBus.publish`` hands the message object itself to in-process receivers: nothing is encoded.
"""

from __future__ import annotations

import heapq
import itertools
import random
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from adacov.runtime.bus import (
    DEFAULT_SPARE_KEYS,
    Bus,
    Callback,
    DeferredCallback,
    Kind,
    LatestPerKey,
    LatestSubscription,
    LivelinessCallback,
    Subscription,
    dispatch_deferred,
    key_matches,
)


@dataclass
class _Sub(Subscription):
    owner: LocalBus
    key_expr: str
    callback: Callable[..., None]
    liveliness: bool = False
    active: bool = True

    def undeclare(self) -> None:
        if self.active:
            self.active = False
            self.owner.hub._subscriptions_changed()


@dataclass
class _LatestSub(_Sub, LatestSubscription):
    slots: LatestPerKey = field(default_factory=lambda: LatestPerKey(lambda: 0.0))


@dataclass
class _Token(Subscription):
    owner: LocalBus
    key: str
    active: bool = True

    def undeclare(self) -> None:
        if self.active:
            self.active = False
            self.owner.hub._token_changed(self.owner, self.key, False)


@dataclass(order=True)
class _Pending:
    due: float
    order: int
    target: _Sub = field(compare=False)
    key: str = field(compare=False)
    payload: Any = field(compare=False)  # bytes, or the message object of a publish


class LocalHub:
    """The shared medium of a set of LocalBus sessions (one per simulated robot or tool).

    ``latency_s`` and ``loss`` apply to ``state`` puts; commands are reliable. With latency the
    message is queued and delivered by ``pump()`` once the injected clock has passed its due time.
    """

    def __init__(
        self,
        *,
        clock: Callable[[], float] | None = None,
        latency_s: float = 0.0,
        loss: float = 0.0,
        seed: int = 0,
    ) -> None:
        if latency_s < 0 or not 0.0 <= loss < 1.0:
            raise ValueError("latency_s must be >= 0 and loss in [0, 1)")
        self.clock = clock or (lambda: 0.0)
        self.latency_s = latency_s
        self.loss = loss
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._sessions: list[LocalBus] = []
        self._queue: list[_Pending] = []
        self._order = itertools.count()
        self.sent = 0
        self.lost = 0
        # (sender, key, liveliness) -> receivers: a fleet puts the same keys every tick, and
        # matching them against every subscription cost more than delivering the messages
        self._routes: dict[tuple[int, str, bool], list[_Sub]] = {}

    def _subscriptions_changed(self) -> None:
        with self._lock:
            self._routes = {}

    def _attach(self, bus: LocalBus) -> None:
        with self._lock:
            self._sessions.append(bus)
            self._routes = {}

    def _detach(self, bus: LocalBus) -> None:
        with self._lock:
            for tok in list(bus._tokens):
                tok.undeclare()
            if bus in self._sessions:
                self._sessions.remove(bus)
            self._routes = {}

    def _targets(self, sender: LocalBus, key: str, liveliness: bool) -> list[_Sub]:
        route = (id(sender), key, liveliness)
        with self._lock:
            hit = self._routes.get(route)
            if hit is not None:
                return hit
            targets = [
                s
                for bus in self._sessions
                if bus is not sender
                for s in bus._subs
                if s.active and s.liveliness == liveliness and key_matches(s.key_expr, key)
            ]
            self._routes[route] = targets
            return targets

    def _put(self, sender: LocalBus, key: str, payload: Any, kind: Kind) -> None:
        targets = self._targets(sender, key, liveliness=False)
        if kind != "state" or not (self.loss or self.latency_s > 0):  # the lock-step fast path
            self.sent += len(targets)
            for target in targets:
                target.callback(key, payload)
            return
        for target in targets:
            self.sent += 1
            if kind == "state" and self.loss and self._rng.random() < self.loss:
                self.lost += 1
                continue
            if kind == "state" and self.latency_s > 0:
                due = self.clock() + self.latency_s
                with self._lock:
                    item = _Pending(due, next(self._order), target, key, payload)
                    heapq.heappush(self._queue, item)
            else:
                target.callback(key, payload)

    def pump(self) -> int:
        """Deliver every queued message whose due time has come; returns how many."""
        now = self.clock()
        ready = []
        with self._lock:
            while self._queue and self._queue[0].due <= now:
                ready.append(heapq.heappop(self._queue))
        for item in ready:
            if item.target.active:
                item.target.callback(item.key, item.payload)
        return len(ready)

    def _token_changed(self, sender: LocalBus, key: str, alive: bool) -> None:
        for target in self._targets(sender, key, liveliness=True):
            target.callback(key, alive)

    def _live_tokens(self, viewer: LocalBus, key_expr: str) -> list[str]:
        with self._lock:
            return [
                t.key
                for bus in self._sessions
                if bus is not viewer
                for t in bus._tokens
                if t.active and key_matches(key_expr, t.key)
            ]


class LocalBus(Bus):
    """One session on a LocalHub. Same contract as the zenoh bus, in one process."""

    def __init__(self, hub: LocalHub) -> None:
        self.hub = hub
        self._subs: list[_Sub] = []
        self._tokens: list[_Token] = []
        self._deferred: list[tuple[_LatestSub, DeferredCallback]] = []
        self._open = False

    def open(self) -> None:
        if not self._open:
            self._open = True
            self.hub._attach(self)

    def close(self) -> None:
        if self._open:
            self._open = False
            self.hub._detach(self)
            for s in self._subs:
                s.undeclare()
            self._deferred.clear()

    def _require_open(self) -> None:
        if not self._open:
            raise RuntimeError("bus is not open")

    def put(self, key: str, payload: bytes, *, kind: Kind = "state") -> None:
        self._require_open()
        self.hub._put(self, key, payload, kind)

    def publish(self, key: str, msg: Any, encode: Callable[[Any], bytes]) -> None:
        """The message object itself goes to the receivers (frozen: safe to share)."""
        self._require_open()
        self.hub._put(self, key, msg, "state")

    def subscribe(self, key_expr: str, callback: Callback) -> Subscription:
        self._require_open()
        sub = _Sub(self, key_expr, callback)
        self._subs.append(sub)
        self.hub._subscriptions_changed()
        return sub

    def subscribe_latest(
        self,
        key_expr: str,
        callback: DeferredCallback,
        *,
        clock: Callable[[], float],
        spare_keys: int = DEFAULT_SPARE_KEYS,
    ) -> LatestSubscription:
        self._require_open()
        slots = LatestPerKey(clock, spare_keys)
        sub = _LatestSub(self, key_expr, slots.offer, slots=slots)
        self._subs.append(sub)
        self._deferred.append((sub, callback))
        self.hub._subscriptions_changed()
        return sub

    def dispatch(self) -> int:
        return dispatch_deferred(self._deferred)  # a simulated robot's bug surfaces here

    def declare_token(self, key: str) -> Subscription:
        self._require_open()
        tok = _Token(self, key)
        self._tokens.append(tok)
        self.hub._token_changed(self, key, True)
        return tok

    def watch_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Subscription:
        self._require_open()
        sub = _Sub(self, key_expr, callback, liveliness=True)
        self._subs.append(sub)
        self.hub._subscriptions_changed()
        for key in self.hub._live_tokens(self, key_expr):
            callback(key, True)
        return sub
