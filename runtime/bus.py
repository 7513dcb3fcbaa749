"""The message bus a robot talks over: the ``Bus`` interface and ``LocalBus``, its in-process twin.

``LocalBus`` has the semantics the zenoh bus has (docs/protocol.md): key expressions with ``*``
(one chunk) and ``**`` (any number of chunks), no delivery to the publishing session itself,
liveliness tokens, and optionally latency and loss, all on an injected clock so a simulation stays
lock-step. Like python-can's virtual bus, which hands ``Message`` objects between its buses,
``LocalBus.publish`` hands the message object itself to in-process receivers: nothing is encoded.
"""

from __future__ import annotations

import abc
import functools
import heapq
import itertools
import random
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Literal, Self

Callback = Callable[[str, Any], None]
#: a deferred subscription's callback: (key, payload or message, local arrival time s)
DeferredCallback = Callable[[str, Any, float], None]
LivelinessCallback = Callable[[str, bool], None]
#: (key, payload, sender): who sent it, as the bus can tell (None: it cannot)
SourcedCallback = Callable[[str, bytes, str | None], None]
Kind = Literal["state", "cmd"]
#: keys a deferred subscription holds between two ``dispatch()`` calls besides its pinned ones
#: (a peer's key is pinned while its liveliness token lives): a flood on new keys takes these
#: and never another key's slot
DEFAULT_SPARE_KEYS = 8


@functools.lru_cache(maxsize=8192)  # a fleet matches the same few (expr, key) pairs every tick
def key_matches(expr: str, key: str) -> bool:
    """Zenoh key-expression matching: ``*`` is exactly one chunk, ``**`` zero or more chunks."""
    return _match(expr.split("/"), key.split("/"))


def _match(pat: list[str], chunks: list[str]) -> bool:
    if not pat:
        return not chunks
    head, rest = pat[0], pat[1:]
    if head == "**":
        return any(_match(rest, chunks[i:]) for i in range(len(chunks) + 1))
    if not chunks:
        return False
    if head == "*" or head == chunks[0]:
        return _match(rest, chunks[1:])
    return False


class Subscription(abc.ABC):
    """A declared subscriber or token; ``undeclare()`` is idempotent."""

    @abc.abstractmethod
    def undeclare(self) -> None: ...


class LatestPerKey:
    """The newest sample per key since the last ``drain()``, with its arrival time.

    Keys in ``pinned`` always have a slot; at most ``spare_keys`` other keys are held per drain
    and samples of further keys are dropped and counted in ``overflowed``, so a flood on made-up
    keys can never push a pinned key out. ``offer`` runs on a network thread: a clock read and a
    dict store under a lock, nothing else. A superseded sample is counted in ``replaced``, one
    dropped by the bus for its size in ``oversize``.
    """

    def __init__(self, clock: Callable[[], float], spare_keys: int = DEFAULT_SPARE_KEYS) -> None:
        self.clock = clock
        self.spare_keys = spare_keys
        self.pinned: frozenset[str] = frozenset()
        self.overflowed = 0
        self.replaced = 0
        self.oversize = 0
        self._slots: dict[str, tuple[str, Any, float]] = {}
        self._spare_used = 0
        self._lock = threading.Lock()

    def admits(self, key: str) -> bool:
        """Whether a sample on ``key`` would be kept (checked before copying its payload)."""
        return key in self.pinned or key in self._slots or self._spare_used < self.spare_keys

    def offer(self, key: str, data: Any) -> None:
        t = self.clock()
        with self._lock:
            if key in self._slots:
                self.replaced += 1
            elif key not in self.pinned:
                if self._spare_used >= self.spare_keys:
                    self.overflowed += 1
                    return
                self._spare_used += 1
            self._slots[key] = (key, data, t)

    def count_overflow(self) -> None:
        with self._lock:
            self.overflowed += 1

    def count_oversize(self) -> None:
        with self._lock:
            self.oversize += 1

    def drain(self) -> list[tuple[str, Any, float]]:
        with self._lock:
            slots, self._slots, self._spare_used = self._slots, {}, 0
        return list(slots.values())

    def pin(self, key: str) -> None:
        with self._lock:
            self.pinned = self.pinned | {key}

    def unpin(self, key: str) -> None:
        with self._lock:
            self.pinned = self.pinned - {key}


class LatestSubscription(Subscription):
    """A deferred subscription (``Bus.subscribe_latest``): its ``slots`` and ``undeclare()``."""

    slots: LatestPerKey


class Bus(abc.ABC):
    """What a robot needs from the network. Callbacks run on the bus's threads: keep them short."""

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    @abc.abstractmethod
    def put(self, key: str, payload: bytes, *, kind: Kind = "state") -> None:
        """Publish. ``state`` never blocks and may be dropped; ``cmd`` is reliable."""

    def publish(self, key: str, msg: Any, encode: Callable[[Any], bytes]) -> None:
        """Publish a state message: ``encode(msg)`` over a network; LocalBus hands ``msg`` over."""
        self.put(key, encode(msg), kind="state")

    @abc.abstractmethod
    def subscribe(self, key_expr: str, callback: Callback) -> Subscription:
        """Receive (key, payload) of every put by *another* session matching ``key_expr``
        (on LocalBus, the message object of a ``publish``)."""

    @abc.abstractmethod
    def subscribe_latest(
        self,
        key_expr: str,
        callback: DeferredCallback,
        *,
        clock: Callable[[], float],
        spare_keys: int = DEFAULT_SPARE_KEYS,
    ) -> LatestSubscription:
        """A deferred subscription: the newest sample per key waits, stamped by ``clock`` when
        it arrives, until ``dispatch()`` runs ``callback(key, data, arrival_s)`` on the caller's
        thread (a control loop draining its peers once per tick)."""

    def subscribe_sourced(self, key_expr: str, callback: SourcedCallback) -> Subscription:
        """Like ``subscribe`` with the sender's identity; a bus that has none passes None."""
        return self.subscribe(key_expr, lambda key, payload: callback(key, payload, None))

    def dispatch(self) -> int:
        """Run the deferred subscriptions' callbacks for the samples held so far, on this
        thread; returns how many."""
        return 0

    @abc.abstractmethod
    def declare_token(self, key: str) -> Subscription:
        """Announce liveliness under ``key`` until undeclared or the session ends."""

    @abc.abstractmethod
    def watch_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Subscription:
        """``callback(key, alive)`` for tokens matching ``key_expr``, current ones first."""

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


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
        done = 0
        for sub, callback in self._deferred:
            for key, data, t in sub.slots.drain():
                if sub.active:
                    callback(key, data, t)
                    done += 1
        return done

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
