"""``ZenohBus``: the Bus interface over an Eclipse Zenoh session (docs/protocol.md).

The session's config comes from ``runtime.zenoh_config`` (peer mode, multicast scouting off,
explicit endpoints only; with ``bus.security`` mutual TLS and the fleet's access control).
State puts never block (``CongestionControl.DROP``), commands are reliable (``BLOCK`` at
``INTERACTIVE_HIGH``).
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
from collections import Counter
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
    SourcedCallback,
    Subscription,
    dispatch_deferred,
)
from adacov.runtime.zenoh_config import BusSettings, make_config, zenoh_error_text
from adacov.runtime.zenoh_slots import RingSlots

log = logging.getLogger("adacov.bus")


@dataclass
class _ZSub(Subscription):
    handle: Any
    active: bool = True
    lock: threading.Lock = field(default_factory=threading.Lock)

    def undeclare(self) -> None:
        with self.lock:
            if not self.active:
                return
            self.active = False
        with contextlib.suppress(Exception):  # the session may already be closed
            self.handle.undeclare()


@dataclass
class _ZLatest(_ZSub, LatestSubscription):
    slots: LatestPerKey = field(default_factory=lambda: LatestPerKey(lambda: 0.0))


#: how long ``close`` waits for zenoh: closing a TCP link blocks for up to its hard-coded 10 s
#: SO_LINGER while unsent bytes wait (a peer closing at the same moment, a lossy path); the
#: kernel does not linger on sockets a process exit closes, so exiting then is clean
CLOSE_WAIT_S = 2.0


class ZenohBus(Bus):
    """One zenoh session. Callbacks get ``(key, payload bytes)``; their exceptions are counted.

    Zenoh runs each callback subscriber on its own thread and one slow callback stalls the rest, so
    the callbacks handed in must only validate and swap a dict entry (the Robot's do exactly that).
    The daemon's robot subscribes to its peers ``deferred`` instead and drains them in its loop.
    """

    def __init__(self, settings: BusSettings) -> None:
        self.settings = settings
        self.errors: Counter[str] = Counter()  # callback exceptions and failed puts, by where
        self._stack: contextlib.ExitStack | None = None
        self._session: Any = None
        self._publishers: dict[tuple[str, str], Any] = {}
        self._own_tokens: set[str] = set()
        self._subs: list[_ZSub] = []
        self._deferred: list[tuple[_ZLatest, DeferredCallback]] = []
        self._identities: dict[str, str] = {}  # zid -> certificate CN of its link
        self._cmd_sn = 0
        self._lock = threading.Lock()
        self.close_unfinished = False  # close() gave up waiting: the process exit must end it

    @property
    def session(self) -> Any:
        if self._session is None:
            raise RuntimeError("bus is not open")
        return self._session

    def open(self) -> None:
        if self._session is not None:
            return
        import zenoh

        stack = contextlib.ExitStack()
        self._session = stack.enter_context(zenoh.open(make_config(self.settings)))
        self._stack = stack

    def close(self, wait_s: float = CLOSE_WAIT_S) -> None:
        """Undeclare everything and close the session, waiting at most ``wait_s`` for zenoh;
        past it ``close_unfinished`` is set and the warning logged (the caller then exits)."""
        stack, self._stack = self._stack, None
        if stack is None:
            return
        for sub in self._subs:
            sub.undeclare()
        for pub in self._publishers.values():
            with contextlib.suppress(Exception):
                pub.undeclare()
        self._publishers.clear()
        self._subs.clear()
        self._deferred.clear()
        self._own_tokens.clear()
        self._session = None
        failed: list[BaseException] = []

        def close_session() -> None:
            try:
                self._close_session(stack)
            except BaseException as exc:  # handed to the caller's thread below
                failed.append(exc)

        closer = threading.Thread(target=close_session, name="zenoh-close", daemon=True)
        closer.start()
        closer.join(wait_s)
        if closer.is_alive():
            self.errors["close"] += 1
            self.close_unfinished = True
            log.warning(
                "zenoh session close not finished after %.1f s (a link's close waits out its "
                "10 s SO_LINGER); the process exit ends it",
                wait_s,
            )
            return
        for exc in failed:
            import zenoh

            if not isinstance(exc, zenoh.ZError):
                raise exc
            # e.g. "close operation timed out" under heavy loss: the session is gone either
            # way, and whatever the tool did before closing (a command confirmed) still stands
            self.errors["close"] += 1
            log.warning("zenoh session closed with an error: %s", zenoh_error_text(exc))

    def _close_session(self, stack: contextlib.ExitStack) -> None:
        stack.close()  # leaves the session's ``with``: zenoh closes it and joins its threads

    def zid(self) -> str:
        """This session's own zenoh id."""
        return str(self.session.info.zid())

    def peer_zids(self) -> list[str]:
        """Zenoh ids of the sessions this one has a transport to (peers and routers)."""
        info = self.session.info
        return [str(z) for z in list(info.peers_zid()) + list(info.routers_zid())]

    def _publisher(self, key: str, kind: Kind) -> Any:
        import zenoh

        pub = self._publishers.get((key, kind))
        if pub is None:
            if kind == "state":
                cc, prio = zenoh.CongestionControl.DROP, zenoh.Priority.DATA
            else:
                cc, prio = zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH
            pub = self.session.declare_publisher(
                key,
                encoding=zenoh.Encoding.APPLICATION_JSON,
                congestion_control=cc,
                priority=prio,
                express=kind == "cmd",  # a command is not held back to be batched
            )
            self._publishers[(key, kind)] = pub
        return pub

    def put(self, key: str, payload: bytes, *, kind: Kind = "state") -> None:
        with self._lock:
            pub = self._publisher(key, kind)
        if kind == "cmd":  # the receiver logs who sent it: our zid, then its link's certificate
            import zenoh

            self._cmd_sn += 1
            pub.put(payload, source_info=zenoh.SourceInfo(pub.id, self._cmd_sn))
            return
        pub.put(payload)

    def subscribe_sourced(self, key_expr: str, callback: SourcedCallback) -> Subscription:
        """``callback(key, payload, sender)``: the certificate CN of the link the sending session
        is on, else ``zid <id>`` (claimed by the sender; a relayed sample shows its origin's zid),
        else None. Runs on a Python thread behind zenoh's queue: it may query the admin space."""
        import zenoh

        def deliver(sample: Any) -> None:
            info = sample.source_info
            zid = None if info is None else str(info.source_id.zid)
            callback(str(sample.key_expr), sample.payload.to_bytes(), self.identity_of(zid))

        handler = zenoh.handlers.Callback(self._guard("subscriber", deliver))
        handle = self.session.declare_subscriber(
            key_expr, handler, allowed_origin=zenoh.Locality.REMOTE
        )
        sub = _ZSub(handle)
        self._subs.append(sub)
        return sub

    def identity_of(self, zid: str | None) -> str | None:
        """The CN our session's transport to ``zid`` authenticated (zenoh's admin space shows it
        as the link's ``auth_identifier``), else ``zid <zid>``; cached per zid once known."""
        if zid is None:
            return None
        if zid not in self._identities:
            own = self.session.info.zid()
            expr = f"@/{own}/session/transport/unicast/{zid}/link/*"
            names = set()
            for reply in self.session.get(expr, timeout=1.0):
                with contextlib.suppress(Exception):  # an error reply, a non-JSON payload
                    names.add(json.loads(reply.ok.payload.to_bytes()).get("auth_identifier"))
            names = {n for n in names if n}  # a plain link has no auth identifier
            if len(names) != 1:
                return f"zid {zid}"  # not directly linked (a router relayed it) or no certificate
            self._identities[zid] = str(names.pop())
        return self._identities[zid]

    def _guard(self, where: str, fn: Any) -> Any:
        def run(*args: Any) -> None:
            try:
                fn(*args)
            except Exception:  # a callback must never take a zenoh thread down
                self.errors[where] += 1

        return run

    def subscribe(
        self, key_expr: str, callback: Callback, *, network_thread: bool = False
    ) -> Subscription:
        """``callback(key, payload bytes)`` on a Python thread behind zenoh's queue; a payload
        above ``max_payload_bytes`` is dropped (counted in ``errors["oversize"]``) uncopied.

        ``network_thread``: the callback runs on zenoh's receiving thread itself (zenoh's
        ``Callback(indirect=False)``): for instruments that stamp arrival times; it must only
        append, it holds up the session's reception.
        """
        import zenoh

        limit = self.settings.max_payload_bytes

        def deliver(sample: Any) -> None:
            if len(sample.payload) > limit:
                self.errors["oversize"] += 1
                return
            callback(str(sample.key_expr), sample.payload.to_bytes())

        guarded = self._guard("subscriber", deliver)
        handler = zenoh.handlers.Callback(guarded, indirect=not network_thread)
        handle = self.session.declare_subscriber(
            key_expr, handler, allowed_origin=zenoh.Locality.REMOTE
        )
        sub = _ZSub(handle)
        self._subs.append(sub)
        return sub

    def subscribe_latest(
        self,
        key_expr: str,
        callback: DeferredCallback,
        *,
        clock: Callable[[], float],
        spare_keys: int = DEFAULT_SPARE_KEYS,
    ) -> LatestSubscription:
        """No Python runs per received sample: zenoh's ring buffers hold the newest sample of
        each pinned key and the newest few of the others (``runtime.zenoh_slots``); a stamper
        thread takes them out every ``bus.stamp_interval_ms`` and stamps them, ``dispatch``
        hands them over. An oversized payload (``slots.oversize``) or one on a key beyond the
        spare slots (``slots.overflowed``) is never copied out of zenoh."""
        every_ms = self.settings.stamp_interval_ms
        slots = RingSlots(
            self.session,
            key_expr,
            clock,
            spare_keys,
            self.settings.max_payload_bytes,
            stamp_every_s=every_ms / 1000.0 if every_ms > 0 else None,
        )
        sub = _ZLatest(slots, slots=slots)
        self._deferred.append((sub, callback))
        self._subs.append(sub)
        return sub

    def dispatch(self) -> int:
        return dispatch_deferred(self._deferred, self.errors)

    def declare_token(self, key: str) -> Subscription:
        self._own_tokens.add(key)  # before declaring: a watcher may hear it at once
        handle = self.session.liveliness().declare_token(key)
        sub = _ZSub(handle)
        self._subs.append(sub)
        return sub

    def watch_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Subscription:
        """Current tokens first (``history=True``), then changes; this session's own are skipped."""
        import zenoh

        def on_sample(sample: Any) -> None:
            key = str(sample.key_expr)
            if key in self._own_tokens:
                return
            callback(key, sample.kind == zenoh.SampleKind.PUT)

        handle = self.session.liveliness().declare_subscriber(
            key_expr, self._guard("liveliness", on_sample), history=True
        )
        sub = _ZSub(handle)
        self._subs.append(sub)
        return sub
