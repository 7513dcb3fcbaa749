"""The message bus a robot talks over: the ``Bus`` interface, zenoh's key matching and the
newest-sample-per-key slots of a deferred subscription (docs/protocol.md).

Two implementations: ``runtime.zenoh_bus.ZenohBus`` and its in-process twin
``runtime.local_bus.LocalBus``.
"""

from __future__ import annotations

import abc
import functools
import threading
from collections import Counter
from collections.abc import Callable, Iterable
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
    active: bool


def dispatch_deferred(
    deferred: Iterable[tuple[LatestSubscription, DeferredCallback]],
    errors: Counter[str] | None = None,
) -> int:
    """Hand each deferred subscription's held samples (the newest per key, with its arrival
    time) to its callback on this thread; returns how many ran. Samples of an undeclared one are
    dropped. A callback's exception is counted in ``errors["subscriber"]``, never raised into the
    loop; without ``errors`` (the in-process simulator) it is raised."""
    done = 0
    for sub, callback in deferred:
        for key, data, t in sub.slots.drain():
            if not sub.active:
                break
            try:
                callback(key, data, t)
            except Exception:
                if errors is None:
                    raise
                errors["subscriber"] += 1
            done += 1
    return done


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
