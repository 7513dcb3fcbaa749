"""Received states checked against physical bounds before anything uses them (docs/protocol.md).

A payload is measured before it is decoded, decoded once (``messages.decode_state``), then every
number is range-checked against ``StateLimits``; an in-process message (LocalBus hands the
object over) gets the same range checks. A bad state is dropped and counted by reason, never
raised. Nothing received is kept beyond the newest seq per robot, bounded in count.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any

from adacov.runtime.checks import Invalid
from adacov.runtime.messages import STATE_MODES, StateMsg, decode_state, state_key

#: a state of m = 64 is ~2.5 kB; the bus drops anything larger before decoding it
DEFAULT_MAX_PAYLOAD_BYTES = 65536
#: seq is a float-safe integer: JSON readers other than Python's lose precision above 2^53
SEQ_LIMIT = 2**53
#: a seq more than this many states ahead of the last accepted one (or not above it) is adopted
#: only when the next state follows it: a forged seq cannot lock the real robot out
DEFAULT_SEQ_WINDOW = 100
#: list and map lengths a receiver accepts (neighbours, suspects, loop, rejected)
MAX_LIST = 64
#: robots whose last seq is remembered; beyond that the oldest entry goes
MAX_TRACKED = 256
#: where a message handed over in-process keeps the limits it was found within
_CHECKED = "_within_limits"
#: heading and alpha are wrapped into (-pi, pi]; a little rounding slack
ANGLE_LIMIT = math.pi + 1e-9
#: theta is continued across the +-pi cut while a robot moves (runtime.coverage.steering), so
#: it may wind; a million radians is far beyond any run and still rejects absurd values
THETA_LIMIT = 1e6


@dataclass(frozen=True)
class StateLimits:
    """Physical bounds of a received state. ``box`` is the region's bounding box plus a margin;
    speeds are the fastest a peer's base may go; ``a_min``/``a_max`` bound each entry of a_hat."""

    m: int
    box: tuple[float, float, float, float]
    a_min: float = -math.inf
    a_max: float = math.inf
    v_max_m_s: float = math.inf
    omega_max_rad_s: float = math.inf
    battery_max_v: float = 100.0

    @property
    def rho_max(self) -> float:
        """The longest distance inside the box: no centroid is farther from a pose in it."""
        x0, y0, x1, y1 = self.box
        return math.hypot(x1 - x0, y1 - y0)


def _inside(values: tuple[float, ...] | list[float], lo: float, hi: float) -> bool:
    """Every value finite and in [lo, hi]: C-level passes (a_hat has m entries per message);
    NaN makes the sum NaN and infinity makes it infinite, so both fail."""
    return not values or (math.isfinite(sum(values)) and lo <= min(values) and max(values) <= hi)


def check_ranges(msg: StateMsg, lim: StateLimits) -> None:
    """Raise ``Invalid`` ("length", "bounds", "estimate", "range") unless every number of ``msg``
    is within ``lim``."""
    if len(msg.a_hat) != lim.m:
        raise Invalid("length")
    x0, y0, x1, y1 = lim.box
    (px, py, heading), (cx, cy) = msg.pose, msg.centroid
    if not (x0 <= px <= x1 and y0 <= py <= y1 and x0 <= cx <= x1 and y0 <= cy <= y1):
        raise Invalid("bounds")
    if not _inside(msg.a_hat, lim.a_min, lim.a_max):
        raise Invalid("estimate")
    u, omega = msg.velocity
    ok = abs(u) <= lim.v_max_m_s and abs(omega) <= lim.omega_max_rad_s
    ok = ok and 0.0 <= msg.rho <= lim.rho_max and 0.0 <= msg.stamp_s < 1e11
    ok = ok and _inside((heading, msg.alpha), -ANGLE_LIMIT, ANGLE_LIMIT)
    ok = ok and abs(msg.theta) < THETA_LIMIT
    ok = ok and 0 <= msg.seq < SEQ_LIMIT and 0 <= msg.peers_held <= msg.peers <= MAX_TRACKED
    ok = ok and msg.mode in STATE_MODES
    if not (ok and _lists_ok(msg) and _extras_ok(msg, lim)):
        raise Invalid("range")


def _lists_ok(msg: StateMsg) -> bool:
    """Bounded lengths; names of at most 64 characters (robot ids, as the key pattern allows)."""
    maps: tuple[dict[str, Any], ...] = (msg.loop, msg.rejected, msg.holds, msg.safety)
    if max(len(msg.neighbours), len(msg.suspects), *map(len, maps)) > MAX_LIST:
        return False
    texts = (msg.fingerprint, msg.link, msg.hold or "", msg.intervention or "")
    names = (*msg.neighbours, *msg.suspects, *msg.loop, *msg.rejected, *msg.holds, *msg.safety)
    return max(map(len, (*texts, *names))) <= 64


def _extras_ok(msg: StateMsg, lim: StateLimits) -> bool:
    counts = [*msg.rejected.values(), *msg.holds.values(), *msg.safety.values()]
    if counts and not (min(counts) >= 0 and max(counts) < SEQ_LIMIT):
        return False
    if not (0 <= msg.quorum <= MAX_TRACKED and 0 <= msg.bumpers <= 0xFFFF):
        return False
    if msg.shortfall is not None and not _inside(msg.shortfall, 0.0, 1e3):
        return False
    if not _inside(list(msg.loop.values()), -1e9, 1e9):
        return False
    battery_ok = msg.battery_v is None or 0.0 <= msg.battery_v <= lim.battery_max_v
    return battery_ok and (msg.phi_meas is None or 0.0 <= msg.phi_meas < math.inf)


class StateValidator:
    """Validates received states for one receiver; counts rejections by reason.

    ``bounds`` is the region's bounding box (xmin, ymin, xmax, ymax); a pose or centroid more than
    ``margin_m`` outside it is rejected. ``fingerprint`` (if given) must match the sender's; robots
    with another one are listed in ``foreign`` (replaced, never mutated: safe to iterate from
    another thread). ``limits`` adds the physical bounds beyond the box (estimate, speeds). A seq
    not above the robot's last accepted one is rejected, until ``forget(robot)`` (its liveliness
    token changed) or until the robot's next two states agree on another track (``_check_seq``);
    a jump of more than ``seq_window`` is not adopted on its own.
    """

    def __init__(
        self,
        fleet: str,
        m: int,
        bounds: tuple[float, float, float, float],
        margin_m: float = 0.5,
        fingerprint: str | None = None,
        *,
        limits: StateLimits | None = None,
        max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES,
        seq_window: int = DEFAULT_SEQ_WINDOW,
    ) -> None:
        xmin, ymin, xmax, ymax = bounds
        box = (xmin - margin_m, ymin - margin_m, xmax + margin_m, ymax + margin_m)
        self.limits = limits or StateLimits(m, box)
        self.fleet, self.m, self.bounds, self.margin_m = fleet, m, bounds, margin_m
        self.fingerprint = fingerprint
        self.max_payload_bytes = max_payload_bytes
        self.seq_window = seq_window
        self.rejected: Counter[str] = Counter()
        self.foreign: dict[str, str] = {}
        self.accepted = 0
        self._last_seq: dict[str, int] = {}
        self._jump: dict[str, int] = {}  # robot -> a seq beyond the window, not yet followed
        self._key_prefix = state_key(fleet, "")

    def validate(self, key: str, data: bytes | StateMsg) -> StateMsg | None:
        """The message, or None (one more count under its reason). Never raises."""
        try:
            return self._check(key, data)
        except Invalid as bad:
            self.rejected[bad.reason] += 1
        except Exception:  # a decoder bug (or a 5000-digit integer) must not reach the loop
            self.rejected["json"] += 1
        return None

    def _check(self, key: str, data: bytes | StateMsg) -> StateMsg:
        if type(data) is StateMsg:  # handed over in-process: already a message
            fleet, msg = self.fleet, data
            checked = msg.__dict__.get(_CHECKED)  # immutable, already within these limits?
            if checked is self.limits or (checked is not None and checked == self.limits):
                return self._accept(key, msg)
        else:
            if not isinstance(data, bytes | bytearray | memoryview):
                raise Invalid("json")
            if len(data) > self.max_payload_bytes:
                raise Invalid("size")
            fleet, msg = decode_state(bytes(data))
        if fleet != self.fleet:
            raise Invalid("fleet")
        check_ranges(msg, self.limits)
        if type(data) is StateMsg:
            # the n - 1 in-process receivers of one message share its verdict (the message is
            # frozen; limits compare by value): only ever set on a message handed over whole
            msg.__dict__[_CHECKED] = self.limits
        return self._accept(key, msg)

    def _accept(self, key: str, msg: StateMsg) -> StateMsg:
        robot, seq = msg.robot, msg.seq
        if key != self._key_prefix + robot:
            raise Invalid("key")
        if msg.fingerprint != self.fingerprint or robot in self.foreign:
            self._check_fingerprint(msg)
        last = self._last_seq.get(robot)
        # the usual state, the next seq of a known robot, in line (it runs n - 1 times per
        # state in a simulated fleet); everything else goes through the full rules
        if last is not None and last < seq <= last + self.seq_window and robot not in self._jump:
            self._last_seq[robot] = seq
        else:
            self._check_seq(robot, seq)
        self.accepted += 1
        return msg

    def _check_fingerprint(self, msg: StateMsg) -> None:
        robot = msg.robot
        if self.fingerprint is not None and msg.fingerprint != self.fingerprint:
            if self.foreign.get(robot) != msg.fingerprint:
                self.foreign = {**self.foreign, robot: msg.fingerprint}
            raise Invalid("fingerprint")
        if robot in self.foreign:
            self._drop_foreign(robot)

    def _check_seq(self, robot: str, seq: int) -> None:
        """Accepted when it follows the floor (last < seq <= last + window) or the last state
        that did not: one forged or replayed seq costs the real robot at most one state."""
        last, window = self._last_seq.get(robot), self.seq_window
        if last is not None and not last < seq <= last + window:
            other = self._jump.get(robot)
            if other is None or not other < seq <= other + window:
                self._jump[robot] = seq
                raise Invalid("seq")
        self._jump.pop(robot, None)
        if robot not in self._last_seq and len(self._last_seq) >= MAX_TRACKED:
            self.forget(next(iter(self._last_seq)))
        self._last_seq[robot] = seq

    def _drop_foreign(self, robot: str) -> None:
        # copy-on-write: another thread may be iterating the old dict (the daemon reports it)
        self.foreign = {r: fp for r, fp in self.foreign.items() if r != robot}

    def forget(self, robot: str) -> None:
        """Drop what is known about ``robot`` (its daemon restarted: seq may start again at 0)."""
        self._last_seq.pop(robot, None)
        self._jump.pop(robot, None)
        if robot in self.foreign:
            self._drop_foreign(robot)
