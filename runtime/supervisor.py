"""The daemon's supervision (docs/safety.md): operator modes, the motor interlock, holds for
transient conditions, the quorum, and the timers that turn persistent conditions into a latched
fault or an exit. Pure decisions on an injected clock; the only I/O is through the MotorGuard.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from adacov.runtime.modes import ModeMachine, MotorGuard

if TYPE_CHECKING:
    from adacov.runtime.daemon_config import DaemonOptions

log = logging.getLogger("adacov.daemon")

#: transient conditions: a hold that resumes after fresh data, a fault once it persists
TRANSIENT = ("odometry", "light", "link", "overrun")
#: holds that never latch: a partition or a lone start may last minutes and is nobody's fault
WAITING = ("peers", "quorum")
HOLD_REASONS = TRANSIENT + WAITING


@dataclass
class Hold:
    """One episode of one hold reason: when it began and when the condition was last seen."""

    since_s: float
    last_bad_s: float
    detail: str


@dataclass(frozen=True)
class Supervision:
    """What the state message (and STATUS=) says about supervision; see docs/protocol.md."""

    holds: dict[str, int]
    hold: str | None
    link: str
    quorum: int
    shortfall: tuple[float, float] | None


class Supervisor:
    """Decides, once per tick, whether the robot may drive; owns modes, holds and fault timers.

    ``observe(reason, bad, now)`` feeds one condition. A bad condition stops the motors at once
    and holds; a transient one ends after ``resume_after_s`` without it, a waiting one (peers,
    quorum) as soon as it is gone. A transient hold lasting ``hold_limit_s`` latches a fault, as
    do exceptions (``tick_failed``) and estops. ``exit_reason`` says when to give up (exit 4).
    """

    def __init__(self, guard: MotorGuard, options: DaemonOptions) -> None:
        self.guard = guard
        self.options = options
        self.modes = ModeMachine(autostart=options.autostart)
        self.holds: dict[str, Hold] = {}
        self.counts: Counter[str] = Counter()
        self.seen: set[str] = set()  # distinct peers ever fresh at a tick
        self._failing_since: float | None = None

    # -- conditions -----------------------------------------------------------------------
    def observe(self, reason: str, bad: bool, now: float, detail: str = "") -> None:
        hold = self.holds.get(reason)
        if bad and hold is None:
            self._enter(reason, now, detail)
        elif bad and hold is not None:
            hold.last_bad_s, hold.detail = now, detail or hold.detail
            self._check_persistence(reason, hold, now)
        elif hold is not None and now - hold.last_bad_s >= self._resume_s(reason):
            del self.holds[reason]
            log.info("hold over: %s (held %.1f s)", reason, now - hold.since_s)

    def _enter(self, reason: str, now: float, detail: str) -> None:
        self.holds[reason] = Hold(now, now, detail)
        self.counts[reason] += 1
        self.guard.stop()  # at once, not at the end of the tick (never raises)
        log.warning("hold: %s (%s); motors stopped", reason, detail or "no detail")

    def _resume_s(self, reason: str) -> float:
        return self.options.resume_after_s if reason in TRANSIENT else 0.0

    def _check_persistence(self, reason: str, hold: Hold, now: float) -> None:
        held = now - hold.since_s
        if reason in TRANSIENT and held >= self.options.hold_limit_s:
            self.fault(f"{reason} held {held:.1f} s: {hold.detail}")

    def observe_peers(self, peers: Iterable[str], now: float) -> None:
        """This tick's fresh peers: the quorum before the first motion, then the peer-loss hold."""
        fresh = set(peers)
        self.seen |= fresh
        need = self.options.quorum
        self.observe("quorum", len(self.seen) < need, now, f"{len(self.seen)} of {need} seen")
        lost = self.options.peer_loss_hold and bool(self.seen) and not fresh
        self.observe("peers", lost, now, "every peer seen so far is gone")

    def link_up(self, now: float) -> None:
        """A tick read fresh data from both drivers: their holds may end."""
        for reason in ("odometry", "light", "link"):
            self.observe(reason, False, now)

    # -- faults ---------------------------------------------------------------------------
    def fault(self, reason: str) -> None:
        """Latch the interlock and enter ``fault`` (an estop stays an estop)."""
        self.guard.inhibit()
        if self.modes.mode not in ("fault", "estop"):
            log.error("fault: %s; motors stopped, send 'clear' to resume", reason)
        self.modes.fault(reason)

    def tick_failed(self, now: float, reason: str) -> bool:
        """An exception in a tick: a fault. True the first time (the caller logs the trace)."""
        self.fault(reason)
        first = self._failing_since is None
        if first:
            self._failing_since = now
        return first

    def tick_ran(self) -> None:
        self._failing_since = None

    def exit_reason(self, now: float) -> str | None:
        """Why the daemon should exit 4 now (systemd restarts it), or None."""
        since = self._failing_since
        if since is not None and now - since > self.options.fault_exit_s:
            return f"ticks failing for {now - since:.1f} s"
        link = self.holds.get("link")
        if link is not None and now - link.since_s > self.options.link_exit_s:
            return f"base link down for {now - link.since_s:.1f} s ({link.detail})"
        return None

    # -- commands and the decision --------------------------------------------------------
    def command(self, name: str, sender: str) -> bool:
        """Apply an operator command to the modes and the interlock; False when refused."""
        before = self.modes.mode
        if not self.modes.command(name):
            log.warning("command %s refused in mode %s (from %s)", name, before, sender)
            return False
        if name == "estop":
            self.guard.inhibit()
        elif name == "clear":
            self.guard.release()
        if self.modes.mode != before:
            log.info("mode %s -> %s (%s from %s)", before, self.modes.mode, name, sender)
        return True

    def may_drive(self) -> bool:
        """Running, interlock released and no hold of any reason (docs/safety.md)."""
        return self.modes.drives and not self.guard.inhibited and not self.holds

    @property
    def hold_reason(self) -> str | None:
        """The oldest current hold's reason."""
        if not self.holds:
            return None
        return min(self.holds.items(), key=lambda item: item[1].since_s)[0]

    def report(self) -> Supervision:
        return Supervision(
            holds=dict(self.counts),
            hold=self.hold_reason,
            link="down" if "link" in self.holds else "up",
            quorum=self.options.quorum,
            shortfall=self.guard.achieved_limits,
        )

    def status_text(self, peer_count: int, held: int = 0) -> str:
        """STATUS= for systemd: mode, peers (how many of them held on their last state), the
        hold and the fault reason."""
        text = f"{self.modes.mode}, {peer_count} peers"
        if held:
            text += f" ({held} held on an old state)"
        reason = self.hold_reason
        if reason is not None:
            text += f", holding: {reason} ({self.holds[reason].detail})"
        if self.modes.fault_reason:
            text += f" ({self.modes.fault_reason})"
        return text
