"""The peer table: each peer's newest accepted state, judged by this robot's receive time.

States arrive on a bus thread (or, deferred, on the loop's thread); the table validates them,
keeps the newest per robot under one lock and hands the tick the fresh ones as core ``Peer``s.
Freshness is judged by the receiver's clock, never by the sender's stamp (docs/protocol.md).
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable, Iterable
from typing import Any

from adacov.runtime.coverage.params import CoverageParams
from adacov.runtime.coverage.tick import Peer
from adacov.runtime.messages import StateMsg
from adacov.runtime.validation import MAX_TRACKED, StateLimits, StateValidator

#: a received pose may lie this far (relative to the region's size) outside the region
BOUNDS_MARGIN_REL = 0.1
#: a peer's base may be this much faster than this robot's limits (fleets may mix bases: the
#: config fingerprint leaves the speed limits out), no more
PEER_SPEED_SLACK = 2.0


#: a state of a robot whose liveliness token went is ignored this long (its daemon died: states
#: still in flight arrive within milliseconds); a robot that keeps sending past it is alive, and
#: its token's return was lost or overtaken by the old session's removal (a thawed or reconnected
#: daemon: zenoh may report the new token before the old one's end), so it is a peer again
GONE_GRACE_S = 2.0

#: where an in-process message keeps its Peer: built by its first receiver, shared by the rest
_PEER = "_as_peer"


def peer_of(msg: StateMsg) -> Peer:
    """A peer's accepted state as the coverage tick's ``Peer``: its position and a_hat, read-only
    (the wire types stay out of the core; this is the one place they meet). Built once per
    message: the n - 1 in-process receivers of one message (LocalBus hands the frozen object
    over) share it, as they share ``a_hat_array``; the Peer is immutable and its arrays too."""
    peer = msg.__dict__.get(_PEER)
    if peer is None:
        peer = msg.__dict__[_PEER] = Peer.from_xy(msg.pose[0], msg.pose[1], msg.a_hat_array)
    return peer


def received_limits(params: CoverageParams) -> StateLimits:
    """The physical bounds of a peer's state: the region's box plus ``BOUNDS_MARGIN_REL`` of its
    size, estimates in [beta, a_max], speeds up to ``PEER_SPEED_SLACK`` times this robot's."""
    xmin, ymin, xmax, ymax = params.region.bounds
    margin = BOUNDS_MARGIN_REL * max(xmax - xmin, ymax - ymin)
    return _interned(
        StateLimits(
            m=params.basis.m,
            box=(xmin - margin, ymin - margin, xmax + margin, ymax + margin),
            a_min=params.beta,
            a_max=params.a_max,
            v_max_m_s=PEER_SPEED_SLACK * params.v_max_m_s,
            omega_max_rad_s=PEER_SPEED_SLACK * params.omega_max_rad_s,
        )
    )


@functools.lru_cache(maxsize=64)
def _interned(limits: StateLimits) -> StateLimits:
    """One object per distinct limits: a message checked by one in-process receiver is known
    checked by the others by identity (``StateValidator``), without comparing field by field."""
    return limits


def peer_validator(
    fleet: str, params: CoverageParams, fingerprint: str, max_payload_bytes: int, seq_window: int
) -> StateValidator:
    """The validator of a robot's received states: its fleet, region, basis and coverage
    fingerprint, the physical bounds of ``received_limits`` and the bus's size and seq limits."""
    return StateValidator(
        fleet,
        params.basis.m,
        params.region.bounds,
        fingerprint=fingerprint,
        limits=received_limits(params),
        max_payload_bytes=max_payload_bytes,
        seq_window=seq_window,
    )


class PeerTable:
    """Peers' newest accepted states; a peer is used while its newest state is younger than
    ``stale_after_s`` on ``clock``, or, while its liveliness token lives, younger than
    ``hold_s`` (its last state with its age: a transport stall is not a topology change). A
    peer whose liveliness token went away is ``gone`` until the token is back: a state of its
    still queued must not bring it back, for ``GONE_GRACE_S``; one still sending after that
    is back (counted in ``revived``): a lost token event must not lock a live robot out."""

    def __init__(
        self,
        robot_id: str,
        validator: StateValidator,
        stale_after_s: float,
        clock: Callable[[], float],
        hold_s: float | None = None,
    ) -> None:
        self.robot_id, self.validator = robot_id, validator
        self.stale_after_s, self.clock = stale_after_s, clock
        self.hold_s = stale_after_s if hold_s is None else max(hold_s, stale_after_s)
        self.peers_seen = False
        self.dropped_gone = 0
        self.revived = 0  # robots taken back by their states after their token went
        self.held = 0  # peers of the last fresh() older than stale_after_s, kept by their token
        self._gone: dict[str, float] = {}  # robot -> when its token went (this robot's clock)
        self._alive: set[str] = set()  # robots whose liveliness token lives
        # robot -> (local receive time, newest accepted state)
        self._held: dict[str, tuple[float, StateMsg]] = {}
        # the same robots in the same order: the receive time alone, and the tick's Peer of
        # the newest state (fresh() copies it whole while no peer is older than stale_after_s)
        self._times: dict[str, float] = {}
        self._as_peer: dict[str, Peer] = {}
        self._lock = threading.Lock()

    # -- bus callbacks: validate and swap a dict entry under the lock, nothing else ----------
    def on_state(self, key: str, data: Any, received_s: float | None = None) -> None:
        """A peer's state (payload bytes, or the message LocalBus hands over) and its arrival
        time on this robot's clock (now, when delivered as it arrives)."""
        t = self.clock() if received_s is None else received_s
        with self._lock:
            msg = self.validator.validate(key, data)
            if msg is None:
                return
            if msg.robot == self.robot_id:  # another daemon claims our id: never our peer
                self.validator.rejected["id"] += 1
                return
            if self._still_gone(msg.robot, t):  # sent before its daemon died; valid, no peer
                self.dropped_gone += 1
                return
            if msg.robot not in self._held and len(self._held) >= MAX_TRACKED:
                self.validator.rejected["overflow"] += 1
                return
            self._held[msg.robot] = (t, msg)
            self._times[msg.robot] = t
            self._as_peer[msg.robot] = peer_of(msg)
            self.peers_seen = True

    def on_alive(self, robot: str, alive: bool) -> None:
        """A liveliness token came or went: either way a new session (its seq may restart)."""
        with self._lock:
            self.validator.forget(robot)
            if alive:
                self._gone.pop(robot, None)
                self._alive.add(robot)
            else:
                self._gone[robot] = self.clock()
                self._alive.discard(robot)
                self._drop(robot)

    def _still_gone(self, robot: str, received_s: float) -> bool:
        """Whether a state of ``robot`` received at ``received_s`` is from a daemon whose token
        went (within ``GONE_GRACE_S`` of it); past that, the robot is alive after all."""
        went = self._gone.get(robot)
        if went is None or received_s - went < GONE_GRACE_S:
            return went is not None
        del self._gone[robot]
        self.revived += 1
        return False

    # -- the tick's side ------------------------------------------------------------------
    def fresh(self) -> dict[str, Peer]:
        """Peers whose newest state arrived within ``stale_after_s`` of now, or within
        ``hold_s`` while their token lives (counted in ``held``); drops the rest."""
        now, limit = self.clock(), self.stale_after_s
        with self._lock:
            # the usual tick: every peer sent within the limit, so all are fresh and none held
            if not self._times or now - min(self._times.values()) <= limit:
                self.held = 0
                return dict(self._as_peer)
            fresh: dict[str, Peer] = {}
            stale = []
            self.held = 0
            for r, t in self._times.items():  # one pass over the peers, in arrival order
                age = now - t
                if age > limit and (r not in self._alive or age > self.hold_s):
                    stale.append(r)
                else:
                    self.held += age > limit
                    fresh[r] = self._as_peer[r]
            for r in stale:
                self._drop(r)
            return fresh

    def _drop(self, robot: str) -> None:
        """Forget a peer's state (the lock held)."""
        self._held.pop(robot, None)
        self._times.pop(robot, None)
        self._as_peer.pop(robot, None)

    def states(self) -> dict[str, StateMsg]:
        """The newest accepted state of every peer currently held (fresh or not yet dropped)."""
        with self._lock:
            return {r: m for r, (_, m) in self._held.items()}

    def rejected(self) -> dict[str, int]:
        """The validator's rejection counts, read under the lock the callbacks count under."""
        with self._lock:
            return dict(self.validator.rejected)

    def positions_ahead(
        self, robots: Iterable[str], now: float, extra_s: float, v_bound_m_s: float = 0.0
    ) -> tuple[list[tuple[float, float]], list[float]]:
        """These peers' positions moved on by their reported velocity over their age plus
        ``extra_s`` (where they may be by the time a command acts), and the radius of doubt
        around each: a peer held beyond ``stale_after_s`` may have changed its command since,
        so it may be anywhere within ``(|v| + v_bound_m_s)`` per second of that excess age
        (for the safety layer)."""
        with self._lock:
            held = [self._held[r] for r in robots if r in self._held]
        out, radii = [], []
        for t, m in held:
            age = max(0.0, now - t)
            lead = age + extra_s
            x, y, psi = m.pose
            v = m.velocity[0]
            out.append((x + v * math.cos(psi) * lead, y + v * math.sin(psi) * lead))
            radii.append((abs(v) + v_bound_m_s) * max(0.0, age - self.stale_after_s))
        return out, radii
